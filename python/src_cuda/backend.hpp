#pragma once
/// \file backend.hpp
/// What the device modules rvloss._cuda (nvcc, CUDA tensors) and rvloss._cuda_omp (the host
/// compiler on Thrust's OMP system, CPU tensors standing in for device memory) call: the CUDA
/// backend's compute() on caller-owned device buffers, ordered on a caller's stream, through one
/// DeviceWorkspace per (device, stream) kept across calls. No nanobind here, so that the
/// backend's translation unit is the only one nvcc compiles.

#include <cstddef>
#include <cstdint>
#include <rvloss/options.hpp>

namespace rvloss {
namespace python {
namespace device {

/// Device pointers of one compute() call: row-major clouds (float32, metres) and int32 labels
/// in; loss (1 value), grad (L0 x 3), the terms (4 float64 values) and the pseudo labels out
/// (the backward ones and `nn` only when opt.bidirectional).
struct Call {
  const float* p0 = nullptr;  ///< L0 x 3
  std::int64_t l0 = 0;
  const float* p1 = nullptr;  ///< L1 x 3
  std::int64_t l1 = 0;
  const float* f0 = nullptr;  ///< L0 x 3
  const std::int32_t* c0 = nullptr;
  const std::int32_t* c1 = nullptr;
  float* loss = nullptr;
  float* grad = nullptr;
  double* terms = nullptr;  ///< rigid0, free0, rigid1, free1 (unweighted means, metres)
  float* rigid0 = nullptr;
  float* free0 = nullptr;
  float* flow1 = nullptr;
  float* rigid1 = nullptr;
  float* free1 = nullptr;
  std::int32_t* nn = nullptr;
  int device = 0;             ///< CUDA device ordinal (ignored on host systems)
  std::uintptr_t stream = 0;  ///< cudaStream_t as an integer (ignored on host systems)
};

/// rvloss::cuda::compute() of `call` with `opt`, enqueued on call.stream. Throws
/// rvloss::invalid_argument on bad input (before any work), std::runtime_error on CUDA errors.
/// Thread-safe: calls on one (device, stream) are serialised.
void compute(const Call& call, const rvloss::Options& opt);

/// Number of DeviceWorkspaces kept (one per device and stream used so far).
std::size_t workspaces();

/// Bytes of device memory the kept DeviceWorkspaces hold.
std::size_t workspace_bytes();

/// Frees the kept DeviceWorkspaces' cached memory (after their streams' work is done).
void release();

/// 1 when built for CUDA GPUs, 0 on a host device system.
bool on_gpu();

}  // namespace device
}  // namespace python
}  // namespace rvloss
