#pragma once
/// \file ann/kdtree.hpp
/// Exact 3D nearest-neighbour search. The tree keeps its own packed copy of the points, so any
/// cloud view can be indexed. Ties between equidistant points go to the smallest index, so the
/// answer does not depend on traversal order or on a search hint.
///
/// `nearest` runs on a flat tree built here with the splitting rule of nanoflann's KD-tree (a
/// cell is cut in its middle, clamped to its points, across the side of largest point spread
/// among its longest sides): children stored side by side with their bounding boxes, and per
/// node an "outer box" that every point outside the node lies on or beyond. A search scans the
/// leaf that the query falls in (with a hint: the hint's leaf, the hint being the best point so
/// far), then climbs, searching the siblings that the best ball reaches, until the ball fits
/// inside the outer box of the current node. A hint only says where to look first. `knn` and
/// `radius_visit` go to nanoflann (its public API only, 1.4.3 to 1.12.1), on an index built on
/// their first use.
///
/// Distances are squared, in `Scalar` arithmetic; answers are exact while they are finite,
/// i.e. for points and queries within detail::coordinate_limit() (2^60 for float, 2^508 for
/// double), which compute(), refine() and dbscan() check.

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <mutex>
#include <nanoflann.hpp>
#include <utility>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/util/parallel.hpp"

namespace rvloss {

/// Position of a point in a KdTree's storage (its leaf order), as opposed to the point's index
/// in the indexed cloud: the two convert only through the tree (KdTree::position_of,
/// KdTree::index_at), so that one cannot be passed where the other is expected.
enum class TreePos : std::uint32_t {};

/// KD-tree over `#Q by 3` points of type `Scalar` (float or double).
template <class Scalar>
class KdTree {
 public:
  using Index = std::uint32_t;
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;

  /// An empty tree, for rebuild().
  KdTree() : KdTree(0, [](Eigen::Index) { return Vec3(); }) {}

  /// Indexes the cloud `Q` (any type with `traits`); `Q` may be released afterwards.
  template <class Cloud>
  explicit KdTree(const Cloud& Q, std::size_t leaf_size = 16)
      : KdTree(
            traits::size(Q), [&](Eigen::Index i) { return traits::point(Q, i); }, leaf_size) {}

  /// Indexes `n` points produced by `point(i)` (for derived clouds such as `P + F`).
  template <class PointFn>
  KdTree(Eigen::Index n, PointFn&& point, std::size_t leaf_size = 16) : leaf_size_(leaf_size) {
    rebuild(n, std::forward<PointFn>(point), false);
  }

  /// Indexes the cloud `Q` instead, reusing this tree's storage: rebuilt for clouds no larger
  /// than before, a tree allocates (almost) nothing. Same answers as a new tree over `Q`.
  /// Without `keep_build_storage` the buffers only a build uses (mostly a copy of the points with
  /// their indices) are freed as soon as they are done with.
  template <class Cloud>
  void rebuild(const Cloud& Q, bool keep_build_storage = true) {
    rebuild(
        traits::size(Q), [&](Eigen::Index i) { return traits::point(Q, i); }, keep_build_storage);
  }

  /// Empties the tree and frees its storage.
  void clear() {
    n_ = stride_ = depth_ = 0;
    std::vector<Scalar>().swap(xyz_);
    std::vector<WorkPoint>().swap(work_);
    std::vector<Cell>().swap(cells_);
    for (auto* v : {&perm_, &inv_, &leaf_at_, &parent_}) std::vector<Index>().swap(*v);
    std::vector<Node>().swap(nodes_);
    std::vector<PairBox>().swap(pairs_);
    std::vector<Box>().swap(outer_);
    std::vector<Box>().swap(boxes_);
    adaptor_ = {nullptr, 0, nullptr, 0};
    index_.reset();
    index_ready_.store(false, std::memory_order_relaxed);
  }

