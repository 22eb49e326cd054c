#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cuda/detail/keys.cuh".
#include "rvloss/cuda/detail/keys.cuh"
