#pragma once
// Benchmark inputs: a synthetic LiDAR pair of about n points per sweep, clustered with DBSCAN
// (eps 0.5 m, 5 points), guided by the ground truth plus 0.1 m Gaussian noise per axis (a
// half-trained network). The same function feeds the benchmarks and `rvloss_bench_scene`, which
// writes the pair as .npy for the numpy baseline.

#include <Eigen/Core>
#include <cstdint>
#include <rvloss/cluster/dbscan.hpp>
#include <rvloss/synthetic/scene.hpp>

namespace bench {

struct Pair {
  Eigen::MatrixX3d P0, P1, F0, gt0;
  Eigen::VectorXi c0, c1;
};

inline Pair make_pair(Eigen::Index n, std::uint64_t seed = 1) {
  const rvloss::ScenePair s = rvloss::make_scene_with_points(n, seed);
  Pair p;
  p.P0 = s.P0;
  p.P1 = s.P1;
  p.gt0 = s.flow0;
  p.c0 = rvloss::dbscan(p.P0, 0.5, 5);
  p.c1 = rvloss::dbscan(p.P1, 0.5, 5);
  rvloss::SplitMix64 rng(seed * 7919 + 17);
  p.F0 = p.gt0;
  for (Eigen::Index i = 0; i < p.F0.rows(); ++i)
    for (int a = 0; a < 3; ++a) p.F0(i, a) += 0.1 * rng.gaussian();
  return p;
}

}  // namespace bench