  /// Indexes `n` points produced by `point(i)` instead, reusing this tree's storage.
  template <class PointFn>
  void rebuild(Eigen::Index n, PointFn&& point, bool keep_build_storage = true) {
    // Padding leaves to even lengths takes up to twice as many positions as points.
    detail::require(n >= 0 && static_cast<std::uint64_t>(n) < std::numeric_limits<Index>::max() / 2,
                    "cloud", "too many points for a 32-bit index: ", n);
    detail::require(leaf_size_ >= 1, "leaf_size", "must be >= 1, got ", leaf_size_);
    n_ = static_cast<std::size_t>(n);
    work_.resize(n_);
    for (std::size_t i = 0; i < n_; ++i) {
      const Vec3 p = point(static_cast<Eigen::Index>(i)).template cast<Scalar>();
      work_[i] = {{p[0], p[1], p[2]}, static_cast<Index>(i)};
    }
    index_ready_.store(false, std::memory_order_relaxed);
    build(keep_build_storage);
  }

  KdTree(const KdTree&) = delete;
  KdTree& operator=(const KdTree&) = delete;

  /// Number of indexed points.
  Eigen::Index size() const { return static_cast<Eigen::Index>(n_); }
  bool empty() const { return n_ == 0; }

  /// Coordinates of indexed point `i`.
  Vec3 point(Index i) const {
    const std::size_t p = inv_[i];
    return {xyz_[p], xyz_[stride_ + p], xyz_[2 * stride_ + p]};
  }

  /// Squared distance from `q` to point `i`, in the arithmetic the search uses.
  Scalar squared_distance(const Scalar* q, Index i) const { return distance_sq(q, inv_[i]); }

  /// Index of the nearest point to `q` (tree must not be empty).
  Index nearest(const Vec3& q) const { return perm_[raw(nearest_position(q))]; }

  /// Same answer as `nearest(q)`; the search starts at the leaf of point `hint` (any valid
  /// index, ideally close to the answer), with the hint as the best point so far.
  Index nearest(const Vec3& q, Index hint) const {
    return perm_[raw(nearest_position(q, TreePos{inv_[hint]}))];
  }

  /// Positions: the tree stores its points in leaf order, and hot loops that keep answers as
  /// positions avoid the index lookups, which jump around in memory for unordered clouds.
  /// Position of indexed point `i`.
  TreePos position_of(Index i) const { return TreePos{inv_[i]}; }
  /// Index of the point at position `pos`.
  Index index_at(TreePos pos) const { return perm_[raw(pos)]; }
  /// Coordinates of the point at position `pos`.
  Vec3 point_at(TreePos pos) const {
    const std::size_t p = raw(pos);
    return {xyz_[p], xyz_[stride_ + p], xyz_[2 * stride_ + p]};
  }
  /// Squared distance from `q` to the point at position `pos`, as the search computes it.
  Scalar squared_distance_at(const Scalar* q, TreePos pos) const {
    return distance_sq(q, raw(pos));
  }
  /// Position of the nearest point to `q`, i.e. `position_of(nearest(q))`.
  TreePos nearest_position(const Vec3& q) const {
    return TreePos{search(q, 0, {std::numeric_limits<Scalar>::infinity(), 0}, true)};
  }
  /// Same answer; the search starts at the leaf of position `hint`, the hint being the best
  /// point so far.
  TreePos nearest_position(const Vec3& q, TreePos hint) const {
    const std::uint32_t h = raw(hint);
    return TreePos{search(q, leaf_at_[h], {distance_sq(q.data(), h), h}, false)};
  }

  /// Batched queries: `out[i] = nearest(query(i))` for i in [0, n), on `threads` threads, visiting
  /// i in the order `order` (a permutation of [0, n); null = ascending). Each query is seeded
  /// with the previous one's answer, so spatially ordered queries are cheaper; the answers do not
  /// depend on it.
  template <class QueryFn>
  void nearest_batch(std::size_t n, QueryFn&& query, Index* out, int threads = 0,
                     const Index* order = nullptr) const {
    parallel_for(n, threads, 1024, [&](std::size_t b, std::size_t e, int) {
      for (std::size_t k = b; k < e; ++k) {
        const std::size_t i = order ? order[k] : k;
        out[i] = k == b ? nearest(query(i)) : nearest(query(i), out[order ? order[k - 1] : k - 1]);
      }
    });
  }

