#pragma once
// The clusters the examples' runoff votes use, as chosen on the command line (options.hpp).

#include <Eigen/Core>
#include <rvloss/cluster/dbscan.hpp>
#include <rvloss/cluster/hdbscan.hpp>

#include "options.hpp"

namespace examples {

/// Cluster labels of the rows of `P` (-1 = unclustered) by the method of `c`, on `threads`
/// threads (0 = all cores).
template <class Cloud>
Eigen::VectorXi cluster_labels(const Cloud& P, const Clustering& c, int threads) {
  if (c.method == "dbscan") return rvloss::dbscan(P, c.eps, c.min_points, threads);
  rvloss::HdbscanOptions h = rvloss::HdbscanOptions::opensceneflow();
  h.num_threads = threads;
  return rvloss::hdbscan(P, h);
}

}  // namespace examples
