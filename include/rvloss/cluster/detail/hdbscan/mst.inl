#pragma once
/// \file mst.inl
/// HDBSCAN minimum spanning tree of mutual reachability: edge keys, the KD-tree MrTree (core
/// distances, k-NN), Boruvka. Included by rvloss/cluster/hdbscan.hpp (its machinery; not a public
/// API).

namespace rvloss {
namespace detail {
namespace hdb {

using u32 = std::uint32_t;
constexpr u32 kNone = std::numeric_limits<u32>::max();

/// Bound on #P x (min_samples + 1), the core-distance step's neighbour lists (and its time).
constexpr std::uint64_t kMaxNeighbourEntries = std::uint64_t{1} << 27;

/// Total order on edges: weight, then smaller and larger original point index.
struct EdgeKey {
  double w = std::numeric_limits<double>::infinity();
  u32 lo = kNone;
  u32 hi = kNone;
};

inline bool operator<(const EdgeKey& a, const EdgeKey& b) {
  if (a.w != b.w) return a.w < b.w;
  if (a.lo != b.lo) return a.lo < b.lo;
  return a.hi < b.hi;
}

inline EdgeKey make_edge_key(double w, u32 i, u32 j) {
  return i < j ? EdgeKey{w, i, j} : EdgeKey{w, j, i};
}

/// MST edge between original indices `a` (the side that chose it) and `b`.
struct MstEdge {
  u32 a;
  u32 b;
  double w;
};

/// Mutual reachability of two points whose distance is `d`.
inline double mutual_reachability(double core_a, double core_b, double d, double alpha) {
  if (alpha != 1.0) d /= alpha;
  return std::max(std::max(core_a, core_b), d);
}

/// `(n, 3)` row-major double copy of a cloud.
template <class Cloud>
std::vector<double> packed_xyz(const Cloud& points) {
  const Eigen::Index n = traits::size(points);
  std::vector<double> xyz(static_cast<std::size_t>(3 * n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto p = traits::point(points, i);
    for (int a = 0; a < 3; ++a) xyz[static_cast<std::size_t>(3 * i + a)] = double(p[a]);
  }
  return xyz;
}

inline double squared_distance(const double* a, const double* b) {
  double d = 0.0;
  for (int k = 0; k < 3; ++k) {
    const double t = a[k] - b[k];
    d += t * t;
  }
  return d;
}

/// Squared distance between (ax, ay, az) and (bx, by, bz); the same arithmetic as
/// squared_distance(), so both give the same bits for the same pair in either order.
inline double squared_distance(double ax, double ay, double az, double bx, double by, double bz) {
  const double tx = ax - bx, ty = ay - by, tz = az - bz;
  return tx * tx + ty * ty + tz * tz;
}

/// Per point (tree position): the lightest edge to its own k-nearest-neighbour list (`key`,
/// `sink`; kNone when the list is only itself) and whether that is provably its lightest edge.
struct Seeds {
  std::vector<EdgeKey> key;
  std::vector<u32> sink;
  std::vector<char> exact;
};

/// KD-tree over the points in tree order (coordinates stored per axis), with per-node bounding
/// box, smallest core distance, smallest original index and (per Boruvka round) the component
/// all its points share.
class MrTree {
 public:
  struct Node {
    double lo[3];
    double hi[3];
    double min_core;
    u32 right;  ///< right child (left child is this node + 1); kNone for a leaf
    u32 comp;   ///< shared component of all points, or kNone
  };

  /// A pending subtree of a search: squared distance from the query to its box, node id.
  struct Entry {
    double d2;
    u32 id;
  };

  /// Indexes the `(n, 3)` row-major coordinates `xyz`; call core_distances() before search().
  MrTree(const std::vector<double>& xyz, double alpha, u32 leaf_size = 16)
      : alpha_(alpha), leaf_size_(std::max<u32>(leaf_size, 1)) {
    const auto n = static_cast<u32>(xyz.size() / 3);
    std::vector<BuildPoint> pts(n);
    for (u32 i = 0; i < n; ++i)
      pts[i] = {{xyz[3 * std::size_t{i}], xyz[3 * std::size_t{i} + 1], xyz[3 * std::size_t{i} + 2]},
                i};
    const std::size_t max_nodes = 2 * (std::size_t{n} / leaf_size_ + 1);
    nodes_.reserve(max_nodes);
    begin_.reserve(max_nodes);
    end_.reserve(max_nodes);
    min_orig_.reserve(max_nodes);
    leaf_of_.resize(n);
    if (n > 0) build(pts, 0, n, 1);
    orig_.resize(n);
    x_.resize(n);
    y_.resize(n);
    z_.resize(n);
    for (u32 p = 0; p < n; ++p) {
      orig_[p] = pts[p].orig;
      x_[p] = pts[p].c[0];
      y_[p] = pts[p].c[1];
      z_[p] = pts[p].c[2];
    }
  }

  /// Core distances: distance to the `k`-th nearest point, the point itself counted
  /// (2 <= k <= #P). Returns the neighbour seeds of every point (see Seeds).
  Seeds core_distances(std::size_t k, int threads) {
    const u32 n = size();
    core_.assign(n, 0.0);
    std::vector<u32> lists(std::size_t{n} * k);
    std::vector<char> complete(n, 0);
    // k + 1 neighbours: the last tells whether a tie at the k-th was cut off.
    parallel_for(leaves_.size(), threads, 32, [&](std::size_t b, std::size_t e, int) {
      KnnScratch s(k + 1, leaf_size_, stack_size());
      for (std::size_t L = b; L < e; ++L) nearest_leaf(leaves_[L], k, s, lists, complete);
    });
    for (std::size_t i = nodes_.size(); i-- > 0;) {
      Node& nd = nodes_[i];
      if (nd.right == kNone) {
        nd.min_core = std::numeric_limits<double>::infinity();
        for (u32 p = begin_[i]; p < end_[i]; ++p) nd.min_core = std::min(nd.min_core, core_[p]);
      } else {
        nd.min_core = std::min(nodes_[i + 1].min_core, nodes_[nd.right].min_core);
      }
    }
    Seeds s;
    s.key.resize(n);
    s.sink.assign(n, kNone);
    s.exact.assign(n, 0);
    parallel_for(n, threads, 1024, [&](std::size_t b, std::size_t e, int) {
      for (std::size_t i = b; i < e; ++i) {
        const auto q = static_cast<u32>(i);
        const double core_q = core_[q];
        for (std::size_t t = 0; t < k; ++t) {
          const u32 j = lists[i * k + t];
          if (j == q) continue;
          // Every listed point lies within core_q, so with alpha >= 1 the distance term
          // never exceeds core_q.
          const double w =
              alpha_ >= 1.0
                  ? std::max(core_q, core_[j])
                  : mutual_reachability(
                        core_q, core_[j],
                        std::sqrt(squared_distance(x_[q], y_[q], z_[q], x_[j], y_[j], z_[j])),
                        alpha_);
          const EdgeKey key = make_edge_key(w, orig_[q], orig_[j]);
          if (key < s.key[i]) {
            s.key[i] = key;
            s.sink[i] = j;
          }
        }
        // Outside a complete list every point is farther than core[q] (and alpha <= 1 keeps
        // its mutual reachability above core[q]), so an edge of weight core[q] is lightest.
        s.exact[i] = complete[i] && alpha_ <= 1.0 && s.sink[i] != kNone && s.key[i].w == core_q;
      }
    });
    return s;
  }

  u32 size() const { return static_cast<u32>(orig_.size()); }
  u32 orig(u32 p) const { return orig_[p]; }
  double core(u32 p) const { return core_[p]; }
  /// Most points in a leaf.
  u32 leaf_size() const { return leaf_size_; }
  /// Entries a search_group() stack needs.
  std::size_t stack_size() const { return std::size_t{depth_} + 2; }

  /// Recomputes the shared component of every node from `comp` (indexed by tree position).
  void set_components(const std::vector<u32>& comp) {
    for (std::size_t i = nodes_.size(); i-- > 0;) {
      Node& nd = nodes_[i];
      if (nd.right == kNone) {
        u32 c = comp[begin_[i]];
        for (u32 p = begin_[i] + 1; p < end_[i] && c != kNone; ++p)
          if (comp[p] != c) c = kNone;
        nd.comp = c;
      } else {
        const u32 c = nodes_[i + 1].comp;
        nd.comp = c == nodes_[nd.right].comp ? c : kNone;
      }
    }
  }

  /// Leaf of tree position `p`.
  u32 leaf_of(u32 p) const { return leaf_of_[p]; }

  /// Lightest edge from the tree positions `qs[0, m)` (points of one component, all in one
  /// leaf) to points outside that component that is lighter than `best`: updates `best` and
  /// sets `src` (one of qs) and `dst` to its ends, or leaves all three as they are. One
  /// traversal serves the whole group: subtrees are pruned by their box distance to the
  /// group's box, core distance, component and index, then each point by its own distance.
  /// Every edge of a group point lighter than the final `best` is examined, so afterwards
  /// `best` bounds the lightest edge of every group point from below, unless it is the point's
  /// own (`src`). `stack` holds stack_size() entries.
  void search_group(const u32* qs, u32 m, const std::vector<u32>& comp, EdgeKey& best, u32& src,
                    u32& dst, Entry* stack) const {
    const u32 cq = comp[qs[0]];
    if (m == 0 || nodes_[0].comp == cq) return;
    Node g;
    double gcore = std::numeric_limits<double>::infinity();
    u32 gorig = kNone;
    for (int a = 0; a < 3; ++a) {
      g.lo[a] = std::numeric_limits<double>::infinity();
      g.hi[a] = -std::numeric_limits<double>::infinity();
    }
    for (u32 i = 0; i < m; ++i) {
      const u32 q = qs[i];
      const double c[3] = {x_[q], y_[q], z_[q]};
      for (int a = 0; a < 3; ++a) {
        g.lo[a] = std::min(g.lo[a], c[a]);
        g.hi[a] = std::max(g.hi[a], c[a]);
      }
      gcore = std::min(gcore, core_[q]);
      gorig = std::min(gorig, orig_[q]);
    }
    if (gcore > best.w) return;
    Reach reach = reach_of(best.w);
    // Whether no pair (point with core `core`, original index >= `low`; point of node `id`,
    // at squared distance >= `d2`) has a key below best: exactly the test on the lower bound
    // max(core, min_core, sqrt(d2) / alpha), with the square root taken only when the bound
    // is within rounding of best.w.
    auto prune = [&](u32 id, const Node& nd, double d2, double core, u32 low) {
      if (nd.comp == cq) return true;
      const double mc = std::max(core, nd.min_core);
      if (mc > best.w || d2 > reach.far) return true;
      if (mc < best.w && d2 < reach.near) return false;
      const double lb = mutual_reachability(core, nd.min_core, std::sqrt(d2), alpha_);
      if (lb > best.w) return true;
      return lb == best.w && !(make_edge_key(lb, low, min_orig_[id]) < best);
    };
    std::size_t top = 0;
    stack[top++] = {box_box_squared(g, nodes_[0]), 0};
    while (top > 0) {
      --top;
      const Entry en{stack[top].d2, stack[top].id};  // field by field: no 8-byte id load
      const Node& nd = nodes_[en.id];
      if (prune(en.id, nd, en.d2, gcore, gorig)) continue;
      if (nd.right == kNone) {
        const u32 pb = begin_[en.id], pe = end_[en.id];
        for (u32 i = 0; i < m; ++i) {
          const u32 q = qs[i];
          const double core_q = core_[q];
          const u32 oq = orig_[q];
          const double qx = x_[q], qy = y_[q], qz = z_[q];
          if (m > 1 && prune(en.id, nd, box_squared(nd, qx, qy, qz), core_q, oq)) continue;
          for (u32 p = pb; p < pe; ++p) {
            if (comp[p] == cq) continue;
            const double core_p = core_[p];
            if (core_p > best.w) continue;
            const double d2 = squared_distance(qx, qy, qz, x_[p], y_[p], z_[p]);
            if (d2 > reach.far) continue;
            const double w = mutual_reachability(core_q, core_p, std::sqrt(d2), alpha_);
            if (w > best.w) continue;
            const EdgeKey k = make_edge_key(w, oq, orig_[p]);
            if (k < best) {
              best = k;
              src = q;
              dst = p;
              reach = reach_of(best.w);
            }
          }
        }
        continue;
      }
      const u32 l = en.id + 1, r = nd.right;
      const Node& nl = nodes_[l];
      const Node& nr = nodes_[r];
      const double dl = box_box_squared(g, nl), dr = box_box_squared(g, nr);
      const bool use_l = !prune(l, nl, dl, gcore, gorig);
      const bool use_r = !prune(r, nr, dr, gcore, gorig);
      if (use_l && use_r) {
        // Push the farther child first so the nearer one is searched first (order of the
        // lower bounds, compared in squared form).
        const double ol = std::max(dl, squared(std::max(gcore, nl.min_core) * alpha_));
        const double orr = std::max(dr, squared(std::max(gcore, nr.min_core) * alpha_));
        if (ol < orr || (ol == orr && min_orig_[l] <= min_orig_[r])) {
          stack[top++] = {dr, r};
          stack[top++] = {dl, l};
        } else {
          stack[top++] = {dl, l};
          stack[top++] = {dr, r};
        }
      } else if (use_l) {
        stack[top++] = {dl, l};
      } else if (use_r) {
        stack[top++] = {dr, r};
      }
    }
  }

 private:
  struct BuildPoint {
    double c[3];
    u32 orig;
  };

  /// Per-thread buffers of the k-nearest search of one leaf: for each of its points a list of
  /// up to `cap` (squared distance, position) sorted by distance.
  struct Near {
    double d2;
    u32 id;
  };
  struct KnnScratch {
    KnnScratch(std::size_t cap_, u32 leaf, std::size_t depth)
        : cap(cap_),
          list(cap_ * leaf),
          count(leaf),
          worst(leaf),
          tmp(leaf),
          pass(leaf),
          group(leaf),
          stack(depth) {}
    std::size_t cap;
    std::vector<Near> list;
    std::vector<std::size_t> count;
    std::vector<double> worst;
    std::vector<double> tmp;
    std::vector<u32> pass;
    std::vector<u32> group;
    std::vector<Entry> stack;
    double guess = std::numeric_limits<double>::infinity();
  };

  /// Squared-distance thresholds for a weight `w`: a squared distance above `far` gives a
  /// distance term above w, one below `near` a term below w, whatever the rounding.
  struct Reach {
    double far;
    double near;
  };
  Reach reach_of(double w) const {
    const double r = w * alpha_;
    return {r * r * (1.0 + 1e-12), r >= 1e-150 ? r * r * (1.0 - 1e-12) : 0.0};
  }

  static double squared(double v) { return v * v; }

  /// Squared distance from (x, y, z) to the node's box; never above that to a point inside.
  static double box_squared(const Node& nd, double x, double y, double z) {
    const double tx = x < nd.lo[0] ? nd.lo[0] - x : (x > nd.hi[0] ? x - nd.hi[0] : 0.0);
    const double ty = y < nd.lo[1] ? nd.lo[1] - y : (y > nd.hi[1] ? y - nd.hi[1] : 0.0);
    const double tz = z < nd.lo[2] ? nd.lo[2] - z : (z > nd.hi[2] ? z - nd.hi[2] : 0.0);
    return tx * tx + ty * ty + tz * tz;
  }

  /// Squared distance between two boxes; never above that between points inside them.
  static double box_box_squared(const Node& a, const Node& b) {
    double d2 = 0.0;
    for (int k = 0; k < 3; ++k) {
      const double t =
          a.lo[k] > b.hi[k] ? a.lo[k] - b.hi[k] : (b.lo[k] > a.hi[k] ? b.lo[k] - a.hi[k] : 0.0);
      d2 += t * t;
    }
    return d2;
  }

  /// Core distance and neighbour list (`k` nearest, the point itself included, ties at the
  /// last place cut off arbitrarily) of every point of leaf `leaf`, and whether the list is
  /// complete (the next point is strictly farther). The search first admits only points
  /// closer than `s.guess` (the farthest list end of the previous leaf, widened), as if every
  /// list started full of points at that distance; a point whose list does not fill up is
  /// searched again without the limit, so the guess only changes how much is searched.
  void nearest_leaf(u32 leaf, std::size_t k, KnnScratch& s, std::vector<u32>& lists,
                    std::vector<char>& complete) {
    const u32 qb = begin_[leaf];
    u32 m = end_[leaf] - qb;
    for (u32 i = 0; i < m; ++i) s.group[i] = qb + i;
    double widest = 0.0;
    for (double limit : {s.guess, std::numeric_limits<double>::infinity()}) {
      nearest_group(m, limit, leaf, s);
      u32 short_lists = 0;
      for (u32 i = 0; i < m; ++i) {
        const u32 q = s.group[i];
        if (s.count[i] < s.cap && s.count[i] < size()) {
          s.group[short_lists] = q;
          ++short_lists;
          continue;
        }
        const Near* list = &s.list[i * s.cap];
        core_[q] = std::sqrt(list[k - 1].d2);
        complete[q] = s.count[i] <= k || std::sqrt(list[k].d2) > core_[q];
        widest = std::max(widest, list[s.count[i] - 1].d2);
        for (std::size_t t = 0; t < k; ++t) lists[std::size_t{q} * k + t] = list[t].id;
      }
      m = short_lists;
      if (m == 0) break;
    }
    s.guess = 2.0 * widest;
  }

  /// The k-nearest search of nearest_leaf() for the points s.group[0, m) of one leaf, every
  /// list starting empty with end `limit`: subtrees whose box is no closer to the points' box
  /// than the farthest list end are skipped, and each point skips the leaves no closer to it
  /// than its own list end. `leaf` is the points' leaf, searched first.
  void nearest_group(u32 m, double limit, u32 leaf, KnnScratch& s) const {
    Node nq;
    for (int a = 0; a < 3; ++a) {
      nq.lo[a] = std::numeric_limits<double>::infinity();
      nq.hi[a] = -std::numeric_limits<double>::infinity();
    }
    for (u32 i = 0; i < m; ++i) {
      const u32 q = s.group[i];
      const double c[3] = {x_[q], y_[q], z_[q]};
      for (int a = 0; a < 3; ++a) {
        nq.lo[a] = std::min(nq.lo[a], c[a]);
        nq.hi[a] = std::max(nq.hi[a], c[a]);
      }
      s.count[i] = 0;
      s.worst[i] = limit;
    }
    const std::size_t cap = s.cap;
    const double cx = 0.5 * (nq.lo[0] + nq.hi[0]), cy = 0.5 * (nq.lo[1] + nq.hi[1]),
                 cz = 0.5 * (nq.lo[2] + nq.hi[2]);
    double bound = limit;  // largest list end
    std::size_t top = 0;
    s.stack[top++] = {0.0, 0};
    while (top > 0) {
      --top;
      const Entry en{s.stack[top].d2, s.stack[top].id};
      if (!(en.d2 < bound)) continue;
      const Node& nd = nodes_[en.id];
      if (nd.right != kNone) {
        const u32 l = en.id + 1, r = nd.right;
        const double bl = box_box_squared(nq, nodes_[l]), br = box_box_squared(nq, nodes_[r]);
        const bool left_first =
            box_squared(nodes_[l], cx, cy, cz) <= box_squared(nodes_[r], cx, cy, cz);
        const u32 near = left_first ? l : r, far = left_first ? r : l;
        const double bn = left_first ? bl : br, bf = left_first ? br : bl;
        if (bf < bound) s.stack[top++] = {bf, far};
        if (bn < bound) s.stack[top++] = {bn, near};
        continue;
      }
      const u32 pb = begin_[en.id], pe = end_[en.id];
      const u32 pm = pe - pb;
      const double* px = &x_[pb];
      const double* py = &y_[pb];
      const double* pz = &z_[pb];
      double* tmp = s.tmp.data();
      u32* pass = s.pass.data();
      bound = 0.0;
      for (u32 i = 0; i < m; ++i) {
        double worst = s.worst[i];
        const u32 q = s.group[i];
        const double qx = x_[q], qy = y_[q], qz = z_[q];
        if (en.id == leaf || box_squared(nd, qx, qy, qz) < worst) {
          for (u32 t = 0; t < pm; ++t) tmp[t] = squared_distance(qx, qy, qz, px[t], py[t], pz[t]);
          // The points closer than the list end, branch-free, then inserted one by one.
          u32 np = 0;
          for (u32 t = 0; t < pm; ++t) {
            pass[np] = t;
            np += tmp[t] < worst ? 1u : 0u;
          }
          Near* list = &s.list[i * cap];
          std::size_t c = s.count[i];
          for (u32 j = 0; j < np; ++j) {
            const double v = tmp[pass[j]];
            if (!(v < worst)) continue;
            if (c == cap) --c;
            std::size_t at = c++;
            for (; at > 0 && list[at - 1].d2 > v; --at) list[at] = list[at - 1];
            list[at] = Near{v, pb + pass[j]};
            if (c == cap) worst = list[cap - 1].d2;
          }
          s.count[i] = c;
          s.worst[i] = worst;
        }
        bound = std::max(bound, worst);
      }
    }
  }

  void build(std::vector<BuildPoint>& pts, u32 b, u32 e, u32 depth) {
    depth_ = std::max(depth_, depth);
    const auto id = static_cast<u32>(nodes_.size());
    nodes_.emplace_back();
    begin_.push_back(b);
    end_.push_back(e);
    min_orig_.push_back(kNone);
    {
      Node& nd = nodes_.back();
      nd.right = kNone;
      nd.comp = kNone;
      nd.min_core = 0.0;
      for (int a = 0; a < 3; ++a) {
        nd.lo[a] = std::numeric_limits<double>::infinity();
        nd.hi[a] = -std::numeric_limits<double>::infinity();
      }
      u32 mo = kNone;
      for (u32 p = b; p < e; ++p) {
        mo = std::min(mo, pts[p].orig);
        for (int a = 0; a < 3; ++a) {
          nd.lo[a] = std::min(nd.lo[a], pts[p].c[a]);
          nd.hi[a] = std::max(nd.hi[a], pts[p].c[a]);
        }
      }
      min_orig_[id] = mo;
    }
    if (e - b <= leaf_size_) {
      leaves_.push_back(id);
      for (u32 p = b; p < e; ++p) leaf_of_[p] = id;
      return;
    }
    int dim = 0;
    double extent = -1.0;
    for (int a = 0; a < 3; ++a) {
      const double ex = nodes_[id].hi[a] - nodes_[id].lo[a];
      if (ex > extent) {
        extent = ex;
        dim = a;
      }
    }
    const u32 mid = b + (e - b) / 2;
    std::nth_element(pts.begin() + b, pts.begin() + mid, pts.begin() + e,
                     [dim](const BuildPoint& i, const BuildPoint& j) {
                       return i.c[dim] < j.c[dim] || (i.c[dim] == j.c[dim] && i.orig < j.orig);
                     });
    build(pts, b, mid, depth + 1);
    const auto right = static_cast<u32>(nodes_.size());
    nodes_[id].right = right;
    build(pts, mid, e, depth + 1);
  }

  double alpha_;
  u32 leaf_size_;
  u32 depth_ = 0;
  std::vector<Node> nodes_;
  std::vector<u32> begin_, end_, min_orig_, leaves_, leaf_of_;
  std::vector<u32> orig_;
  std::vector<double> x_, y_, z_;
  std::vector<double> core_;
};

/// Union-find with path halving and union by size.
class DisjointSets {
 public:
  explicit DisjointSets(u32 n) : parent_(n), size_(n, 1) {
    std::iota(parent_.begin(), parent_.end(), u32{0});
  }
  u32 find(u32 x) {
    while (parent_[x] != x) {
      parent_[x] = parent_[parent_[x]];
      x = parent_[x];
    }
    return x;
  }
  bool unite(u32 a, u32 b) {
    a = find(a);
    b = find(b);
    if (a == b) return false;
    if (size_[a] < size_[b]) std::swap(a, b);
    parent_[b] = a;
    size_[a] += size_[b];
    return true;
  }

 private:
  std::vector<u32> parent_;
  std::vector<u32> size_;
};

/// Exact minimum spanning tree of the mutual reachability graph (Boruvka on `tree`, seeded
/// with `seeds`), edges in original indices, sorted by (weight, smaller index, larger index).
inline std::vector<MstEdge> boruvka_mst(MrTree& tree, const Seeds& seeds, int threads) {
  const u32 n = tree.size();
  std::vector<MstEdge> mst;
  if (n < 2) return mst;
  mst.reserve(n - 1);

  // Tree positions by ascending core distance: a component scans its points in this order and
  // stops at the first whose core distance exceeds its best edge.
  std::vector<u32> by_core(n);
  std::iota(by_core.begin(), by_core.end(), u32{0});
  std::sort(by_core.begin(), by_core.end(), [&](u32 i, u32 j) {
    const double ci = tree.core(i), cj = tree.core(j);
    return ci < cj || (ci == cj && tree.orig(i) < tree.orig(j));
  });

  DisjointSets sets(n);
  std::vector<u32> comp(n);
  std::iota(comp.begin(), comp.end(), u32{0});
  tree.set_components(comp);

  // Per point: its exact lightest outgoing edge while the other end stays foreign (`sink`),
  // else a lower bound on it (`floor`). Both stay valid as components grow.
  std::vector<u32> sink(n, kNone);
  std::vector<EdgeKey> cached(n);
  std::vector<EdgeKey> floor(n, EdgeKey{-std::numeric_limits<double>::infinity(), 0, 0});
  for (u32 p = 0; p < n; ++p) {
    if (seeds.exact[p]) {
      sink[p] = seeds.sink[p];
      cached[p] = seeds.key[p];
    }
  }

  struct Choice {
    EdgeKey key;
    u32 src;
    u32 dst;
  };
  std::vector<Choice> choice, part;
  std::vector<u32> dense(n, kNone), start, members(n), fill;
  using Stack = std::vector<MrTree::Entry>;
  using Group = std::vector<u32>;

  // Drops cached edges that no longer leave the component; returns the lightest that does.
  auto validated = [&](const u32* first, const u32* last, Choice ch) {
    for (const u32* it = first; it != last; ++it) {
      const u32 p = *it;
      if (sink[p] == kNone) continue;
      if (comp[sink[p]] != comp[p]) {
        if (cached[p] < ch.key) ch = Choice{cached[p], p, sink[p]};
      } else {
        floor[p] = cached[p];
        sink[p] = kNone;
      }
    }
    return ch;
  };
  // Searches the points of [first, last) (tree order, one component) for edges lighter than
  // `ch`, the points of each leaf together.
  auto scan = [&](const u32* first, const u32* last, Choice& ch, Stack& stack, Group& group) {
    for (const u32* it = first; it != last;) {
      const u32 leaf = tree.leaf_of(*it);
      u32 m = 0;
      for (; it != last && tree.leaf_of(*it) == leaf; ++it) {
        const u32 p = *it;
        if (sink[p] == kNone && tree.core(p) <= ch.key.w && floor[p] < ch.key) group[m++] = p;
      }
      if (m == 0) continue;
      tree.search_group(group.data(), m, comp, ch.key, ch.src, ch.dst, stack.data());
      for (u32 i = 0; i < m; ++i) {
        const u32 p = group[i];
        if (p == ch.src) {
          sink[p] = ch.dst;
          cached[p] = ch.key;
        } else {
          floor[p] = ch.key;
        }
      }
    }
  };

  for (bool first_round = true; mst.size() + 1 < n; first_round = false) {
    // Number the components in order of their smallest (core, original index), and group
    // their points, each group in tree order.
    u32 num = 0;
    for (u32 p : by_core)
      if (dense[comp[p]] == kNone) dense[comp[p]] = num++;
    start.assign(std::size_t{num} + 1, 0);
    for (u32 p = 0; p < n; ++p) ++start[dense[comp[p]] + 1];
    for (u32 c = 0; c < num; ++c) start[c + 1] += start[c];
    fill.assign(start.begin(), start.end() - 1);
    for (u32 p = 0; p < n; ++p) members[fill[dense[comp[p]]]++] = p;
    choice.assign(num, Choice{EdgeKey{}, kNone, kNone});
    if (first_round) {
      for (u32 c = 0; c < num; ++c) {
        const u32 p = members[start[c]];
        if (seeds.sink[p] != kNone) choice[c] = Choice{seeds.key[p], p, seeds.sink[p]};
      }
    }

    // All components but the largest, each by one thread.
    u32 largest = 0;
    for (u32 c = 1; c < num; ++c)
      if (start[c + 1] - start[c] > start[largest + 1] - start[largest]) largest = c;
    parallel_for(num, threads, 16, [&](std::size_t cb, std::size_t ce, int) {
      Stack stack(tree.stack_size());
      Group group(tree.leaf_size());
      for (std::size_t c = cb; c < ce; ++c) {
        if (c == largest) continue;
        const u32* first = &members[start[c]];
        const u32* last = &members[start[c + 1]];
        choice[c] = validated(first, last, choice[c]);
        scan(first, last, choice[c], stack, group);
      }
    });
    // The largest, bounded by the lightest edge the others found into it (often its answer),
    // its points split into fixed chunks searched in parallel.
    {
      Choice& big = choice[largest];
      const u32 big_comp = comp[members[start[largest]]];
      for (u32 c = 0; c < num; ++c) {
        const Choice& ch = choice[c];
        if (c != largest && ch.src != kNone && comp[ch.dst] == big_comp && ch.key < big.key)
          big = Choice{ch.key, ch.dst, ch.src};
      }
      const u32* first = &members[start[largest]];
      const std::size_t m = start[largest + 1] - start[largest];
      big = validated(first, first + m, big);
      constexpr std::size_t kChunk = 512;
      part.assign((m + kChunk - 1) / kChunk, big);
      parallel_for(m, threads, kChunk, [&](std::size_t b, std::size_t e, int) {
        Stack stack(tree.stack_size());
        Group group(tree.leaf_size());
        scan(first + b, first + e, part[b / kChunk], stack, group);
      });
      for (const Choice& ch : part)
        if (ch.key < big.key) big = ch;
    }

    std::sort(choice.begin(), choice.end(),
              [](const Choice& a, const Choice& b) { return a.key < b.key; });
    for (const Choice& ch : choice) {
      if (ch.src == kNone) continue;
      if (sets.unite(ch.src, ch.dst))
        mst.push_back({tree.orig(ch.src), tree.orig(ch.dst), ch.key.w});
    }
    for (u32 p = 0; p < n; ++p) {
      dense[comp[p]] = kNone;
      comp[p] = sets.find(p);
    }
    tree.set_components(comp);
  }
  std::sort(mst.begin(), mst.end(), [](const MstEdge& x, const MstEdge& y) {
    return make_edge_key(x.w, x.a, x.b) < make_edge_key(y.w, y.a, y.b);
  });
  return mst;
}

/// Throws rvloss::invalid_argument naming the first out-of-range field of `params`.
inline void check_params(const HdbscanOptions& params) {
  require(params.min_cluster_size >= 2, "min_cluster_size", "must be >= 2, got ",
          params.min_cluster_size);
  require(params.min_samples >= 0, "min_samples", "must be >= 0 (0 = min_cluster_size), got ",
          params.min_samples);
  require(params.cluster_selection_epsilon >= 0.0, "cluster_selection_epsilon",
          "must be >= 0, got ", params.cluster_selection_epsilon);
  require(params.alpha > 0.0, "alpha", "must be > 0, got ", params.alpha);
  require(params.cluster_selection_method == ClusterSelection::eom ||
              params.cluster_selection_method == ClusterSelection::leaf,
          "cluster_selection_method", "must be eom or leaf");
  require(params.num_threads >= 0, "num_threads", "must be >= 0, got ", params.num_threads);
}

/// The package's effective `min_samples` for `n` points (checks n >= 2).
inline int effective_min_samples(const HdbscanOptions& params, Eigen::Index n) {
  require(n >= 2, "points", "HDBSCAN needs at least 2 points, got ", n);
  require(n <= std::numeric_limits<int>::max() / 2, "points", "too many points: ", n);
  const int ms = params.min_samples == 0 ? params.min_cluster_size : params.min_samples;
  return static_cast<int>(std::max<Eigen::Index>(1, std::min<Eigen::Index>(n - 1, ms)));
}

/// Validated cloud -> sorted MST of its mutual reachability graph.
template <class Cloud>
std::vector<MstEdge> hdbscan_mst(const Cloud& points, const HdbscanOptions& params) {
  check_params(params);
  // Coordinates are used in double: beyond the double limit squared distances overflow.
  check_magnitude<double>(check_cloud(points, "points"), "points");
  const int ms = effective_min_samples(params, traits::size(points));
  const auto entries =
      static_cast<std::uint64_t>(traits::size(points)) * (static_cast<std::uint64_t>(ms) + 1);
  require(entries <= kMaxNeighbourEntries, "min_samples", "#P x (min_samples + 1) = ", entries,
          " neighbour entries (effective min_samples ", ms, ") exceed the bound of ",
          kMaxNeighbourEntries, " (4 bytes each); lower min_samples or min_cluster_size");
  const std::vector<double> xyz = packed_xyz(points);
  MrTree tree(xyz, params.alpha);
  const Seeds seeds = tree.core_distances(static_cast<std::size_t>(ms) + 1, params.num_threads);
  return boruvka_mst(tree, seeds, params.num_threads);
}

}  // namespace hdb
}  // namespace detail
}  // namespace rvloss