  /// The indexed points in the tree's leaf order, a spatially coherent permutation of
  /// [0, size()).
  std::vector<Index> leaf_order() const {
    std::vector<Index> order;
    leaf_order(order);
    return order;
  }
  /// The same into `order` (resized to size()).
  void leaf_order(std::vector<Index>& order) const {
    order.clear();
    order.reserve(n_);
    for (const Index i : perm_)
      if (i != std::numeric_limits<Index>::max()) order.push_back(i);
  }

  /// The `k` nearest points to `q`, closest first: writes min(k, size()) indices and squared
  /// distances and returns that count.
  std::size_t knn(const Vec3& q, std::size_t k, Index* indices, Scalar* squared_dists) const {
    if (n_ == 0 || k == 0) return 0;
    nanoflann::KNNResultSet<Scalar, Index, std::size_t> result(k);
    result.init(indices, squared_dists);
    // {}: nanoflann 1.4's SearchParams, 1.5's SearchParameters.
    index().findNeighbors(result, q.data(), {});
    return result.size();
  }

  /// Calls `visit(index)` for every point with squared distance <= `radius_sq` from `q`.
  template <class Visit>
  void radius_visit(const Vec3& q, Scalar radius_sq, Visit&& visit) const {
    if (n_ == 0) return;
    Radius<Visit> result{radius_sq, visit,
                         std::nextafter(radius_sq, std::numeric_limits<Scalar>::max())};
    index().findNeighbors(result, q.data(), {});
  }

 private:
  static std::uint32_t raw(TreePos pos) { return static_cast<std::uint32_t>(pos); }
  Scalar distance_sq(const Scalar* q, std::size_t p) const {
    const Scalar dx = q[0] - xyz_[p], dy = q[1] - xyz_[stride_ + p],
                 dz = q[2] - xyz_[2 * stride_ + p];
    return dx * dx + dy * dy + dz * dz;
  }

  /// nanoflann's view of the points: point `i` (an original index) is at position `inv[i]` of
  /// the flat tree's coordinates.
  struct Adaptor {
    const Scalar* xyz;
    std::size_t stride;
    const Index* inv;
    std::size_t n;
    std::size_t kdtree_get_point_count() const { return n; }
    Scalar kdtree_get_pt(Index i, std::size_t d) const { return xyz[d * stride + inv[i]]; }
    template <class BBox>
    bool kdtree_get_bbox(BBox&) const {
      return false;
    }
  };
  using Tree = nanoflann::KDTreeSingleIndexAdaptor<
      nanoflann::L2_Simple_Adaptor<Scalar, Adaptor, Scalar, Index>, Adaptor, 3, Index>;

  /// nanoflann's index over the points, built by the first call that needs it.
  const Tree& index() const {
    if (!index_ready_.load(std::memory_order_acquire)) {
      const std::lock_guard<std::mutex> lock(index_mutex_);
      if (!index_ready_.load(std::memory_order_relaxed)) {
        index_ = std::make_unique<Tree>(3, adaptor_,
                                        nanoflann::KDTreeSingleIndexAdaptorParams(leaf_size_));
        index_ready_.store(true, std::memory_order_release);
      }
    }
    return *index_;
  }

  /// A point while the tree is built: its coordinates and index.
  struct WorkPoint {
    Scalar c[3];
    Index i;
  };

