#pragma once
// What the examples (rvloss_demo, rvloss_train, rvloss-refine) share beyond the parser: the
// clustering they offer (--cluster, --eps, --min-points), the vote settings (--k, --step,
// --threads) and the selection of non-ground rows. The clustering itself is in clustering.hpp
// (it includes the clustering headers, which parsing alone does not need).

#include <Eigen/Core>
#include <cstdio>
#include <rvloss/options.hpp>
#include <string>

#include "cli.hpp"

namespace examples {

/// Clusters for the runoff vote: HDBSCAN with OpenSceneFlow's settings (min_cluster_size 20,
/// cluster_selection_epsilon 0.7 m) or DBSCAN.
struct Clustering {
  std::string method = "hdbscan";  ///< "hdbscan" or "dbscan"
  double eps = 0.5;                ///< DBSCAN radius (m)
  int min_points = 5;              ///< DBSCAN core points

  /// Declares --cluster (its help `what`), --eps and --min-points on `p`.
  void declare(cli::Parser& p, const std::string& what) {
    p.choice("--cluster", method, {"hdbscan", "dbscan"}, what);
    p.number("--eps", "E", eps, "DBSCAN radius in metres");
    p.integer("--min-points", "M", min_points, "DBSCAN core points");
  }

  /// The method and its settings, e.g. "DBSCAN (eps 0.50 m, 5 points)".
  std::string name() const {
    char buf[96];
    if (method == "dbscan")
      std::snprintf(buf, sizeof buf, "DBSCAN (eps %.2f m, %d points)", eps, min_points);
    else
      std::snprintf(buf, sizeof buf, "HDBSCAN (min_cluster_size 20, epsilon 0.7 m)");
    return buf;
  }
};

/// Declares --k, --step and --threads, which set `opt`.
inline void declare_vote_options(cli::Parser& p, rvloss::Options& opt) {
  p.integer("--k", "K", opt.k, "stage-1 candidates per cluster");
  p.number("--step", "S", opt.voting_step, "voting step in metres");
  p.integer("--threads", "T", opt.num_threads, "worker threads, 0 = all cores", 0);
}

/// Rows of `m` where `keep` is non-zero (`keep` has one entry per row).
template <class Mat>
Mat select_rows(const Mat& m, const Eigen::VectorXi& keep) {
  Mat out((keep.array() != 0).count(), m.cols());
  for (Eigen::Index i = 0, r = 0; i < m.rows(); ++i)
    if (keep[i]) out.row(r++) = m.row(i);
  return out;
}

}  // namespace examples
