#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cuda/detail/runoff.cuh".
#include "rvloss/cuda/detail/runoff.cuh"