  struct Box {
    Scalar lo[3], hi[3];
  };
  /// Bounding boxes of the points of nodes `2k` (lane 0) and `2k + 1` (lane 1).
  struct PairBox {
    Scalar lo[3][2], hi[3][2];
  };
  /// Node of the flat tree. Node 0 is the root and node 1 is unused; the children of an inner
  /// node are adjacent at an even index, so the sibling of node `i` is `i ^ 1`.
  struct Node {
    Scalar cut;       ///< inner: the descent to a query's leaf takes child `a + (q[b] >= cut)`
    std::uint32_t a;  ///< inner: first child; leaf: first position
    std::uint32_t b;  ///< inner: split axis (0, 1 or 2); leaf: 3 + number of positions
  };
  struct Best {
    Scalar dist;
    Index pos;
  };
  struct Pending {
    std::uint32_t node;
    Scalar dist;  ///< squared distance to the node's box
  };
  static constexpr std::size_t kStack = 64;
  /// A node to build: the points in `work_[begin, end)`, and the cell that the splits above
  /// leave them (the root's cell is their bounding box).
  struct Cell {
    std::uint32_t begin, end, self, depth;
    Box box;
  };

  /// Builds the flat tree over `work_`: splits as nanoflann's KD-tree does, then stores the
  /// points in leaf order, each leaf an even run of positions, sorted by index and padded with a
  /// NaN point that never matches.
  void build(bool keep) {
    const Scalar inf = std::numeric_limits<Scalar>::infinity();
    depth_ = 0;
    nodes_.clear();
    parent_.clear();
    if (n_ == 0) {
      xyz_.clear();
      perm_.clear();
      inv_.clear();
      leaf_at_.clear();
      pairs_.clear();
      outer_.clear();
      stride_ = 0;
      adaptor_ = {xyz_.data(), 0, inv_.data(), 0};
      return;
    }
    Box root{{inf, inf, inf}, {-inf, -inf, -inf}};
    for (const WorkPoint& p : work_)
      for (std::size_t a = 0; a < 3; ++a) {
        root.lo[a] = std::min(root.lo[a], p.c[a]);
        root.hi[a] = std::max(root.hi[a], p.c[a]);
      }
    cells_.assign(1, {0u, static_cast<std::uint32_t>(n_), 0u, 0u, root});
    nodes_.resize(2);
    parent_.assign(2, 0u);
    std::size_t positions = 0;
    while (!cells_.empty()) {
      const Cell it = cells_.back();
      cells_.pop_back();
      depth_ = std::max<std::size_t>(depth_, it.depth);
      const std::uint32_t count = it.end - it.begin;
      if (count <= leaf_size_) {
        nodes_[it.self] = {Scalar(0), it.begin, 3 + count};
        positions += (count + 1) / 2 * 2;
        continue;
      }
      // The split axis: of the axes whose cell side is within 1e-5 of the longest, the one
      // with the largest spread of the points; the cut: the cell's middle, clamped to the points.
      WorkPoint* first = work_.data() + it.begin;
      WorkPoint* last = work_.data() + it.end;
      Scalar longest = it.box.hi[0] - it.box.lo[0];
      for (std::size_t a = 1; a < 3; ++a) longest = std::max(longest, it.box.hi[a] - it.box.lo[a]);
      std::uint32_t axis = 0;
      Scalar spread = -1, lo = 0, hi = 0;
      for (std::uint32_t a = 0; a < 3; ++a) {
        if (it.box.hi[a] - it.box.lo[a] < (1 - Scalar(0.00001)) * longest) continue;
        Scalar mn = first->c[a], mx = mn;
        for (const WorkPoint* p = first + 1; p < last; ++p) {
          mn = std::min(mn, p->c[a]);
          mx = std::max(mx, p->c[a]);
        }
        if (mx - mn > spread) {
          axis = a;
          spread = mx - mn;
          lo = mn;
          hi = mx;
        }
      }
      Scalar cut = (it.box.lo[axis] + it.box.hi[axis]) / 2;
      cut = cut < lo ? lo : cut > hi ? hi : cut;
      // Points below the cut, then on it, then above; the children split there, or in the
      // middle of the points on the cut when those straddle the median.
      WorkPoint* below =
          std::partition(first, last, [&](const WorkPoint& p) { return p.c[axis] < cut; });
      WorkPoint* on =
          std::partition(below, last, [&](const WorkPoint& p) { return !(cut < p.c[axis]); });
      const auto lim1 = static_cast<std::uint32_t>(below - first);
      const auto lim2 = static_cast<std::uint32_t>(on - first);
      const std::uint32_t split = lim1 > count / 2 ? lim1 : lim2 < count / 2 ? lim2 : count / 2;
      const auto c = static_cast<std::uint32_t>(nodes_.size());
      nodes_[it.self] = {Scalar(0), c, axis};
      nodes_.resize(c + 2u);
      parent_.resize(c + 2u, it.self);
      Cell left{it.begin, it.begin + split, c, it.depth + 1u, it.box};
      Cell right{it.begin + split, it.end, c + 1u, it.depth + 1u, it.box};
      left.box.hi[axis] = cut;
      right.box.lo[axis] = cut;
      cells_.push_back(right);
      cells_.push_back(left);
    }

    xyz_.assign(3 * positions, std::numeric_limits<Scalar>::quiet_NaN());
    std::vector<Box>& boxes = boxes_;
    boxes.resize(nodes_.size());
    perm_.assign(positions, std::numeric_limits<Index>::max());
    inv_.resize(n_);
    leaf_at_.assign(positions, 0u);
    std::uint32_t next = 0;
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      Node& leaf = nodes_[i];
      if (i == 1 || leaf.b < 3) continue;
      const std::uint32_t count = leaf.b - 3;
      WorkPoint* pts = work_.data() + leaf.a;
      std::sort(pts, pts + count, [](const WorkPoint& u, const WorkPoint& v) { return u.i < v.i; });
      Box& box = boxes[i];
      box = {{inf, inf, inf}, {-inf, -inf, -inf}};
      for (std::uint32_t k = 0; k < count; ++k) {
        const Index original = pts[k].i;
        const std::uint32_t p = next + k;
        perm_[p] = original;
        inv_[original] = p;
        leaf_at_[p] = static_cast<std::uint32_t>(i);
        for (std::size_t a = 0; a < 3; ++a) {
          const Scalar v = pts[k].c[a];
          xyz_[a * positions + p] = v;
          box.lo[a] = std::min(box.lo[a], v);
          box.hi[a] = std::max(box.hi[a], v);
        }
      }
      leaf.a = next;
      leaf.b = 3 + (count + 1) / 2 * 2;
      next += leaf.b - 3;
    }
    stride_ = positions;
    adaptor_ = {xyz_.data(), stride_, inv_.data(), n_};
    if (!keep) {
      std::vector<WorkPoint>().swap(work_);
      std::vector<Cell>().swap(cells_);
    }

