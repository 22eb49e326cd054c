#pragma once
/// \file cuda/detail/memory.cuh
/// Device memory of the CUDA backend: a caching DeviceWorkspace (also Thrust's allocator for its
/// temporary storage), typed Buffers drawn from it, and host <-> device copies on its stream.

#include <thrust/device_free.h>
#include <thrust/device_malloc.h>
#include <thrust/device_ptr.h>
#include <thrust/execution_policy.h>

#include <cstddef>
#include <cstring>
#include <map>
#include <mutex>
#include <utility>

#include "rvloss/cuda/detail/config.cuh"

#if RVLOSS_CUDA_ON_GPU
#include <thrust/system/cuda/execution_policy.h>
#endif

namespace rvloss {
namespace cuda {

/// Device memory and stream of the backend's calls. Freed blocks are cached and reused, so a
/// DeviceWorkspace kept across calls (one per training process and stream) allocates nothing after
/// the first call of a given size. Allocation is thread-safe (Thrust's OMP system allocates from
/// its worker threads); the calls of the backend on one DeviceWorkspace must not overlap.
class DeviceWorkspace {
 public:
  using value_type = char;

  /// Work ordered on `stream` (ignored on host device systems).
  explicit DeviceWorkspace(Stream stream = {}) : stream_(stream) {}
  DeviceWorkspace(const DeviceWorkspace&) = delete;
  DeviceWorkspace& operator=(const DeviceWorkspace&) = delete;
  ~DeviceWorkspace() {
    try {
      release();
    } catch (...) {  // a failed device (reported by the call that met it) must not terminate
    }
  }

  Stream stream() const { return stream_; }
  /// Orders later calls on `stream`; cached blocks stay valid.
  void set_stream(Stream stream) {
    synchronize();
    stream_ = stream;
  }

  /// `n` bytes of device memory (Thrust's allocator interface).
  char* allocate(std::ptrdiff_t n) {
    const std::size_t want = round_up(n > 0 ? static_cast<std::size_t>(n) : 1);
    const std::lock_guard<std::mutex> lock(mutex_);
    auto it = free_.lower_bound(want);
    if (it != free_.end() && it->first <= 2 * want) {
      char* p = it->second;
      used_.emplace(p, it->first);
      free_.erase(it);
      return p;
    }
    char* p = thrust::raw_pointer_cast(thrust::device_malloc<char>(want));
    used_.emplace(p, want);
    return p;
  }

  /// Returns a block of allocate() to the cache.
  void deallocate(char* p, std::size_t) {
    const std::lock_guard<std::mutex> lock(mutex_);
    const auto it = used_.find(p);
    if (it == used_.end()) return;
    free_.emplace(it->second, p);
    used_.erase(it);
  }

  /// Blocks until the work ordered on the stream is done.
  void synchronize() const {
#if RVLOSS_CUDA_ON_GPU
    detail::check_cuda(cudaStreamSynchronize(stream_), "cudaStreamSynchronize");
#endif
  }

  /// Bytes of device memory held (blocks in use and cached).
  std::size_t bytes() const {
    const std::lock_guard<std::mutex> lock(mutex_);
    std::size_t sum = 0;
    for (const auto& kv : free_) sum += kv.first;
    for (const auto& kv : used_) sum += kv.second;
    return sum;
  }

  /// Frees the cached blocks (blocks in use stay allocated).
  void release() {
    synchronize();
    const std::lock_guard<std::mutex> lock(mutex_);
    for (const auto& kv : free_) thrust::device_free(thrust::device_pointer_cast(kv.second));
    free_.clear();
  }

 private:
  static std::size_t round_up(std::size_t n) {
    return (n + 4095) / 4096 * 4096;
  }

  Stream stream_;
  std::multimap<std::size_t, char*> free_;
  std::map<char*, std::size_t> used_;
  mutable std::mutex mutex_;
};

namespace detail {

/// Thrust execution policy on `ws`'s stream, temporaries from `ws`.
inline auto policy(DeviceWorkspace& ws) {
#if RVLOSS_CUDA_ON_GPU
  return thrust::cuda::par_nosync(ws).on(ws.stream());
#else
  return thrust::device(ws);
#endif
}

/// `n` elements of `T` in device memory drawn from a DeviceWorkspace, returned to it on
/// destruction.
template <class T>
class Buffer {
 public:
  Buffer() = default;
  Buffer(DeviceWorkspace& ws, std::size_t n)
      : ws_(&ws), n_(n), p_(reinterpret_cast<T*>(ws.allocate(bytes(n)))) {}
  Buffer(Buffer&& o) noexcept : ws_(o.ws_), n_(o.n_), p_(o.p_) { o.p_ = nullptr; }
  Buffer& operator=(Buffer&& o) noexcept {
    std::swap(ws_, o.ws_);
    std::swap(n_, o.n_);
    std::swap(p_, o.p_);
    return *this;
  }
  Buffer(const Buffer&) = delete;
  Buffer& operator=(const Buffer&) = delete;
  ~Buffer() {
    if (p_) ws_->deallocate(reinterpret_cast<char*>(p_), static_cast<std::size_t>(bytes(n_)));
  }

  T* get() const { return p_; }
  std::size_t size() const { return n_; }

 private:
  static std::ptrdiff_t bytes(std::size_t n) { return static_cast<std::ptrdiff_t>(n * sizeof(T)); }
  DeviceWorkspace* ws_ = nullptr;
  std::size_t n_ = 0;
  T* p_ = nullptr;
};

/// Copies `n` elements from device to host; returns when they have arrived.
template <class T>
void to_host(DeviceWorkspace& ws, const T* device, std::size_t n, T* host) {
  if (n == 0) return;
#if RVLOSS_CUDA_ON_GPU
  check_cuda(cudaMemcpyAsync(host, device, n * sizeof(T), cudaMemcpyDefault, ws.stream()),
             "cudaMemcpyAsync");
  ws.synchronize();
#else
  (void)ws;
  std::memcpy(host, device, n * sizeof(T));
#endif
}

/// Copies `n` elements from host to device, ordered on the stream; `host` must stay valid
/// until the stream reaches the copy (to_host or DeviceWorkspace::synchronize).
template <class T>
void to_device(DeviceWorkspace& ws, const T* host, std::size_t n, T* device) {
  if (n == 0) return;
#if RVLOSS_CUDA_ON_GPU
  check_cuda(cudaMemcpyAsync(device, host, n * sizeof(T), cudaMemcpyDefault, ws.stream()),
             "cudaMemcpyAsync");
#else
  (void)ws;
  std::memcpy(device, host, n * sizeof(T));
#endif
}

/// The element `i` of a device array, on the host.
template <class T>
T read(DeviceWorkspace& ws, const T* device, std::size_t i = 0) {
  T v{};
  to_host(ws, device + i, 1, &v);
  return v;
}

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
