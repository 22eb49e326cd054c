#pragma once
/// \file dbscan.hpp
/// rvloss::dbscan(): density-based clustering on the KD-tree, so that clouds can be clustered
/// without a preprocessing pass (HDBSCAN is in hdbscan.hpp).

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/kdtree.hpp"
#include "rvloss/parallel.hpp"
#include "rvloss/points.hpp"

namespace rvloss {

/// DBSCAN of `P` (#P by 3): a point is a core point when at least `min_points` points
/// (itself included) lie within distance `eps` (metres). Clusters are the connected core
/// points plus the border points they reach; noise is -1. Points are visited in index order:
/// clusters are numbered 0, 1, ... by their smallest core point, and a border point reached by
/// several clusters joins the one numbered first. Output does not depend on `num_threads`.
template <class Cloud>
Eigen::VectorXi dbscan(const Cloud& P, double eps, int min_points, int num_threads = 0) {
  using Scalar = traits::scalar_t<Cloud>;
  detail::require(std::isfinite(eps) && eps > 0, "eps", "must be finite and > 0, got ", eps);
  detail::require(min_points >= 1, "min_points", "must be >= 1, got ", min_points);
  detail::require(num_threads >= 0, "num_threads", "must be >= 0, got ", num_threads);
  detail::check_cloud(P, "P");
  const Eigen::Index n = traits::size(P);
  Eigen::VectorXi labels = Eigen::VectorXi::Constant(n, -1);
  if (n == 0) return labels;

  const KdTree<Scalar> tree(P);
  const auto r2 = static_cast<Scalar>(eps * eps);
  std::vector<std::uint8_t> core(static_cast<std::size_t>(n), 0);
  parallel_for(static_cast<std::size_t>(n), num_threads, 256,
               [&](std::size_t b, std::size_t e, int) {
                 for (std::size_t i = b; i < e; ++i) {
                   int count = 0;
                   tree.radius_visit(tree.point(static_cast<std::uint32_t>(i)), r2,
                                     [&](std::uint32_t) { ++count; });
                   core[i] = count >= min_points;
                 }
               });

  std::vector<std::uint32_t> frontier;
  int next = 0;
  for (Eigen::Index seed = 0; seed < n; ++seed) {
    if (!core[static_cast<std::size_t>(seed)] || labels[seed] >= 0) continue;
    const int id = next++;
    labels[seed] = id;
    frontier.assign(1, static_cast<std::uint32_t>(seed));
    for (std::size_t f = 0; f < frontier.size(); ++f) {
      tree.radius_visit(tree.point(frontier[f]), r2, [&](std::uint32_t j) {
        if (labels[j] >= 0) return;
        labels[j] = id;
        if (core[j]) frontier.push_back(j);
      });
    }
  }
  return labels;
}

}  // namespace rvloss