    // Bottom-up: node boxes, and the cut between the children's boxes (nanoflann's divlow and
    // divhigh).
    for (std::size_t i = nodes_.size(); i-- > 0;) {
      Node& nd = nodes_[i];
      if (i == 1 || nd.b >= 3) continue;
      nd.cut = (boxes[nd.a].hi[nd.b] + boxes[nd.a + 1].lo[nd.b]) / 2;
      for (std::size_t a = 0; a < 3; ++a) {
        boxes[i].lo[a] = std::min(boxes[nd.a].lo[a], boxes[nd.a + 1].lo[a]);
        boxes[i].hi[a] = std::max(boxes[nd.a].hi[a], boxes[nd.a + 1].hi[a]);
      }
    }
    pairs_.resize(nodes_.size() / 2);
    for (std::size_t i = 0; i < nodes_.size(); ++i)
      for (std::size_t a = 0; a < 3; ++a) {
        pairs_[i / 2].lo[a][i % 2] = boxes[i].lo[a];
        pairs_[i / 2].hi[a][i % 2] = boxes[i].hi[a];
      }

    // The points outside a child are those of its sibling, beyond the sibling's box face on
    // the split axis, and those outside the parent.
    outer_.resize(nodes_.size());
    outer_[0] = {{-inf, -inf, -inf}, {inf, inf, inf}};
    for (std::size_t i = 0; i < nodes_.size(); ++i) {
      if (i == 1 || nodes_[i].b >= 3) continue;
      const std::uint32_t c = nodes_[i].a, d = nodes_[i].b;
      outer_[c] = outer_[c + 1] = outer_[i];
      outer_[c].hi[d] = std::min(outer_[i].hi[d], boxes[c + 1].lo[d]);
      outer_[c + 1].lo[d] = std::max(outer_[i].lo[d], boxes[c].hi[d]);
    }
    if (!keep) std::vector<Box>().swap(boxes_);
  }

