// Google Benchmark cases for rvloss::hdbscan.
//
//   BM_HdbscanClustered/threads:T   60,000-point synthetic clustered cloud (fixed seed),
//                                   OpenSceneFlow preset, T = 1 and 2 worker threads.
//   BM_HdbscanAv2Sweep/threads:T    the non-ground points of ../shared/data/av2-demo pc0.npy
//                                   (53,000 points), registered only when the folder is found
//                                   (next to the repository, or relative to the working dir).

#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <filesystem>
#include <random>
#include <string>
#include <vector>

#include "rvloss/cluster/hdbscan.hpp"
#include "rvloss/io/npy.hpp"

namespace {

// Car-sized boxes sampled on their surfaces, poles, a few walls, Gaussian clutter and sparse
// noise over a 100 m x 100 m area: 60,000 points.
Eigen::MatrixX3d clustered_cloud() {
  constexpr int kPoints = 60000;
  std::mt19937 gen(42);
  std::uniform_real_distribution<double> u(-0.5, 0.5), xy(-50.0, 50.0), unit(0.0, 1.0);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::vector<Eigen::RowVector3d> pts;
  pts.reserve(kPoints);
  for (int b = 0; b < 90; ++b) {  // vehicles: 90 x 400 points on box surfaces
    const Eigen::RowVector3d c(xy(gen), xy(gen), 0.8);
    const Eigen::RowVector3d size(4.5, 1.9, 1.6);
    for (int i = 0; i < 400; ++i) {
      Eigen::RowVector3d q(u(gen), u(gen), u(gen));
      const int face = static_cast<int>(unit(gen) * 3.0) % 3;
      q[face] = q[face] < 0 ? -0.5 : 0.5;
      pts.push_back(c + q.cwiseProduct(size) +
                    0.02 * Eigen::RowVector3d(normal(gen), normal(gen), normal(gen)));
    }
  }
  for (int p = 0; p < 60; ++p) {  // poles: 60 x 50 points
    const double x = xy(gen), y = xy(gen);
    for (int i = 0; i < 50; ++i)
      pts.emplace_back(x + 0.05 * normal(gen), y + 0.05 * normal(gen), 4.0 * unit(gen));
  }
  for (int w = 0; w < 4; ++w) {  // walls: 4 x 3000 points
    const double y = -45.0 + 30.0 * w;
    for (int i = 0; i < 3000; ++i)
      pts.emplace_back(xy(gen), y + 0.03 * normal(gen), 3.0 * unit(gen));
  }
  for (int g = 0; g < 50; ++g) {  // vegetation-like clutter: 50 x 200 points
    const Eigen::RowVector3d c(xy(gen), xy(gen), 1.5);
    const double s = 0.3 + unit(gen);
    for (int i = 0; i < 200; ++i)
      pts.push_back(c + s * Eigen::RowVector3d(normal(gen), normal(gen), 0.5 * normal(gen)));
  }
  while (pts.size() < static_cast<std::size_t>(kPoints))
    pts.emplace_back(xy(gen), xy(gen), 4.0 * unit(gen));
  Eigen::MatrixX3d P(kPoints, 3);
  for (int i = 0; i < kPoints; ++i) P.row(i) = pts[static_cast<std::size_t>(i)];
  return P;
}

void run(benchmark::State& state, const Eigen::MatrixX3d& P) {
  rvloss::HdbscanOptions params = rvloss::HdbscanOptions::opensceneflow();
  params.num_threads = static_cast<int>(state.range(0));
  int clusters = 0;
  for (auto _ : state) {
    const rvloss::HdbscanResult r = rvloss::hdbscan_full(P, params);
    clusters = r.num_clusters;
    benchmark::DoNotOptimize(r.labels.data());
  }
  state.counters["points"] = static_cast<double>(P.rows());
  state.counters["clusters"] = clusters;
  state.SetItemsProcessed(state.iterations() * P.rows());
}

void BM_HdbscanClustered(benchmark::State& state) {
  static const Eigen::MatrixX3d P = clustered_cloud();
  run(state, P);
}
BENCHMARK(BM_HdbscanClustered)->ArgName("threads")->Arg(1)->Arg(2)->Unit(benchmark::kMillisecond);

std::string av2_folder() {
  namespace fs = std::filesystem;
  const fs::path here = fs::path(__FILE__).parent_path();
  for (const fs::path& p : {here / ".." / ".." / "shared" / "data" / "av2-demo",
                            fs::path("..") / "shared" / "data" / "av2-demo"}) {
    std::error_code ec;
    if (fs::exists(p / "pc0.npy", ec) && fs::exists(p / "ground0.npy", ec)) return p.string();
  }
  return {};
}

Eigen::MatrixX3d av2_non_ground(const std::string& folder) {
  const auto pc = rvloss::npy::load_matrix<double>(folder + "/pc0.npy", 3);
  const Eigen::VectorXi ground = rvloss::npy::load_labels(folder + "/ground0.npy");
  Eigen::MatrixX3d P((ground.array() == 0).count(), 3);
  for (Eigen::Index i = 0, r = 0; i < pc.rows(); ++i)
    if (ground[i] == 0) P.row(r++) = pc.row(i);
  return P;
}

const bool kAv2Registered = [] {
  const std::string folder = av2_folder();
  if (folder.empty()) return false;
  benchmark::RegisterBenchmark("BM_HdbscanAv2Sweep",
                               [folder](benchmark::State& state) {
                                 static const Eigen::MatrixX3d P = av2_non_ground(folder);
                                 run(state, P);
                               })
      ->ArgName("threads")
      ->Arg(1)
      ->Arg(2)
      ->Unit(benchmark::kMillisecond);
  return true;
}();

}  // namespace

BENCHMARK_MAIN();
