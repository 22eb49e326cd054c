#pragma once
/// \file util/host_device.hpp
/// RVLOSS_HD marks functions that the CUDA backend's kernels call as well as host code:
/// `__host__ __device__` under nvcc, nothing for a host compiler.

#ifndef RVLOSS_HD
#if defined(__CUDACC__)
#define RVLOSS_HD __host__ __device__
#else
#define RVLOSS_HD
#endif
#endif