  static Scalar min(Scalar a, Scalar b) { return b < a ? b : a; }

  /// Distance from `v` to [lo, hi]; never above the computed distance to a value inside.
  static Scalar gap(Scalar v, Scalar lo, Scalar hi) {
    const Scalar below = lo - v, above = v - hi;
    const Scalar g = below > above ? below : above;
    return (g + std::abs(g)) / 2;  // max(g, 0) without a branch
  }

  /// Squared distance from `q` to the box of node `i`; never above that of a point inside.
  Scalar box_distance(const Scalar* q, std::uint32_t i) const {
    const PairBox& b = pairs_[i / 2];
    const std::uint32_t k = i % 2;
    const Scalar dx = gap(q[0], b.lo[0][k], b.hi[0][k]), dy = gap(q[1], b.lo[1][k], b.hi[1][k]),
                 dz = gap(q[2], b.lo[2][k], b.hi[2][k]);
    return dx * dx + dy * dy + dz * dz;
  }

  /// Whether every point outside node `i` is farther than `dist` (squared) from `q`.
  bool encloses(const Scalar* q, std::uint32_t i, Scalar dist) const {
    const Box& o = outer_[i];
    const Scalar m =
        min(min(min(q[0] - o.lo[0], o.hi[0] - q[0]), min(q[1] - o.lo[1], o.hi[1] - q[1])),
            min(q[2] - o.lo[2], o.hi[2] - q[2]));
    return m > 0 && m * m > dist;
  }

  /// Runs the search with a stack deep enough for the tree.
  Index search(const Vec3& q, std::uint32_t start, Best best, bool descend) const {
    if (depth_ < kStack) {
      Pending stack[kStack];
      return search(q, start, best, descend, stack);
    }
    std::vector<Pending> stack(depth_ + 1);
    return search(q, start, best, descend, stack.data());
  }

