#pragma once
/// \file cluster/hdbscan.hpp
/// rvloss::hdbscan(): HDBSCAN clustering of a 3-D cloud with the semantics of the Python
/// `hdbscan` package (scikit-learn-contrib, 0.8.x) run with `metric='euclidean'` and an exact
/// minimum spanning tree.
///
/// Definitions (as in the package):
/// - core distance of point i: distance to its `min_samples`-th nearest *other* point, i.e. the
///   last of the `min_samples + 1` nearest neighbours when the point itself is counted first
///   (duplicates count);
/// - mutual reachability: `max(core_i, core_j, |p_i - p_j| / alpha)` (the package's `generic`
///   and `prims_kdtree` definition; its `best`/`boruvka_kdtree` paths ignore `alpha`);
/// - exact minimum spanning tree of the mutual reachability graph, single-linkage tree, tree
///   condensed with `min_cluster_size`, stability `sum (lambda - lambda_birth) * size` with
///   `lambda = 1 / distance`, then excess-of-mass or leaf selection, `cluster_selection_epsilon`
///   and `allow_single_cluster` exactly as the package applies them.
///
/// Algorithm: one KD-tree (bounding box, smallest core distance and smallest index per node)
/// gives the core distances (k-nearest search that skips boxes no closer than the current k-th,
/// so duplicate points cost nothing) and then runs a Boruvka over mutual reachability: each
/// component finds its lightest edge to another component, pruning subtrees by box distance,
/// core distance, component membership and index; points remember their lightest edge while
/// it stays valid. Edges are ordered by (weight, smaller index, larger index), which makes the
/// tree unique, so results do not depend on `num_threads`. Memory is O(#P x min_samples),
/// with #P x (min_samples + 1) at most 2^27 (kMaxNeighbourEntries).
/// Coordinates are used in double precision (the package converts to float64 as well).
///
/// Ties: every edge inside a point's core distance weighs that core distance, so equal weights
/// are common, and the package's output depends on the order in which its MST code meets them
/// (its own `boruvka_kdtree` and `prims_kdtree` disagree on small clusters). Labels therefore
/// match the package up to such ties: on the AV2 demo sweeps with opensceneflow() the adjusted
/// Rand index against either is >= 0.9999 (scripts/hdbscan_parity.py). Given the package's
/// single-linkage tree, everything after it (condensing, stabilities, selection, labels,
/// probabilities, persistence) reproduces the package exactly.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <numeric>
#include <utility>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/points/checks.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/util/parallel.hpp"

namespace rvloss {

/// How flat clusters are read off the condensed tree (the package's `cluster_selection_method`).
enum class ClusterSelection {
  eom,  ///< excess of mass: the most stable non-overlapping clusters
  leaf  ///< the leaves of the condensed cluster tree (finer, more homogeneous clusters)
};

/// Parameters of rvloss::hdbscan(), with the meaning and defaults of `hdbscan.HDBSCAN`.
struct HdbscanOptions {
  /// Smallest group of points that counts as a cluster (>= 2).
  int min_cluster_size = 5;
  /// Neighbourhood size of the core distance (>= 0); 0 means `min_cluster_size` (the package's
  /// `None`). Clamped to #P - 1 like the package does.
  int min_samples = 0;
  /// Distance (metres) below which clusters are not split (>= 0; 0 = off).
  double cluster_selection_epsilon = 0.0;
  /// Distance scaling of mutual reachability (> 0).
  double alpha = 1.0;
  /// Excess of mass (default) or leaf selection.
  ClusterSelection cluster_selection_method = ClusterSelection::eom;
  /// Let excess of mass return the whole cloud as one cluster.
  bool allow_single_cluster = false;
  /// Worker threads (0 = all cores); the result does not depend on it.
  int num_threads = 0;

  /// OpenSceneFlow's / SeFlow's preprocessing settings: `min_cluster_size = 20`,
  /// `cluster_selection_epsilon = 0.7`, everything else default (`alpha = 1`).
  static HdbscanOptions opensceneflow() {
    HdbscanOptions p;
    p.min_cluster_size = 20;
    p.cluster_selection_epsilon = 0.7;
    return p;
  }

