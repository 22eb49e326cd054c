// Google Benchmark suite of voting variants: vote containers (sorted keys, hash map, a dense
// grid local to each cluster's vote bounds, the paper's dense c x m x n grid), NMS (3 x 3 peak
// suppression, the paper's max-pool), k = 1..20 and step policies in compute(), compute() at
// 10k to 160k points, and NN structures for the guided queries.
// Run: build/release/bench/rvloss_variants_bench [--benchmark_filter=...]
// Vote benchmarks count the stage-1 votes of the benchmark's 40k synthetic pair (real GRF keys).

#include <benchmark/benchmark.h>

#include <algorithm>
#include <map>
#include <memory>
#include <nanoflann.hpp>
#include <rvloss/rvloss.hpp>
#include <vector>

#include "bench_compute.hpp"

namespace {

using bench::pair_of;

/// Stage-1 votes of the 40k pair's forward direction, grouped by cluster.
struct StageOneVotes {
  std::vector<std::vector<rvloss::Key>> clusters;
  std::size_t votes = 0;
};

const StageOneVotes& stage_one_votes() {
  static const StageOneVotes v = [] {
    const auto& p = pair_of(40000);
    const rvloss::VotePlan plan = rvloss::make_plan(p.P0, p.c0, {}, rvloss::DefaultPolicy{},
                                                    rvloss::detail::motion_bound(p.P0, p.P1));
    const rvloss::KdTree<double> tree(p.P1);
    std::vector<rvloss::TreePos> nn;
    std::vector<rvloss::Key> keys;
    rvloss::guided_motions(p.P0, tree, p.F0, plan, 1, plan.clusters.order, nn, keys);
    StageOneVotes out;
    const auto& ci = plan.clusters;
    for (std::size_t c = 0; c < ci.size(); ++c)
      out.clusters.emplace_back(keys.begin() + ci.offsets[c], keys.begin() + ci.offsets[c + 1]);
    out.votes = keys.size();
    return out;
  }();
  return v;
}

/// Always counts on a dense grid local to the cluster's own (ix, iy) bounds.
class LocalGridVotes {
 public:
  void clear() {
    keys_.clear();
    bins_.clear();
  }
  void add(rvloss::Key key) { keys_.push_back(key); }
  void finalize() {
    if (keys_.empty()) return;
    x0_ = x1_ = rvloss::key_x(keys_[0]);
    y0_ = y1_ = rvloss::key_y(keys_[0]);
    for (const rvloss::Key k : keys_) {
      x0_ = std::min(x0_, rvloss::key_x(k)), x1_ = std::max(x1_, rvloss::key_x(k));
      y0_ = std::min(y0_, rvloss::key_y(k)), y1_ = std::max(y1_, rvloss::key_y(k));
    }
    h_ = static_cast<std::size_t>(y1_ - y0_ + 1);
    grid_.assign(static_cast<std::size_t>(x1_ - x0_ + 1) * h_, 0u);
    for (const rvloss::Key k : keys_) ++grid_[cell(rvloss::key_x(k), rvloss::key_y(k))];
    for (std::size_t c = 0; c < grid_.size(); ++c)
      if (grid_[c])
        bins_.push_back({rvloss::make_key(x0_ + static_cast<std::int32_t>(c / h_),
                                          y0_ + static_cast<std::int32_t>(c % h_)),
                         grid_[c]});
    cells_ = std::max(cells_, grid_.size());
  }
  const std::vector<rvloss::Bin>& bins() const { return bins_; }
  std::uint32_t count(rvloss::Key key) const {
    const std::int32_t x = rvloss::key_x(key), y = rvloss::key_y(key);
    return x < x0_ || x > x1_ || y < y0_ || y > y1_ ? 0u : grid_[cell(x, y)];
  }
  std::size_t max_cells() const { return cells_; }

 private:
  std::size_t cell(std::int32_t x, std::int32_t y) const {
    return static_cast<std::size_t>(x - x0_) * h_ + static_cast<std::size_t>(y - y0_);
  }
  std::vector<rvloss::Key> keys_;
  std::vector<rvloss::Bin> bins_;
  std::vector<std::uint32_t> grid_;
  std::int32_t x0_ = 0, x1_ = 0, y0_ = 0, y1_ = 0;
  std::size_t h_ = 1, cells_ = 0;
};

/// Sorted keys only (SortedVotes without its local-grid shortcut).
class SortOnlyVotes {
 public:
  void clear() {
    keys_.clear();
    bins_.clear();
  }
  void add(rvloss::Key key) { keys_.push_back(key); }
  void finalize() { rvloss::count_sorted(keys_, bins_); }
  const std::vector<rvloss::Bin>& bins() const { return bins_; }
  std::uint32_t count(rvloss::Key key) const {
    const auto it = std::lower_bound(bins_.begin(), bins_.end(), key,
                                     [](const rvloss::Bin& b, rvloss::Key k) { return b.key < k; });
    return it != bins_.end() && it->key == key ? it->count : 0u;
  }

