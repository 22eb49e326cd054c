#pragma once
/// \file cuda/detail/nn_stats.cuh
/// Work counters of the backend's nearest-neighbour searches, per stage of compute(): searches,
/// distance evaluations, cells (or nodes) visited and the largest number of distance
/// evaluations of one search. Compiled in only with -DRVLOSS_CUDA_NN_STATS on a host device
/// system (OMP), as the CPU proxy for the searches' work on a GPU; otherwise every hook is
/// empty. Read by bench/cuda/nn_counters.cpp.

#include <cstdint>

#include "rvloss/cuda/detail/config.cuh"

#if defined(RVLOSS_CUDA_NN_STATS)
#if RVLOSS_CUDA_ON_GPU
#error "RVLOSS_CUDA_NN_STATS counts on host device systems (THRUST_DEVICE_SYSTEM_OMP) only"
#endif
#include <atomic>
#include <map>
#include <string>
#endif

namespace rvloss {
namespace cuda {
namespace detail {

/// Work of one search (kept in registers; read only by the counters' build).
struct NnTally {
  std::uint32_t distances = 0, cells = 0, lookups = 0;
};

#if defined(RVLOSS_CUDA_NN_STATS)

/// Totals of one stage.
struct NnTotals {
  std::atomic<std::uint64_t> searches{0}, distances{0}, cells{0}, lookups{0}, max_distances{0};
};

/// Counters by stage name, and the stage the searches are counted into.
struct NnStats {
  std::map<std::string, NnTotals> stages;
  NnTotals* current = nullptr;
  static NnStats& get() {
    static NnStats s;
    return s;
  }
};

/// Counts the following searches into stage `name` (created on first use).
inline void nn_stage(const char* name) {
  NnStats& s = NnStats::get();
  s.current = &s.stages[name];
}

/// Adds one search of `distances` distance evaluations, `cells` non-empty cells (or nodes)
/// visited and `lookups` index lookups (binary searches among a row's cells).
inline void nn_count(std::uint64_t distances, std::uint64_t cells, std::uint64_t lookups) {
  NnTotals* t = NnStats::get().current;
  if (!t) return;
  t->searches.fetch_add(1, std::memory_order_relaxed);
  t->distances.fetch_add(distances, std::memory_order_relaxed);
  t->cells.fetch_add(cells, std::memory_order_relaxed);
  t->lookups.fetch_add(lookups, std::memory_order_relaxed);
  std::uint64_t m = t->max_distances.load(std::memory_order_relaxed);
  while (distances > m &&
         !t->max_distances.compare_exchange_weak(m, distances, std::memory_order_relaxed)) {
  }
}

#define RVLOSS_NN_STAGE(name) ::rvloss::cuda::detail::nn_stage(name)
#define RVLOSS_NN_COUNT(t) ::rvloss::cuda::detail::nn_count((t).distances, (t).cells, (t).lookups)

#else

#define RVLOSS_NN_STAGE(name) ((void)0)
#define RVLOSS_NN_COUNT(t) ((void)(t))

#endif

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
