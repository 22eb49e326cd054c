#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cuda/detail/grid.cuh".
#include "rvloss/cuda/detail/grid.cuh"