 private:
  std::vector<rvloss::Key> keys_;
  std::vector<rvloss::Bin> bins_;
};

/// Per-cluster histogram with `Votes`, then `Nms` top-k (k = 10): the stage-1 vote of every
/// cluster of the 40k pair.
template <class Votes, class Nms>
void BM_StageOneVote(benchmark::State& state) {
  const auto& v = stage_one_votes();
  Votes votes;
  std::vector<rvloss::Bin> peaks;
  std::size_t found = 0;
  for (auto _ : state) {
    found = 0;
    for (const auto& keys : v.clusters) {
      votes.clear();
      for (const rvloss::Key k : keys) votes.add(k);
      votes.finalize();
      Nms{}.select(votes, 10, peaks);
      found += peaks.size();
    }
    benchmark::DoNotOptimize(found);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(v.votes));
  state.counters["clusters"] = static_cast<double>(v.clusters.size());
  state.counters["candidates"] = static_cast<double>(found);
}

/// The paper's listing: one dense grid of c x m x n counters over the global (ix, iy) bounds
/// of all votes, 3 x 3 peak suppression by lookup in it, top-k per cluster. `grid_MiB` is the
/// grid's memory.
void BM_StageOneVoteDenseGlobal(benchmark::State& state) {
  const auto& v = stage_one_votes();
  std::int32_t x0 = std::numeric_limits<std::int32_t>::max(), x1 = -x0, y0 = x0, y1 = -x0;
  for (const auto& keys : v.clusters)
    for (const rvloss::Key k : keys) {
      x0 = std::min(x0, rvloss::key_x(k)), x1 = std::max(x1, rvloss::key_x(k));
      y0 = std::min(y0, rvloss::key_y(k)), y1 = std::max(y1, rvloss::key_y(k));
    }
  const auto m = static_cast<std::size_t>(x1 - x0 + 1), n = static_cast<std::size_t>(y1 - y0 + 1);
  const std::size_t c = v.clusters.size();
  std::vector<std::uint32_t> grid;
  std::vector<rvloss::Bin> peaks;
  for (auto _ : state) {
    grid.assign(c * m * n, 0u);
    std::size_t found = 0;
    for (std::size_t k = 0; k < c; ++k) {
      std::uint32_t* g = grid.data() + k * m * n;
      for (const rvloss::Key key : v.clusters[k])
        ++g[static_cast<std::size_t>(rvloss::key_x(key) - x0) * n +
            static_cast<std::size_t>(rvloss::key_y(key) - y0)];
      const auto at = [&](std::int64_t x, std::int64_t y) -> std::uint32_t {
        return x < 0 || y < 0 || x >= static_cast<std::int64_t>(m) ||
                       y >= static_cast<std::int64_t>(n)
                   ? 0u
                   : g[static_cast<std::size_t>(x) * n + static_cast<std::size_t>(y)];
      };
      peaks.clear();
      for (std::size_t x = 0; x < m; ++x)
        for (std::size_t y = 0; y < n; ++y) {
          const std::uint32_t here = g[x * n + y];
          if (!here) continue;
          const rvloss::Bin b{rvloss::make_key(x0 + static_cast<std::int32_t>(x),
                                               y0 + static_cast<std::int32_t>(y)),
                              here};
          bool survives = true;
          for (int dx = -1; dx <= 1 && survives; ++dx)
            for (int dy = -1; dy <= 1 && survives; ++dy)
              if (dx || dy)
                survives = !rvloss::ranks_before(
                    {rvloss::shift_key(b.key, dx, dy),
                     at(static_cast<std::int64_t>(x) + dx, static_cast<std::int64_t>(y) + dy)},
                    b);
          if (survives) peaks.push_back(b);
        }
      rvloss::PeakNms::keep_best(peaks, 10);
      found += peaks.size();
    }
    benchmark::DoNotOptimize(found);
  }
  state.SetItemsProcessed(state.iterations() * static_cast<std::int64_t>(v.votes));
  state.counters["grid_MiB"] =
      static_cast<double>(c * m * n * sizeof(std::uint32_t)) / (1024.0 * 1024.0);
}

/// Policies for compute(): k fixed per run, and a voting step that grows with range.
template <int K>
struct FixedK : rvloss::DefaultPolicy {
  rvloss::VoteOptions params(const rvloss::ClusterInfo&, const rvloss::Options& o) const {
    return {o.voting_step, K};
  }
};
struct RangeStep : rvloss::DefaultPolicy {
  rvloss::VoteOptions params(const rvloss::ClusterInfo& c, const rvloss::Options& o) const {
    return {o.voting_step * std::max(1.0, c.centroid.head<2>().norm() / 20.0), o.k};
  }
};
struct SizeK : rvloss::DefaultPolicy {
  rvloss::VoteOptions params(const rvloss::ClusterInfo& c, const rvloss::Options&) const {
    return {0.01, c.size < 50 ? 3 : c.size < 1000 ? 10 : 20};
  }
};

template <class Policy>
void BM_ComputePolicy(benchmark::State& state) {
  bench::run_compute<Policy>(state, pair_of(state.range(0)), static_cast<int>(state.range(1)));
}

/// compute() cases at 40k points on one thread.
void at_40k(benchmark::internal::Benchmark* b) {
  b->Args({40000, 1})->ArgNames({"n", "threads"})->Unit(benchmark::kMillisecond)->UseRealTime();
}

/// nanoflann's own single-NN search (KNNResultSet of 1) over P1 for the guided queries P0 + F0,
/// in the cloud's scan order or spatially ordered (P0's Morton order).
struct Adaptor {
  const Eigen::MatrixX3d* m;
  std::size_t kdtree_get_point_count() const { return static_cast<std::size_t>(m->rows()); }
  double kdtree_get_pt(std::size_t i, std::size_t d) const {
    return (*m)(static_cast<Eigen::Index>(i), static_cast<Eigen::Index>(d));
  }
  template <class B>
  bool kdtree_get_bbox(B&) const {
    return false;
  }
};

void BM_GuidedNN(benchmark::State& state) {
  const auto& p = pair_of(state.range(0));
  const int structure = static_cast<int>(state.range(1));  // 0 nanoflann, 1 rvloss KdTree
  const bool spatial = state.range(2) != 0;
  std::vector<std::uint32_t> order(static_cast<std::size_t>(p.P0.rows()));
  for (std::uint32_t i = 0; i < order.size(); ++i) order[i] = i;
  if (spatial) order = rvloss::spatial_order(p.P0);
  const Adaptor adaptor{&p.P1};
  using Nano = nanoflann::KDTreeSingleIndexAdaptor<nanoflann::L2_Simple_Adaptor<double, Adaptor>,
                                                   Adaptor, 3, std::uint32_t>;
  const Nano nano(3, adaptor, nanoflann::KDTreeSingleIndexAdaptorParams(10));
  const rvloss::KdTree<double> tree(p.P1);
  for (auto _ : state) {
    std::uint64_t acc = 0;
    std::uint32_t prev = 0;
    for (std::size_t k = 0; k < order.size(); ++k) {
      const Eigen::Vector3d q = (p.P0.row(order[k]) + p.F0.row(order[k])).transpose();
      if (structure == 0) {
        std::uint32_t idx = 0;
        double d = 0;
        nanoflann::KNNResultSet<double, std::uint32_t> result(1);
        result.init(&idx, &d);
        nano.findNeighbors(result, q.data(), {});  // any nanoflann 1.4-1.12
        prev = idx;
      } else {
        prev = k == 0 ? tree.nearest(q) : tree.nearest(q, prev);
      }
      acc += prev;
    }
    benchmark::DoNotOptimize(acc);
  }
  state.SetItemsProcessed(state.iterations() * p.P0.rows());
  state.SetLabel(std::string(structure == 0 ? "nanoflann" : "rvloss KdTree, hinted") +
                 (spatial ? ", Morton order" : ", scan order"));
}

}  // namespace

