#pragma once
/// \file cuda/detail/config.cuh
/// Build configuration of the CUDA backend. The backend is single-source Thrust: compiled by
/// nvcc it runs on the GPU (THRUST_DEVICE_SYSTEM_CUDA, the default under nvcc); compiled by a
/// host compiler with `-DTHRUST_DEVICE_SYSTEM=THRUST_DEVICE_SYSTEM_OMP -fopenmp` it runs on the
/// CPU's cores, and "device memory" is host memory. Only the CUDA system includes
/// <cuda_runtime.h>; elsewhere `Stream` is a placeholder that is ignored.

#include <thrust/detail/config.h>

#include <cstdint>
#include <stdexcept>
#include <string>

#if THRUST_DEVICE_SYSTEM == THRUST_DEVICE_SYSTEM_CUDA
#include <cuda_runtime.h>
/// 1 when the backend runs on a CUDA GPU, 0 on a host device system (OMP, TBB, CPP).
#define RVLOSS_CUDA_ON_GPU 1
#else
#define RVLOSS_CUDA_ON_GPU 0
#endif

#include "rvloss/util/host_device.hpp"  // RVLOSS_HD

namespace rvloss {
namespace cuda {

#if RVLOSS_CUDA_ON_GPU
/// The stream every call of the backend is ordered on.
using Stream = cudaStream_t;
#else
/// Placeholder for cudaStream_t on host device systems (ignored).
using Stream = void*;
#endif

namespace detail {

// IEEE operations rounded to nearest, never contracted into fused multiply-adds, so that
// distances and norms are bit-identical to the CPU backend's (which x86-64 does not fuse).
RVLOSS_HD inline float fadd(float a, float b) {
#if defined(__CUDA_ARCH__)
  return __fadd_rn(a, b);
#else
  return a + b;
#endif
}
RVLOSS_HD inline float fsub(float a, float b) {
#if defined(__CUDA_ARCH__)
  return __fsub_rn(a, b);
#else
  return a - b;
#endif
}
RVLOSS_HD inline float fmul(float a, float b) {
#if defined(__CUDA_ARCH__)
  return __fmul_rn(a, b);
#else
  return a * b;
#endif
}
RVLOSS_HD inline double dadd(double a, double b) {
#if defined(__CUDA_ARCH__)
  return __dadd_rn(a, b);
#else
  return a + b;
#endif
}
RVLOSS_HD inline double dsub(double a, double b) {
#if defined(__CUDA_ARCH__)
  return __dsub_rn(a, b);
#else
  return a - b;
#endif
}
RVLOSS_HD inline double dmul(double a, double b) {
#if defined(__CUDA_ARCH__)
  return __dmul_rn(a, b);
#else
  return a * b;
#endif
}

#if RVLOSS_CUDA_ON_GPU
/// Throws std::runtime_error naming `what` when a CUDA runtime call failed.
inline void check_cuda(cudaError_t status, const char* what) {
  if (status != cudaSuccess)
    throw std::runtime_error(std::string("rvloss::cuda: ") + what + ": " +
                             cudaGetErrorString(status));
}
#endif

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
