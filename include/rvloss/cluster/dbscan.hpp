#pragma once
/// \file cluster/dbscan.hpp
/// rvloss::dbscan(): density-based clustering on the KD-tree, so that clouds can be clustered
/// without a preprocessing pass (HDBSCAN is in hdbscan.hpp).

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/errors.hpp"
#include "rvloss/points/checks.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/util/parallel.hpp"

namespace rvloss {

/// DBSCAN of `points` (#points by 3): a point is a core point when at least `min_points` points
/// (itself included) lie within distance `eps` (metres). Clusters are the connected core
/// points plus the border points they reach; noise is -1. Points are visited in index order:
/// clusters are numbered 0, 1, ... by their smallest core point, and a border point reached by
/// several clusters joins the one numbered first. Output does not depend on `num_threads`.
/// Distances are compared squared, in the cloud's scalar type: |p_i - p_j|^2 <= eps^2.
/// Throws rvloss::invalid_argument for eps not finite or <= 0, min_points < 1, num_threads < 0,
/// non-finite coordinates or coordinates beyond 2^60 (float) / 2^508 (double).
template <class Cloud>
Eigen::VectorXi dbscan(const Cloud& points, double eps, int min_points, int num_threads = 0) {
  using Scalar = traits::scalar_t<Cloud>;
  detail::require(std::isfinite(eps) && eps > 0, "eps", "must be finite and > 0, got ", eps);
  detail::require(min_points >= 1, "min_points", "must be >= 1, got ", min_points);
  detail::require(num_threads >= 0, "num_threads", "must be >= 0, got ", num_threads);
  detail::check_magnitude<Scalar>(detail::check_cloud(points, "points"), "points");
  const Eigen::Index n = traits::size(points);
  Eigen::VectorXi labels = Eigen::VectorXi::Constant(n, -1);
  if (n == 0) return labels;

  const KdTree<Scalar> tree(points);
  // eps^2 in Scalar; beyond its range every (finite) squared distance is within.
  const double e2 = eps * eps;
  const Scalar r2 = e2 < static_cast<double>(std::numeric_limits<Scalar>::max())
                        ? static_cast<Scalar>(e2)
                        : std::numeric_limits<Scalar>::max();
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
