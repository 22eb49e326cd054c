#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cuda/detail/memory.cuh".
#include "rvloss/cuda/detail/memory.cuh"