  /// Starts at leaf `start`, or with `descend` at the leaf of `q` below node `start`; then
  /// searches it and the siblings of its ancestors as the file comment describes (nearer child
  /// first, skipping boxes beyond the best ball), from `best`. Any start leaf gives the same
  /// answer. Returns the position.
  Index search(const Vec3& query, std::uint32_t start, Best best, bool descend,
               Pending* stack) const {
    const Scalar q[3] = {query[0], query[1], query[2]};
    const Node* nodes = nodes_.data();
    const PairBox* pairs = pairs_.data();
    const Scalar* x = xyz_.data();
    const Scalar* y = x + stride_;
    const Scalar* z = y + stride_;
    const Index* perm = perm_.data();
    const auto scan = [&](const Node& leaf) {
      const std::uint32_t end = leaf.a + leaf.b - 3;
      Scalar bd = std::numeric_limits<Scalar>::infinity();
      std::uint32_t bp = leaf.a;
      for (std::uint32_t p = leaf.a; p < end; p += 2) {
        const Scalar *px = x + p, *py = y + p, *pz = z + p;
        Scalar d[2];
        for (std::size_t k = 0; k < 2; ++k) {
          const Scalar dx = q[0] - px[k], dy = q[1] - py[k], dz = q[2] - pz[k];
          d[k] = dx * dx + dy * dy + dz * dz;
        }
        const auto second = static_cast<std::uint32_t>(d[1] < d[0]);
        const Scalar m = min(d[0], d[1]);
        const std::uint32_t closer = 0u - static_cast<std::uint32_t>(m < bd);
        bp ^= (bp ^ (p + second)) & closer;  // branch-free bp = closer ? p + second : bp
        bd = min(bd, m);
      }
      if (bd < best.dist || (bd == best.dist && perm[bp] < perm[best.pos])) best = {bd, bp};
    };

    std::uint32_t i = start;
    while (descend && nodes[i].b < 3)
      i = nodes[i].a + static_cast<std::uint32_t>(q[nodes[i].b] >= nodes[i].cut);
    std::size_t top = 0;
    stack[top++] = {i, Scalar(0)};
    for (;;) {
      while (top > 0) {
        const Pending cur = stack[--top];
        if (cur.dist > best.dist) continue;
        std::uint32_t n = cur.node;
        while (nodes[n].b < 3) {
          const PairBox& b = pairs[nodes[n].a / 2];
          Scalar d[2];
          for (std::size_t k = 0; k < 2; ++k) {
            const Scalar dx = gap(q[0], b.lo[0][k], b.hi[0][k]),
                         dy = gap(q[1], b.lo[1][k], b.hi[1][k]),
                         dz = gap(q[2], b.lo[2][k], b.hi[2][k]);
            d[k] = dx * dx + dy * dy + dz * dz;
          }
          std::uint32_t near = nodes[n].a, far = near + 1;
          Scalar dn = d[0], df = d[1];
          if (df < dn) {
            std::swap(near, far);
            std::swap(dn, df);
          }
          if (df <= best.dist) stack[top++] = {far, df};
          if (dn > best.dist) break;
          n = near;
        }
        if (nodes[n].b >= 3) scan(nodes[n]);
      }
      for (;;) {
        if (i == 0 || encloses(q, i, best.dist)) return best.pos;
        const std::uint32_t sibling = i ^ 1u;
        i = parent_[i];
        const Scalar d = box_distance(q, sibling);
        if (d <= best.dist) {
          stack[top++] = {sibling, d};
          break;
        }
      }
    }
  }

  /// nanoflann result set of radius_visit (`IndexType` and `sort()`: asked for by newer releases).
  template <class Visit>
  struct Radius {
    using DistanceType = Scalar;
    using IndexType = Index;
    Scalar radius_sq;
    Visit& visit;
    std::size_t size() const { return 0; }
    bool full() const { return true; }
    bool addPoint(Scalar d, Index i) {
      if (d <= radius_sq) visit(i);
      return true;
    }
    Scalar worst;  ///< the next value above radius_sq
    Scalar worstDist() const { return worst; }
    void sort() {}
  };

  std::size_t leaf_size_ = 16;
  std::size_t n_ = 0;
  std::size_t stride_ = 0;              ///< number of positions (padding included)
  std::vector<Scalar> xyz_;             ///< x, then y, then z of the positions
  std::vector<WorkPoint> work_;         ///< the points while the tree is built
  std::vector<Cell> cells_;             ///< nodes still to build, while the tree is built
  std::vector<Box> boxes_;              ///< node boxes, while the flat tree is built
  std::vector<Index> perm_;             ///< position -> original index (padding: the maximum)
  std::vector<Index> inv_;              ///< original index -> position
  std::vector<std::uint32_t> leaf_at_;  ///< position -> its leaf
  std::vector<Node> nodes_;
  std::vector<PairBox> pairs_;         ///< node boxes, two by two
  std::vector<Box> outer_;             ///< per node: every point outside it is on or beyond a face
  std::vector<std::uint32_t> parent_;  ///< per node (the root's is itself)
  std::size_t depth_ = 0;              ///< depth of the deepest leaf (the root has depth 0)
  Adaptor adaptor_{nullptr, 0, nullptr, 0};
  mutable std::unique_ptr<Tree> index_;  ///< nanoflann's, for knn and radius_visit
  mutable std::atomic<bool> index_ready_{false};
  mutable std::mutex index_mutex_;
};

}  // namespace rvloss
