// Google Benchmark suite: components and compute() at 10k, 40k, 80k, 100k points, 1 and 2
// threads (BM_ComputeWorkspace: through a kept rvloss::Workspace).
// Run: build/bench/rvloss_bench [--benchmark_filter=...]
// With RVLOSS_BENCH_DATA=DIR (P0 P1 F0 c0 c1 .npy, as written by `rvloss_dump scene`) it also
// times compute() on that pair: BM_ComputeData/threads:T and BM_ComputeDataWorkspace/threads:T.

#include <benchmark/benchmark.h>

#include <cstdlib>
#include <map>
#include <memory>
#include <rvloss/io/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <string>
#include <vector>

#include "bench_compute.hpp"

namespace {

using bench::pair_of;
using bench::run_compute;

void BM_KdTreeBuild(benchmark::State& state) {
  const auto& p = pair_of(state.range(0));
  for (auto _ : state) {
    rvloss::KdTree<double> tree(p.P1);
    benchmark::DoNotOptimize(tree.size());
  }
  state.SetItemsProcessed(state.iterations() * p.P1.rows());
}

// Guided queries P0 + F0 against P1 in scan order (spatially coherent) or shuffled order.
void BM_KdTreeGuidedNearest(benchmark::State& state) {
  const auto& p = pair_of(state.range(0));
  const bool shuffled = state.range(1) != 0;
  const rvloss::KdTree<double> tree(p.P1);
  std::vector<Eigen::Index> order(static_cast<std::size_t>(p.P0.rows()));
  for (std::size_t i = 0; i < order.size(); ++i) order[i] = static_cast<Eigen::Index>(i);
  if (shuffled) {
    rvloss::SplitMix64 rng(3);
    for (std::size_t i = order.size(); i > 1; --i) std::swap(order[i - 1], order[rng.next() % i]);
  }
  for (auto _ : state) {
    std::uint32_t acc = 0;
    for (auto i : order)
      acc += tree.nearest(Eigen::Vector3d((p.P0.row(i) + p.F0.row(i)).transpose()));
    benchmark::DoNotOptimize(acc);
  }
  state.SetItemsProcessed(state.iterations() * p.P0.rows());
  state.SetLabel(shuffled ? "shuffled" : "scan order");
}

template <class Votes>
void BM_Votes(benchmark::State& state) {
  rvloss::SplitMix64 rng(5);
  std::vector<rvloss::Key> keys(static_cast<std::size_t>(state.range(0)));
  for (auto& k : keys)
    k = rvloss::make_key(static_cast<std::int32_t>(rng.next() % 60) - 30,
                         static_cast<std::int32_t>(rng.next() % 60) - 30);
  Votes votes;
  std::vector<rvloss::Bin> peaks;
  for (auto _ : state) {
    votes.clear();
    for (auto k : keys) votes.add(k);
    votes.finalize();
    rvloss::PeakNms{}.select(votes, 10, peaks);
    benchmark::DoNotOptimize(peaks.data());
  }
  state.SetItemsProcessed(state.iterations() * state.range(0));
}

template <class Policy>
void BM_Compute(benchmark::State& state) {
  run_compute<Policy>(state, pair_of(state.range(0)), static_cast<int>(state.range(1)));
}

void BM_ComputeWorkspace(benchmark::State& state) {
  run_compute<rvloss::DefaultPolicy>(state, pair_of(state.range(0)),
                                     static_cast<int>(state.range(1)), true);
}

void BM_ComputeData(benchmark::State& state, const bench::Pair* p) {
  run_compute<rvloss::DefaultPolicy>(state, *p, static_cast<int>(state.range(0)));
}

void BM_ComputeDataWorkspace(benchmark::State& state, const bench::Pair* p) {
  run_compute<rvloss::DefaultPolicy>(state, *p, static_cast<int>(state.range(0)), true);
}

bench::Pair load_pair(const std::string& dir) {
  namespace npy = rvloss::npy;
  bench::Pair p;
  p.P0 = npy::load_matrix<double>(dir + "/P0.npy", 3);
  p.P1 = npy::load_matrix<double>(dir + "/P1.npy", 3);
  p.F0 = npy::load_matrix<double>(dir + "/F0.npy", 3);
  p.c0 = npy::load_labels(dir + "/c0.npy");
  p.c1 = npy::load_labels(dir + "/c1.npy");
  return p;
}

void BM_Refine(benchmark::State& state) {
  const auto& p = pair_of(state.range(0));
  rvloss::Options opt;
  opt.num_threads = static_cast<int>(state.range(1));
  for (auto _ : state)
    benchmark::DoNotOptimize(rvloss::refine(p.P0, p.P1, p.F0, p.c0, opt).rigid.data());
}

void BM_Dbscan(benchmark::State& state) {
  const auto& p = pair_of(state.range(0));
  for (auto _ : state)
    benchmark::DoNotOptimize(rvloss::dbscan(p.P0, 0.5, 5, static_cast<int>(state.range(1))).data());
}

struct HashPolicy : rvloss::DefaultPolicy {
  using votes_type = rvloss::HashVotes;
};

}  // namespace

BENCHMARK(BM_KdTreeBuild)->Arg(40000)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_KdTreeGuidedNearest)
    ->Args({40000, 0})
    ->Args({40000, 1})
    ->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Votes<rvloss::SortedVotes>)->Arg(1000)->Arg(50000);
BENCHMARK(BM_Votes<rvloss::HashVotes>)->Arg(1000)->Arg(50000);
BENCHMARK(BM_Compute<rvloss::DefaultPolicy>)
    ->ArgsProduct({{10000, 40000, 80000, 100000}, {1, 2}})
    ->ArgNames({"n", "threads"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_Compute<HashPolicy>)
    ->Args({40000, 1})
    ->ArgNames({"n", "threads"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
// After the one-shot cases: a kept Workspace leaves the allocator warm for later cases.
BENCHMARK(BM_ComputeWorkspace)
    ->ArgsProduct({{40000, 80000}, {1, 2}})
    ->ArgNames({"n", "threads"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_Refine)->Args({40000, 1})->ArgNames({"n", "threads"})->Unit(benchmark::kMillisecond);
BENCHMARK(BM_Dbscan)
    ->Args({40000, 1})
    ->Args({40000, 2})
    ->ArgNames({"n", "threads"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();

int main(int argc, char** argv) {
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  std::unique_ptr<bench::Pair> data;
  if (const char* dir = std::getenv("RVLOSS_BENCH_DATA")) {
    data = std::make_unique<bench::Pair>(load_pair(dir));
    benchmark::RegisterBenchmark("BM_ComputeData", BM_ComputeData, data.get())
        ->ArgName("threads")
        ->Arg(1)
        ->Arg(2)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
    benchmark::RegisterBenchmark("BM_ComputeDataWorkspace", BM_ComputeDataWorkspace, data.get())
        ->ArgName("threads")
        ->Arg(1)
        ->Arg(2)
        ->Unit(benchmark::kMillisecond)
        ->UseRealTime();
  }
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
}