  /// The settings OpenSceneFlow lists for its `cluster` field: opensceneflow() with
  /// `alpha = 1.1`. Note: the Python package's default algorithm (`best`, which is
  /// `boruvka_kdtree` in 3-D) does not pass `alpha` on, so Python output made with these
  /// settings and the default algorithm equals opensceneflow(); this preset applies `alpha`.
  static HdbscanOptions opensceneflow_cluster() {
    HdbscanOptions p = opensceneflow();
    p.alpha = 1.1;
    return p;
  }
};

/// The condensed tree in the package's layout: one row per edge, `parent` and `child` are node
/// ids (points 0..#P-1, clusters from #P; the root is #P), `lambda` is 1 / distance at which
/// the child leaves the parent (inf at distance 0), `child_size` the child's number of points.
struct HdbscanCondensedTree {
  Eigen::VectorXi parent;      ///< #R
  Eigen::VectorXi child;       ///< #R
  Eigen::VectorXd lambda;      ///< #R
  Eigen::VectorXi child_size;  ///< #R
};

/// Everything rvloss::hdbscan_full() returns.
struct HdbscanResult {
  /// #P labels: -1 noise, clusters 0..num_clusters-1 in the package's order (by condensed-tree
  /// id, i.e. breadth-first order of the single-linkage tree).
  Eigen::VectorXi labels;
  /// #P membership strengths in [0, 1] (the package's `probabilities_`); 0 for noise.
  Eigen::VectorXd probabilities;
  /// #C per-cluster persistence scores (the package's `cluster_persistence_`).
  Eigen::VectorXd cluster_persistence;
  /// Number of clusters #C. As in the package, the whole cloud selected as one cluster
  /// (allow_single_cluster) may label no point when cluster_selection_epsilon leaves every
  /// point below it.
  int num_clusters = 0;
  /// The condensed tree the clusters were selected from.
  HdbscanCondensedTree condensed_tree;
};

}  // namespace rvloss

#include "rvloss/cluster/detail/hdbscan/mst.inl"
#include "rvloss/cluster/detail/hdbscan/tree.inl"

namespace rvloss {

/// HDBSCAN of `points` (#P by 3, float or double, #P >= 2, finite) with all outputs.
/// Throws rvloss::invalid_argument naming "points" for fewer than 2 points (the package also
/// refuses 0 and 1), non-finite coordinates (the package would silently label those noise) or
/// coordinates beyond 2^508 (8.4e152; squared distances would overflow double), naming
/// "min_samples" when #P x (min_samples + 1) exceeds 2^27 (the neighbour lists' memory), and
/// naming the field for out-of-range parameters. `min_samples` larger than #P - 1 is clamped
/// to #P - 1, as the package does. Distances below about 1e-154 (whose squares underflow) count
/// as 0, like duplicates.
template <class Cloud>
HdbscanResult hdbscan_full(const Cloud& points, const HdbscanOptions& params = {}) {
  using detail::hdb::u32;
  const std::vector<detail::hdb::MstEdge> mst = detail::hdb::hdbscan_mst(points, params);
  const auto n = static_cast<u32>(traits::size(points));
  const detail::hdb::SingleLinkage sl = detail::hdb::single_linkage(mst, n);
  const detail::hdb::Condensed ct =
      detail::hdb::condense(sl, n, static_cast<u32>(params.min_cluster_size));
  HdbscanResult out;
  detail::hdb::select_clusters(ct, n, params, out);
  return out;
}

/// HDBSCAN labels of `points` (#P by 3): #P entries, -1 noise, clusters 0, 1, ... (see
/// hdbscan_full() for errors and numbering).
template <class Cloud>
Eigen::VectorXi hdbscan(const Cloud& points, const HdbscanOptions& params = {}) {
  return hdbscan_full(points, params).labels;
}

/// OpenSceneFlow label convention from rvloss's: -1 (noise) -> 0, cluster c -> c + 1. #P -> #P.
inline Eigen::VectorXi to_opensceneflow_labels(const Eigen::VectorXi& labels) {
  Eigen::VectorXi out(labels.size());
  for (Eigen::Index i = 0; i < labels.size(); ++i) {
    detail::require(labels[i] >= -1 && labels[i] < std::numeric_limits<int>::max(), "labels",
                    "expected -1 or a cluster in [0, INT_MAX), got ", labels[i], " at ", i);
    out[i] = labels[i] + 1;
  }
  return out;
}

/// rvloss label convention from OpenSceneFlow's: 0 (noise) -> -1, cluster c -> c - 1. #P -> #P.
inline Eigen::VectorXi from_opensceneflow_labels(const Eigen::VectorXi& labels) {
  Eigen::VectorXi out(labels.size());
  for (Eigen::Index i = 0; i < labels.size(); ++i) {
    detail::require(labels[i] >= 0, "labels", "expected 0 (noise) or a cluster >= 1, got ",
                    labels[i], " at ", i);
    out[i] = labels[i] - 1;
  }
  return out;
}

}  // namespace rvloss
