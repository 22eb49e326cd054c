// The CUDA backend behind rvloss._cuda and rvloss._cuda_omp (backend.hpp). Compiled by nvcc for
// the GPU module, and by the host compiler with THRUST_DEVICE_SYSTEM_OMP (backend_omp.cpp) for
// the test module.
#include "backend.hpp"

#include <map>
#include <memory>
#include <mutex>
#include <rvloss/cuda/rvloss.cuh>
#include <utility>

namespace rvloss {
namespace python {
namespace device {

namespace {

/// A kept DeviceWorkspace and the lock that serialises the calls on it.
struct Slot {
  explicit Slot(rvloss::cuda::Stream s) : ws(s) {}
  rvloss::cuda::DeviceWorkspace ws;
  std::mutex busy;
};

struct Registry {
  std::mutex mutex;
  std::map<std::pair<int, std::uintptr_t>, std::unique_ptr<Slot>> slots;
};

Registry& registry() {
  static Registry* r = new Registry;  // never destroyed: no device calls at interpreter exit
  return *r;
}

Slot& slot(int device, std::uintptr_t stream) {
  Registry& r = registry();
  const std::lock_guard<std::mutex> lock(r.mutex);
  auto& s = r.slots[{device, stream}];
  if (!s) s = std::make_unique<Slot>(reinterpret_cast<rvloss::cuda::Stream>(stream));
  return *s;
}

#if RVLOSS_CUDA_ON_GPU
/// Makes `device` current for its lifetime.
class DeviceGuard {
 public:
  explicit DeviceGuard(int device) {
    rvloss::cuda::detail::check_cuda(cudaGetDevice(&previous_), "cudaGetDevice");
    if (previous_ != device)
      rvloss::cuda::detail::check_cuda(cudaSetDevice(device), "cudaSetDevice");
  }
  ~DeviceGuard() { cudaSetDevice(previous_); }
  DeviceGuard(const DeviceGuard&) = delete;
  DeviceGuard& operator=(const DeviceGuard&) = delete;

 private:
  int previous_ = 0;
};
#endif

}  // namespace

void compute(const Call& call, const rvloss::Options& opt) {
#if RVLOSS_CUDA_ON_GPU
  const DeviceGuard guard(call.device);
  Slot& s = slot(call.device, call.stream);
#else
  Slot& s = slot(0, 0);
#endif
  const std::lock_guard<std::mutex> lock(s.busy);
  rvloss::cuda::DeviceInputs in;
  in.P0 = call.p0;
  in.L0 = call.l0;
  in.P1 = call.p1;
  in.L1 = call.l1;
  in.F0 = call.f0;
  in.c0 = call.c0;
  in.c1 = call.c1;
  rvloss::cuda::DeviceOutputs out;
  out.loss = call.loss;
  out.grad = call.grad;
  out.terms = call.terms;
  out.rigid0 = call.rigid0;
  out.free0 = call.free0;
  out.flow1 = call.flow1;
  out.rigid1 = call.rigid1;
  out.free1 = call.free1;
  out.nn = call.nn;
  rvloss::cuda::compute(in, out, opt, s.ws);
}

std::size_t workspaces() {
  Registry& r = registry();
  const std::lock_guard<std::mutex> lock(r.mutex);
  return r.slots.size();
}

std::size_t workspace_bytes() {
  Registry& r = registry();
  const std::lock_guard<std::mutex> lock(r.mutex);
  std::size_t sum = 0;
  for (const auto& kv : r.slots) sum += kv.second->ws.bytes();
  return sum;
}

void release() {
  Registry& r = registry();
  const std::lock_guard<std::mutex> lock(r.mutex);
  for (const auto& kv : r.slots) {
    const std::lock_guard<std::mutex> busy(kv.second->busy);
#if RVLOSS_CUDA_ON_GPU
    const DeviceGuard guard(kv.first.first);
#endif
    kv.second->ws.release();
  }
}

bool on_gpu() {
  return RVLOSS_CUDA_ON_GPU != 0;
}

}  // namespace device
}  // namespace python
}  // namespace rvloss