BENCHMARK(BM_StageOneVote<rvloss::SortedVotes, rvloss::PeakNms>)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StageOneVote<SortOnlyVotes, rvloss::PeakNms>)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StageOneVote<rvloss::HashVotes, rvloss::PeakNms>)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StageOneVote<LocalGridVotes, rvloss::PeakNms>)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StageOneVote<rvloss::SortedVotes, rvloss::MaxPoolNms>)->Unit(benchmark::kMicrosecond);
BENCHMARK(BM_StageOneVoteDenseGlobal)->Unit(benchmark::kMillisecond);
BENCHMARK(BM_ComputePolicy<FixedK<1>>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<FixedK<3>>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<FixedK<5>>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<FixedK<10>>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<FixedK<20>>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<RangeStep>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<SizeK>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<rvloss::PaperMaxPoolPolicy>)->Apply(at_40k);
BENCHMARK(BM_ComputePolicy<rvloss::DefaultPolicy>)
    ->ArgsProduct({{10000, 40000, 80000, 160000}, {1, 2}})
    ->ArgNames({"n", "threads"})
    ->Unit(benchmark::kMillisecond)
    ->UseRealTime();
BENCHMARK(BM_GuidedNN)
    ->ArgsProduct({{80000}, {0, 1}, {0, 1}})
    ->ArgNames({"n", "structure", "spatial"})
    ->Unit(benchmark::kMillisecond);

BENCHMARK_MAIN();
