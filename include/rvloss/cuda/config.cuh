#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cuda/detail/config.cuh".
#include "rvloss/cuda/detail/config.cuh"
