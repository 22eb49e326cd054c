#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cuda/detail/votes.cuh".
#include "rvloss/cuda/detail/votes.cuh"
