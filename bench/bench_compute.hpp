#pragma once
// Shared by the Google Benchmark executables: the cached synthetic pairs and a compute() case
// whose counters give the time per stage.

#include <benchmark/benchmark.h>

#include <map>
#include <memory>
#include <rvloss/compute.hpp>

#include "bench_scene.hpp"

namespace bench {

/// The benchmark pair of about `n` points per sweep, made once per process.
inline const Pair& pair_of(Eigen::Index n) {
  static std::map<Eigen::Index, std::unique_ptr<Pair>> cache;
  auto& p = cache[n];
  if (!p) p = std::make_unique<Pair>(make_pair(n));
  return *p;
}

/// compute() on `p` with `threads` threads and `Policy`, with `workspace` through a kept
/// rvloss::Workspace (allocated by one untimed call, as in a training loop); counters are
/// milliseconds per call in each stage (both directions).
template <class Policy>
void run_compute(benchmark::State& state, const Pair& p, int threads, bool workspace = false) {
  rvloss::Options opt;
  opt.num_threads = threads;
  rvloss::Workspace<double> ws;
  if (workspace) ws.compute(p.P0, p.P1, p.F0, p.c0, p.c1, opt, Policy{});
  const auto call = [&]() -> rvloss::Timings {
    if (workspace) return ws.compute(p.P0, p.P1, p.F0, p.c0, p.c1, opt, Policy{}).timings;
    const auto r = rvloss::compute(p.P0, p.P1, p.F0, p.c0, p.c1, opt, Policy{});
    benchmark::DoNotOptimize(r.loss);
    return r.timings;
  };
  rvloss::Timings sum;
  for (auto _ : state) {
    const rvloss::Timings t = call();
    sum.trees += t.trees;
    sum.stage1 += t.stage1;
    sum.vote1 += t.vote1;
    sum.stage2 += t.stage2;
    sum.free += t.free;
    sum.backward_nn += t.backward_nn;
    sum.loss += t.loss;
    sum.total += t.total;
    sum.nn_queries = t.nn_queries;
  }
  const auto it = static_cast<double>(state.iterations());
  state.counters["L0"] = static_cast<double>(p.P0.rows());
  state.counters["trees_ms"] = 1e3 * sum.trees / it;
  state.counters["stage1_ms"] = 1e3 * sum.stage1 / it;
  state.counters["vote1_ms"] = 1e3 * sum.vote1 / it;
  state.counters["stage2_ms"] = 1e3 * sum.stage2 / it;
  state.counters["free_ms"] = 1e3 * sum.free / it;
  state.counters["backnn_ms"] = 1e3 * sum.backward_nn / it;
  // Whole-call time per NN search, and the share of the call outside the four NN stages
  // (which also hold their quantization and stage-2 vote, so the share outside NN search is
  // larger).
  const auto queries = static_cast<double>(sum.nn_queries);
  state.counters["nn_queries"] = queries;
  state.counters["ns_per_query"] = 1e9 * sum.total / it / queries;
  state.counters["outside_nn_stages"] =
      1 - (sum.stage1 + sum.stage2 + sum.free + sum.backward_nn) / sum.total;
}

}  // namespace bench
