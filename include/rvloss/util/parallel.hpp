#pragma once
/// \file util/parallel.hpp
/// A minimal deterministic parallel loop on std::thread. Work items write disjoint outputs,
/// so results never depend on the thread count or on scheduling.

#include <algorithm>
#include <atomic>
#include <cstddef>
#include <exception>
#include <mutex>
#include <thread>
#include <vector>

namespace rvloss {

/// Most worker threads any call uses: larger requests run with this many (per-thread scratch
/// space would otherwise grow with the request, e.g. INT_MAX threads).
constexpr int kMaxThreads = 1024;

/// Number of worker threads for a request: 0 = all hardware threads; at most kMaxThreads.
inline int resolve_threads(int requested) {
  if (requested > 0) return std::min(requested, kMaxThreads);
  const unsigned hw = std::thread::hardware_concurrency();
  return hw == 0 ? 1 : static_cast<int>(std::min<unsigned>(hw, kMaxThreads));
}

/// Calls `fn(begin, end, thread_id)` on disjoint chunks of [0, n) of at most `grain` items,
/// handed out dynamically to `threads` threads (0 = all cores). After a chunk throws, no new
/// chunk starts; once all threads have stopped, the exception of the lowest chunk that threw is
/// rethrown on the calling thread. Chunks are handed out in order, so every chunk below it ran:
/// the exception is the one a single thread meets first, whatever the thread count.
template <class Fn>
void parallel_for(std::size_t n, int threads, std::size_t grain, Fn&& fn) {
  if (n == 0) return;
  grain = std::max<std::size_t>(grain, 1);
  const std::size_t chunks = (n + grain - 1) / grain;
  const int t = static_cast<int>(
      std::min<std::size_t>(static_cast<std::size_t>(resolve_threads(threads)), chunks));
  if (t <= 1) {
    for (std::size_t b = 0; b < n; b += grain) fn(b, std::min(n, b + grain), 0);
    return;
  }
  std::atomic<std::size_t> next{0};
  std::atomic<bool> stop{false};
  std::exception_ptr error;
  std::size_t error_chunk = chunks;
  std::mutex error_mutex;
  auto worker = [&](int id) {
    for (;;) {
      if (stop.load(std::memory_order_relaxed)) return;
      const std::size_t c = next.fetch_add(1, std::memory_order_relaxed);
      if (c >= chunks) return;
      const std::size_t b = c * grain;
      try {
        fn(b, std::min(n, b + grain), id);
      } catch (...) {
        std::lock_guard<std::mutex> lock(error_mutex);
        if (c < error_chunk) error = std::current_exception(), error_chunk = c;
        stop = true;
        return;
      }
    }
  };
  std::vector<std::thread> pool;
  pool.reserve(static_cast<std::size_t>(t - 1));
  for (int id = 1; id < t; ++id) pool.emplace_back(worker, id);
  worker(0);
  for (auto& th : pool) th.join();
  if (error) std::rethrow_exception(error);
}

}  // namespace rvloss
