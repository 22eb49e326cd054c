#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cuda/detail/loss.cuh".
#include "rvloss/cuda/detail/loss.cuh"
