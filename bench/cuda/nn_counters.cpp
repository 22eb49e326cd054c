// Work of the CUDA backend's nearest-neighbour searches per compute(), counted on Thrust's OMP
// system (the CPU proxy for GPU time): per stage, the searches, distance evaluations, non-empty
// cells visited and row lookups per search, and the most distance evaluations of one search.
// Pairs: av2-demo (ground removed, DBSCAN 0.5 m / 5 clusters, estimate0 as the flow) and the
// synthetic benchmark pair of about 80k points per sweep; bidirectional, k = 10.
//   rvloss_cuda_nn_counters [SHARED_DIR]     (default: RVLOSS_SHARED_DIR of the build)
#include <Eigen/Core>
#include <cstdint>
#include <cstdio>
#include <fstream>
#include <rvloss/cluster/dbscan.hpp>
#include <rvloss/cuda/rvloss.cuh>
#include <rvloss/io/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <string>

#include "../bench_scene.hpp"

namespace {

struct FloatPair {
  Eigen::MatrixX3f P0, P1, F0;
  Eigen::VectorXi c0, c1;
};

Eigen::MatrixX3f without_ground(const Eigen::MatrixX3f& m, const Eigen::VectorXi& ground) {
  Eigen::MatrixX3f out(static_cast<Eigen::Index>((ground.array() == 0).count()), 3);
  Eigen::Index r = 0;
  for (Eigen::Index i = 0; i < m.rows(); ++i)
    if (ground[i] == 0) out.row(r++) = m.row(i);
  return out;
}

FloatPair av2_demo(const std::string& dir) {
  namespace npy = rvloss::npy;
  const Eigen::VectorXi g0 = npy::load_labels(dir + "/ground0.npy");
  const Eigen::VectorXi g1 = npy::load_labels(dir + "/ground1.npy");
  FloatPair p;
  p.P0 = without_ground(npy::load_matrix<float>(dir + "/pc0.npy", 3), g0);
  p.P1 = without_ground(npy::load_matrix<float>(dir + "/pc1.npy", 3), g1);
  p.F0 = without_ground(npy::load_matrix<float>(dir + "/estimate0.npy", 3), g0);
  p.c0 = rvloss::dbscan(p.P0, 0.5, 5);
  p.c1 = rvloss::dbscan(p.P1, 0.5, 5);
  return p;
}

FloatPair synthetic(Eigen::Index n) {
  const bench::Pair p = bench::make_pair(n);
  return {p.P0.cast<float>(), p.P1.cast<float>(), p.F0.cast<float>(), p.c0, p.c1};
}

void report(const char* name, const FloatPair& p) {
  namespace d = rvloss::cuda::detail;
  d::NnStats& stats = d::NnStats::get();
  stats.stages.clear();
  stats.current = nullptr;
  const rvloss::Options opt;  // bidirectional, k = 10
  const rvloss::Result<float> dev = rvloss::cuda::compute(p.P0, p.P1, p.F0, p.c0, p.c1, opt);
  const rvloss::Result<float> cpu = rvloss::compute(p.P0, p.P1, p.F0, p.c0, p.c1, opt);
  const bool same = cpu.rigid0 == dev.rigid0 && cpu.free0 == dev.free0 &&
                    cpu.rigid1 == dev.rigid1 && cpu.free1 == dev.free1 && cpu.nn == dev.nn;
  std::printf("%s: %ld + %ld points; pseudo labels and nn %s the CPU backend's\n", name,
              static_cast<long>(p.P0.rows()), static_cast<long>(p.P1.rows()),
              same ? "equal" : "DIFFER FROM");
  std::printf("  %-12s %10s %12s %10s %10s %10s\n", "stage", "searches", "dist/search",
              "cells/srch", "lookups/s", "max dist");
  std::uint64_t searches = 0, distances = 0, cells = 0, lookups = 0, worst = 0;
  for (const char* stage : {"stage1", "stage2", "free", "backward_nn"}) {
    const d::NnTotals& t = stats.stages[stage];
    const double n = static_cast<double>(t.searches.load());
    std::printf("  %-12s %10llu %12.1f %10.1f %10.1f %10llu\n", stage,
                static_cast<unsigned long long>(t.searches.load()),
                static_cast<double>(t.distances.load()) / n,
                static_cast<double>(t.cells.load()) / n, static_cast<double>(t.lookups.load()) / n,
                static_cast<unsigned long long>(t.max_distances.load()));
    searches += t.searches;
    distances += t.distances;
    cells += t.cells;
    lookups += t.lookups;
    worst = std::max<std::uint64_t>(worst, t.max_distances);
  }
  const double n = static_cast<double>(searches);
  std::printf("  %-12s %10llu %12.1f %10.1f %10.1f %10llu\n", "all",
              static_cast<unsigned long long>(searches), static_cast<double>(distances) / n,
              static_cast<double>(cells) / n, static_cast<double>(lookups) / n,
              static_cast<unsigned long long>(worst));
  std::printf("  distance evaluations per compute(): %.3g\n", static_cast<double>(distances));
}

}  // namespace

int main(int argc, char** argv) {
#ifdef RVLOSS_SHARED_DIR
  std::string shared = RVLOSS_SHARED_DIR;
#else
  std::string shared = "../shared";
#endif
  if (argc > 1) shared = argv[1];
  const std::string dir = shared + "/data/av2-demo";
  if (std::ifstream(dir + "/pc0.npy").good())
    report("av2-demo", av2_demo(dir));
  else
    std::printf("av2-demo: not found in %s (skipped)\n", dir.c_str());
  report("synthetic 80k", synthetic(80000));
  return 0;
}
