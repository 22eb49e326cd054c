#pragma once
/// \file kdtree.hpp
/// Exact 3D nearest-neighbour search over nanoflann (1.4 API). The tree keeps its own packed
/// copy of the points, so any cloud view can be indexed. Ties between equidistant points go to
/// the smallest index, so the answer does not depend on traversal order or on a search hint.

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <nanoflann.hpp>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/parallel.hpp"
#include "rvloss/points.hpp"

namespace rvloss {

/// KD-tree over `#Q by 3` points of type `Scalar` (float or double).
template <class Scalar>
class KdTree {
 public:
  using Index = std::uint32_t;
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;

  /// Indexes the cloud `Q` (any type with `traits`); `Q` may be released afterwards.
  template <class Cloud>
  explicit KdTree(const Cloud& Q, std::size_t leaf_size = 10)
      : KdTree(traits::size(Q), [&](Eigen::Index i) { return traits::point(Q, i); },
               leaf_size) {}

  /// Indexes `n` points produced by `point(i)` (for derived clouds such as `P + F`).
  template <class PointFn>
  KdTree(Eigen::Index n, PointFn&& point, std::size_t leaf_size = 10)
      : xyz_(static_cast<std::size_t>(3 * n)), adaptor_{&xyz_} {
    detail::require(static_cast<std::uint64_t>(n) < std::numeric_limits<Index>::max(), "cloud",
                    "too many points for a 32-bit index: ", n);
    for (Eigen::Index i = 0; i < n; ++i) {
      const Vec3 p = point(i).template cast<Scalar>();
      const auto o = static_cast<std::size_t>(3 * i);
      xyz_[o] = p.x();
      xyz_[o + 1] = p.y();
      xyz_[o + 2] = p.z();
    }
    tree_ = std::make_unique<Tree>(3, adaptor_,
                                   nanoflann::KDTreeSingleIndexAdaptorParams(leaf_size));
  }

  KdTree(const KdTree&) = delete;
  KdTree& operator=(const KdTree&) = delete;

  /// Number of indexed points.
  Eigen::Index size() const { return static_cast<Eigen::Index>(xyz_.size() / 3); }
  bool empty() const { return xyz_.empty(); }

  /// Coordinates of indexed point `i`.
  Vec3 point(Index i) const {
    const std::size_t o = 3 * std::size_t{i};
    return {xyz_[o], xyz_[o + 1], xyz_[o + 2]};
  }

  /// Squared distance from `q` to point `i`, in the arithmetic the search uses.
  Scalar squared_distance(const Scalar* q, Index i) const {
    const Scalar* p = &xyz_[3 * std::size_t{i}];
    Scalar d = Scalar(0);
    for (int a = 0; a < 3; ++a) {
      const Scalar diff = q[a] - p[a];
      d += diff * diff;
    }
    return d;
  }

  /// Index of the nearest point to `q` (tree must not be empty).
  Index nearest(const Vec3& q) const {
    Nearest result;
    tree_->findNeighbors(result, q.data(), nanoflann::SearchParams());
    return result.index;
  }

  /// Same answer as `nearest(q)`; point `hint` (any valid index, ideally close to the answer)
  /// bounds the search from the start.
  Index nearest(const Vec3& q, Index hint) const {
    Nearest result;
    result.index = hint;
    result.dist = squared_distance(q.data(), hint);
    tree_->findNeighbors(result, q.data(), nanoflann::SearchParams());
    return result.index;
  }

  /// Batched queries: `out[i] = nearest(query(i))` for i in [0, n), on `threads` threads.
  template <class QueryFn>
  void nearest_batch(std::size_t n, QueryFn&& query, Index* out, int threads = 0) const {
    parallel_for(n, threads, 1024, [&](std::size_t b, std::size_t e, int) {
      for (std::size_t i = b; i < e; ++i) out[i] = nearest(query(i));
    });
  }

  /// The `k` nearest points to `q`, closest first: writes min(k, size()) indices and squared
  /// distances and returns that count.
  std::size_t knn(const Vec3& q, std::size_t k, Index* indices, Scalar* squared_dists) const {
    nanoflann::KNNResultSet<Scalar, Index, std::size_t> result(k);
    result.init(indices, squared_dists);
    tree_->findNeighbors(result, q.data(), nanoflann::SearchParams());
    return result.size();
  }

  /// Calls `visit(index)` for every point with squared distance <= `radius_sq` from `q`.
  template <class Visit>
  void radius_visit(const Vec3& q, Scalar radius_sq, Visit&& visit) const {
    Radius<Visit> result{radius_sq, visit};
    tree_->findNeighbors(result, q.data(), nanoflann::SearchParams());
  }

 private:
  struct Adaptor {
    const std::vector<Scalar>* xyz;
    std::size_t kdtree_get_point_count() const { return xyz->size() / 3; }
    Scalar kdtree_get_pt(Index i, std::size_t d) const { return (*xyz)[3 * std::size_t{i} + d]; }
    template <class BBox>
    bool kdtree_get_bbox(BBox&) const {
      return false;
    }
  };
  using Tree = nanoflann::KDTreeSingleIndexAdaptor<
      nanoflann::L2_Simple_Adaptor<Scalar, Adaptor, Scalar, Index>, Adaptor, 3, Index>;

  /// Single-nearest result set: smallest (distance, index). `worstDist` is nudged above the
  /// best distance so that nanoflann offers equidistant points for the index tie-break.
  struct Nearest {
    using DistanceType = Scalar;
    Scalar dist = std::numeric_limits<Scalar>::max();
    Index index = 0;
    std::size_t size() const { return 1; }
    bool full() const { return true; }
    bool addPoint(Scalar d, Index i) {
      if (d < dist || (d == dist && i < index)) {
        dist = d;
        index = i;
      }
      return true;
    }
    Scalar worstDist() const { return std::nextafter(dist, std::numeric_limits<Scalar>::max()); }
  };

  template <class Visit>
  struct Radius {
    using DistanceType = Scalar;
    Scalar radius_sq;
    Visit& visit;
    std::size_t size() const { return 0; }
    bool full() const { return true; }
    bool addPoint(Scalar d, Index i) {
      if (d <= radius_sq) visit(i);
      return true;
    }
    Scalar worstDist() const {
      return std::nextafter(radius_sq, std::numeric_limits<Scalar>::max());
    }
  };

  std::vector<Scalar> xyz_;
  Adaptor adaptor_;
  std::unique_ptr<Tree> tree_;
};

}  // namespace rvloss
