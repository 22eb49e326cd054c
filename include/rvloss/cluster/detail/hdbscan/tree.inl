#pragma once
/// \file tree.inl
/// HDBSCAN cluster hierarchy: single linkage, condensed tree, EOM / leaf selection.
/// Included by rvloss/cluster/hdbscan.hpp (its machinery; not a public API).

namespace rvloss {
namespace detail {
namespace hdb {
/// Single-linkage merges (the package's `label()` output) from the sorted MST.
struct SingleLinkage {
  std::vector<u32> left;
  std::vector<u32> right;
  std::vector<double> dist;
  std::vector<u32> size;
};

inline SingleLinkage single_linkage(const std::vector<MstEdge>& mst, u32 n) {
  SingleLinkage sl;
  const std::size_t m = mst.size();
  sl.left.resize(m);
  sl.right.resize(m);
  sl.dist.resize(m);
  sl.size.resize(m);
  std::vector<u32> parent(std::size_t{n} + m, kNone);
  std::vector<u32> size(std::size_t{n} + m, 1);
  auto find = [&](u32 x) {
    u32 r = x;
    while (parent[r] != kNone) r = parent[r];
    while (parent[x] != kNone) {
      const u32 up = parent[x];
      parent[x] = r;
      x = up;
    }
    return r;
  };
  for (std::size_t i = 0; i < m; ++i) {
    const u32 a = find(mst[i].a), b = find(mst[i].b);
    const auto node = static_cast<u32>(n + i);
    sl.left[i] = a;
    sl.right[i] = b;
    sl.dist[i] = mst[i].w;
    sl.size[i] = size[node] = size[a] + size[b];
    parent[a] = parent[b] = node;
  }
  return sl;
}

/// Condensed tree in the package's row order, with cluster ids relative to the root (0).
struct Condensed {
  std::vector<u32> parent;  ///< cluster id - n
  std::vector<u32> child;   ///< point index, or n + cluster id
  std::vector<double> lambda;
  std::vector<u32> size;
  u32 num_clusters = 1;
};

inline Condensed condense(const SingleLinkage& sl, u32 n, u32 min_cluster_size) {
  Condensed ct;
  const u32 root = 2 * n - 2;
  std::vector<u32> relabel(std::size_t{root} + 1, 0);
  std::vector<u32> queue, sub;
  queue.reserve(n);
  queue.push_back(root);
  ct.parent.reserve(2 * std::size_t{n});
  ct.child.reserve(2 * std::size_t{n});
  ct.lambda.reserve(2 * std::size_t{n});
  ct.size.reserve(2 * std::size_t{n});
  auto row = [&](u32 parent, u32 child, double lambda, u32 size) {
    ct.parent.push_back(parent);
    ct.child.push_back(child);
    ct.lambda.push_back(lambda);
    ct.size.push_back(size);
  };
  auto count = [&](u32 node) { return node >= n ? sl.size[node - n] : u32{1}; };
  // Points of the subtree at `node`, breadth first, leave `parent` at `lambda`.
  auto fall_out = [&](u32 node, u32 parent, double lambda) {
    sub.assign(1, node);
    for (std::size_t h = 0; h < sub.size(); ++h) {
      const u32 x = sub[h];
      if (x < n) {
        row(parent, x, lambda, 1);
      } else {
        sub.push_back(sl.left[x - n]);
        sub.push_back(sl.right[x - n]);
      }
    }
  };
  for (std::size_t head = 0; head < queue.size(); ++head) {
    const u32 node = queue[head];
    const u32 i = node - n;
    const u32 l = sl.left[i], r = sl.right[i];
    const double d = sl.dist[i];
    const double lambda = d > 0.0 ? 1.0 / d : std::numeric_limits<double>::infinity();
    const u32 lc = count(l), rc = count(r);
    const u32 here = relabel[node];
    if (lc >= min_cluster_size && rc >= min_cluster_size) {
      relabel[l] = ct.num_clusters++;
      row(here, n + relabel[l], lambda, lc);
      relabel[r] = ct.num_clusters++;
      row(here, n + relabel[r], lambda, rc);
      queue.push_back(l);
      queue.push_back(r);
    } else if (lc < min_cluster_size && rc < min_cluster_size) {
      fall_out(l, here, lambda);
      fall_out(r, here, lambda);
    } else if (lc < min_cluster_size) {
      relabel[r] = here;
      fall_out(l, here, lambda);
      queue.push_back(r);
    } else {
      relabel[l] = here;
      fall_out(r, here, lambda);
      queue.push_back(l);
    }
  }
  return ct;
}

/// Flat clustering from the condensed tree (the package's `get_clusters`).
inline void select_clusters(const Condensed& ct, u32 n, const HdbscanOptions& params,
                            HdbscanResult& out) {
  const u32 k = ct.num_clusters;
  const std::size_t rows = ct.parent.size();
  const double eps = params.cluster_selection_epsilon;
  const bool single = params.allow_single_cluster;
  std::vector<double> birth(k, 0.0), death(k, 0.0), stability(k, 0.0);
  std::vector<u32> up(k, kNone), first(k, kNone), second(k, kNone);
  std::vector<double> point_lambda(n, 0.0);
  std::vector<u32> point_parent(n, 0);
  double max_lambda = 0.0;
  for (std::size_t r = 0; r < rows; ++r) {
    const u32 p = ct.parent[r], c = ct.child[r];
    const double l = ct.lambda[r];
    death[p] = std::max(death[p], l);
    max_lambda = std::max(max_lambda, l);
    if (c >= n) {
      const u32 cc = c - n;
      birth[cc] = l;
      up[cc] = p;
      (first[p] == kNone ? first[p] : second[p]) = cc;
    } else {
      point_lambda[c] = l;
      point_parent[c] = p;
    }
  }
  for (std::size_t r = 0; r < rows; ++r) {
    const u32 p = ct.parent[r];
    stability[p] += (ct.lambda[r] - birth[p]) * double(ct.size[r]);
  }

  std::vector<char> selected(k, 0);
  const u32 lowest = single ? 0 : 1;  // ids the package may select
  auto leaf_eps = [&](u32 c) { return 1.0 / birth[c]; };
  // The package's epsilon search: a candidate born below `eps` is replaced by its first
  // ancestor born above `eps` (or by the root's child, or the root with allow_single_cluster).
  auto epsilon_search = [&](const std::vector<char>& candidates) {
    std::vector<char> chosen(k, 0), processed(k, 0);
    std::vector<u32> sub;
    for (u32 c = 1; c < k; ++c) {
      if (!candidates[c]) continue;
      if (!(leaf_eps(c) < eps)) {
        chosen[c] = 1;
        continue;
      }
      if (processed[c]) continue;
      u32 e = c;
      for (;;) {
        const u32 p = up[e];
        if (p == 0) {
          e = single ? 0 : e;
          break;
        }
        if (leaf_eps(p) > eps) {
          e = p;
          break;
        }
        e = p;
      }
      chosen[e] = 1;
      sub.assign(1, e);
      for (std::size_t h = 0; h < sub.size(); ++h) {
        const u32 x = sub[h];
        if (x != e) processed[x] = 1;
        if (first[x] != kNone) sub.push_back(first[x]);
        if (second[x] != kNone) sub.push_back(second[x]);
      }
    }
    return chosen;
  };

  if (params.cluster_selection_method == ClusterSelection::eom) {
    std::vector<char> kept(k, 0);
    for (u32 c = k; c-- > lowest;) {
      // The package sums child stabilities in single precision.
      float subtree = 0.0f;
      if (first[c] != kNone) subtree = static_cast<float>(double(subtree) + stability[first[c]]);
      if (second[c] != kNone) subtree = static_cast<float>(double(subtree) + stability[second[c]]);
      if (double(subtree) > stability[c]) {
        stability[c] = double(subtree);
      } else {
        kept[c] = 1;
      }
    }
    std::vector<char> covered(k, 0);
    for (u32 c = 0; c < k; ++c) {
      const bool above = c > 0 && (covered[up[c]] != 0);
      selected[c] = kept[c] && !above;
      covered[c] = above || kept[c];
    }
    if (eps != 0.0 && k > 1 && !(selected[0] && single)) {
      const std::vector<char> chosen = epsilon_search(selected);
      for (u32 c = 0; c < k; ++c) selected[c] = c >= lowest && chosen[c];
    }
  } else if (k > 1) {
    std::vector<char> leaves(k, 0);
    for (u32 c = 1; c < k; ++c) leaves[c] = first[c] == kNone;
    const std::vector<char> chosen = eps != 0.0 ? epsilon_search(leaves) : leaves;
    for (u32 c = 0; c < k; ++c) selected[c] = c >= lowest && chosen[c];
  }

  std::vector<int> label_of(k, -1);
  int num = 0;
  for (u32 c = 0; c < k; ++c)
    if (selected[c]) label_of[c] = num++;
  std::vector<u32> owner(k, 0);
  for (u32 c = 1; c < k; ++c) owner[c] = selected[c] ? c : owner[up[c]];

  out.num_clusters = num;
  out.labels = Eigen::VectorXi::Constant(n, -1);
  out.probabilities = Eigen::VectorXd::Zero(n);
  const bool root_only = num == 1 && selected[0];
  for (u32 i = 0; i < n; ++i) {
    const u32 o = owner[point_parent[i]];
    const double l = point_lambda[i];
    if (o == 0) {
      if (!root_only) continue;
      if (eps != 0.0 ? !(l >= 1.0 / eps) : !(l >= death[0])) continue;
    }
    out.labels[i] = label_of[o];
    const double m = death[o];
    out.probabilities[i] = (m == 0.0 || !std::isfinite(l)) ? 1.0 : std::min(l, m) / m;
  }

  std::vector<double> members(static_cast<std::size_t>(num), 0.0);
  for (u32 i = 0; i < n; ++i)
    if (out.labels[i] >= 0) members[static_cast<std::size_t>(out.labels[i])] += 1.0;
  out.cluster_persistence.resize(num);
  for (u32 c = 0; c < k; ++c) {
    if (!selected[c]) continue;
    const auto j = static_cast<std::size_t>(label_of[c]);
    const bool trivial = std::isinf(max_lambda) || max_lambda == 0.0 || members[j] == 0.0;
    out.cluster_persistence[label_of[c]] = trivial ? 1.0 : stability[c] / (members[j] * max_lambda);
  }

  HdbscanCondensedTree& tree = out.condensed_tree;
  const auto r = static_cast<Eigen::Index>(rows);
  tree.parent.resize(r);
  tree.child.resize(r);
  tree.lambda.resize(r);
  tree.child_size.resize(r);
  for (Eigen::Index i = 0; i < r; ++i) {
    const auto ri = static_cast<std::size_t>(i);
    tree.parent[i] = static_cast<int>(n + ct.parent[ri]);
    tree.child[i] = static_cast<int>(ct.child[ri]);
    tree.lambda[i] = ct.lambda[ri];
    tree.child_size[i] = static_cast<int>(ct.size[ri]);
  }
}

}  // namespace hdb
}  // namespace detail
}  // namespace rvloss
