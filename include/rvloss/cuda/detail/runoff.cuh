#pragma once
/// \file cuda/detail/runoff.cuh
/// The runoff vote of one direction on the device (docs/semantics.md "Runoff vote"): clusters by
/// sorting labels, stage-1 guided NN motions and their candidates, stage-2 votes flat over all
/// (cluster, point, candidate) triples, the per-cluster winner, and the free-form NN.
/// Memory is O(#points x k).

#include <thrust/binary_search.h>
#include <thrust/copy.h>
#include <thrust/execution_policy.h>
#include <thrust/fill.h>
#include <thrust/for_each.h>
#include <thrust/functional.h>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/iterator/discard_iterator.h>
#include <thrust/iterator/transform_iterator.h>
#include <thrust/iterator/zip_iterator.h>
#include <thrust/reduce.h>
#include <thrust/scan.h>
#include <thrust/sequence.h>
#include <thrust/sort.h>
#include <thrust/transform.h>
#include <thrust/tuple.h>

#include <cstdint>

#include "rvloss/cuda/detail/config.cuh"
#include "rvloss/cuda/detail/grid.cuh"
#include "rvloss/cuda/detail/keys.cuh"
#include "rvloss/cuda/detail/memory.cuh"
#include "rvloss/cuda/detail/nn_stats.cuh"
#include "rvloss/cuda/detail/votes.cuh"

namespace rvloss {
namespace cuda {
namespace detail {

/// Points grouped by cluster as rvloss::make_clusters groups them: labels >= 0 by ascending
/// label, then one singleton per negative label in index order; points by ascending index.
struct DeviceClusters {
  Buffer<std::uint32_t> order;    ///< point index by position
  Buffer<std::uint32_t> cluster;  ///< cluster by position
  Buffer<std::uint32_t> offset;   ///< #clusters + 1 first positions
  std::uint32_t size = 0;         ///< number of clusters
};

struct ClusterSortKey {
  const std::int32_t* labels;
  RVLOSS_HD std::uint64_t operator()(std::uint32_t i) const {
    return labels[i] >= 0 ? static_cast<std::uint64_t>(labels[i]) : (std::uint64_t{1} << 31) + i;
  }
};

struct StartsCluster {
  const std::uint64_t* key;
  RVLOSS_HD std::uint32_t operator()(std::uint64_t pos) const {
    return pos > 0 && key[pos] != key[pos - 1] ? 1u : 0u;
  }
};

inline DeviceClusters make_clusters(DeviceWorkspace& ws, const std::int32_t* labels,
                                    std::uint32_t n) {
  auto pol = policy(ws);
  DeviceClusters dc{Buffer<std::uint32_t>(ws, n), Buffer<std::uint32_t>(ws, n),
                    Buffer<std::uint32_t>(), 0};
  Buffer<std::uint64_t> key(ws, n);
  thrust::sequence(pol, dc.order.get(), dc.order.get() + n);
  thrust::transform(pol, dc.order.get(), dc.order.get() + n, key.get(), ClusterSortKey{labels});
  thrust::stable_sort_by_key(pol, key.get(), key.get() + n, dc.order.get());
  thrust::transform(pol, thrust::counting_iterator<std::uint64_t>(0),
                    thrust::counting_iterator<std::uint64_t>(n), dc.cluster.get(),
                    StartsCluster{key.get()});
  thrust::inclusive_scan(pol, dc.cluster.get(), dc.cluster.get() + n, dc.cluster.get());
  dc.size = read(ws, dc.cluster.get(), n - 1) + 1;
  dc.offset = Buffer<std::uint32_t>(ws, std::uint64_t{dc.size} + 1);
  thrust::lower_bound(pol, dc.cluster.get(), dc.cluster.get() + n,
                      thrust::counting_iterator<std::uint32_t>(0),
                      thrust::counting_iterator<std::uint32_t>(dc.size + 1), dc.offset.get());
  return dc;
}

/// Stage 1: key of the guided NN motion NN(P_i + G_i, Q) - P_i of the point at each position.
struct GuidedMotion {
  GridView q;
  const float* p;
  const float* g;
  const std::uint32_t* order;
  double step;
  Key* out;
  RVLOSS_HD void operator()(std::uint64_t pos) const {
    const std::uint64_t i = order[pos];
    const float px = p[3 * i], py = p[3 * i + 1], pz = p[3 * i + 2];
    const std::uint32_t a =
        q.nearest(fadd(px, g[3 * i]), fadd(py, g[3 * i + 1]), fadd(pz, g[3 * i + 2]));
    out[pos] = motion_key(q.x[a], q.y[a], px, py, step);
  }
};

/// Stage 2: vote f of the flat layout (cluster c owns [block[c], block[c + 1]); its vote
/// idx * k_c + j is point idx of c shifted by candidate j) as (cluster, key).
struct CandidateVote {
  GridView q;
  const float* p;
  const std::uint32_t* order;
  const std::uint32_t* offset;  ///< cluster -> first position
  const std::uint64_t* block;
  std::uint32_t nc;
  const std::uint32_t* cand_count;
  const std::uint32_t* cand_offset;
  const Key* cand_key;
  double step;
  std::uint32_t* cluster_out;
  Key* key_out;
  RVLOSS_HD void operator()(std::uint64_t f) const {
    const auto c = static_cast<std::uint32_t>(upper_bound(block, std::uint64_t{nc} + 1, f) - 1);
    const std::uint64_t local = f - block[c], kc = cand_count[c];
    const std::uint64_t idx = local / kc, j = local % kc;
    const std::uint64_t i = order[offset[c] + idx];
    const Key t = cand_key[cand_offset[c] + j];
    const float px = p[3 * i], py = p[3 * i + 1], pz = p[3 * i + 2];
    const std::uint32_t a = q.nearest(fadd(px, bin_flow(key_x(t), step)),
                                      fadd(py, bin_flow(key_y(t), step)), fadd(pz, 0.0f));
    cluster_out[f] = c;
    key_out[f] = motion_key(q.x[a], q.y[a], px, py, step);
  }
};

struct VoteCount {
  const std::uint32_t* offset;
  const std::uint32_t* cand_count;
  RVLOSS_HD std::uint64_t operator()(std::uint32_t c) const {
    return std::uint64_t{offset[c + 1] - offset[c]} * cand_count[c];
  }
};

/// Rigid flow T_i of the cluster's winning bin and free-form flow NN(P_i + T_i, Q) - P_i, as
/// rows of row-major #P x 3 outputs.
struct RigidAndFree {
  GridView q;
  const float* p;
  const std::uint32_t* order;
  const std::uint32_t* cluster;
  const Key* rigid_key;
  double step;
  float* rigid;
  float* free;
  RVLOSS_HD void operator()(std::uint64_t pos) const {
    const std::uint64_t i = order[pos];
    const Key t = rigid_key[cluster[pos]];
    const float tx = bin_flow(key_x(t), step), ty = bin_flow(key_y(t), step);
    const float px = p[3 * i], py = p[3 * i + 1], pz = p[3 * i + 2];
    const std::uint32_t a = q.nearest(fadd(px, tx), fadd(py, ty), fadd(pz, 0.0f));
    rigid[3 * i] = tx;
    rigid[3 * i + 1] = ty;
    rigid[3 * i + 2] = 0.0f;
    free[3 * i] = fsub(q.x[a], px);
    free[3 * i + 1] = fsub(q.y[a], py);
    free[3 * i + 2] = fsub(q.z[a], pz);
  }
};

/// Selection::consistency, vote by vote in candidate-major order (cluster c's block holds
/// candidate j's votes idx * k_c + j; here u = j * n_c + idx): the candidate of vote u, and 1
/// when that vote's bin lies within the 3 x 3 block around the candidate's own bin.
struct CandidateOfVote {
  const std::uint64_t* block;
  std::uint32_t nc;
  const std::uint32_t* cand_offset;
  const std::uint32_t* offset;
  RVLOSS_HD std::uint32_t operator()(std::uint64_t u) const {
    const auto c = static_cast<std::uint32_t>(upper_bound(block, std::uint64_t{nc} + 1, u) - 1);
    const std::uint64_t n_c = offset[c + 1] - offset[c];
    return cand_offset[c] + static_cast<std::uint32_t>((u - block[c]) / n_c);
  }
};

struct VoteInBlock {
  const std::uint64_t* block;
  std::uint32_t nc;
  const std::uint32_t* cand_offset;
  const std::uint32_t* cand_count;
  const std::uint32_t* offset;
  const Key* cand_key;
  const Key* keys;  ///< stage-2 keys in the flat layout
  RVLOSS_HD std::uint32_t operator()(std::uint64_t u) const {
    const auto c = static_cast<std::uint32_t>(upper_bound(block, std::uint64_t{nc} + 1, u) - 1);
    const std::uint64_t n_c = offset[c + 1] - offset[c], local = u - block[c];
    const std::uint64_t j = local / n_c, idx = local % n_c;
    const Key v = keys[block[c] + idx * cand_count[c] + j], t = cand_key[cand_offset[c] + j];
    const std::int64_t dx = std::int64_t{key_x(v)} - key_x(t);
    const std::int64_t dy = std::int64_t{key_y(v)} - key_y(t);
    return dx >= -1 && dx <= 1 && dy >= -1 && dy <= 1 ? 1u : 0u;
  }
};

/// Cluster of candidate g and (score, rank) of it.
struct CandidateCluster {
  const std::uint32_t* cand_offset;
  std::uint32_t nc;
  RVLOSS_HD std::uint32_t operator()(std::uint32_t g) const {
    return static_cast<std::uint32_t>(upper_bound(cand_offset, std::uint64_t{nc} + 1, g) - 1);
  }
};

struct ScoreAndRank {
  const std::uint32_t* cand_offset;
  const std::uint32_t* score;
  std::uint32_t nc;
  RVLOSS_HD thrust::tuple<std::uint32_t, std::uint32_t> operator()(std::uint32_t g) const {
    const std::uint32_t c = CandidateCluster{cand_offset, nc}(g);
    return thrust::make_tuple(score[g], g - cand_offset[c]);
  }
};

/// The higher score, ties to the smaller rank (a total order, so the reduction is exact).
struct MoreConsistent {
  using T = thrust::tuple<std::uint32_t, std::uint32_t>;
  RVLOSS_HD T operator()(const T& a, const T& b) const {
    if (thrust::get<0>(a) != thrust::get<0>(b))
      return thrust::get<0>(a) > thrust::get<0>(b) ? a : b;
    return thrust::get<1>(a) < thrust::get<1>(b) ? a : b;
  }
};

struct KeyOfRank {
  const std::uint32_t* cand_offset;
  const Key* cand_key;
  const std::uint32_t* rank;
  Key* out;
  RVLOSS_HD void operator()(std::uint32_t c) const { out[c] = cand_key[cand_offset[c] + rank[c]]; }
};

/// Runoff vote of the `n` >= 1 points `p` (row-major n x 3) guided by `g` (n x 3) with
/// `labels` (n), against the grid `q`, bin size `step` (m), `k` stage-1 candidates. Writes
/// `rigid` and `free` (row-major n x 3). With `consistency` the rigid flow is the most
/// consistent candidate (Selection::consistency) instead of the top stage-2 bin.
inline void runoff(DeviceWorkspace& ws, const float* p, const float* g, const std::int32_t* labels,
                   std::uint32_t n, const GridView& q, double step, std::uint32_t k, float* rigid,
                   float* free, bool consistency = false) {
  auto pol = policy(ws);
  const DeviceClusters dc = make_clusters(ws, labels, n);
  const std::uint32_t nc = dc.size;

  Candidates cand;
  {
    Buffer<Key> keys(ws, n);
    Buffer<std::uint32_t> cluster(ws, n);
    RVLOSS_NN_STAGE("stage1");
    thrust::for_each(pol, thrust::counting_iterator<std::uint64_t>(0),
                     thrust::counting_iterator<std::uint64_t>(n),
                     GuidedMotion{q, p, g, dc.order.get(), step, keys.get()});
    thrust::copy_n(pol, dc.cluster.get(), n, cluster.get());
    const Histogram h = histogram(ws, cluster.get(), keys.get(), n, nc);
    cand = select_candidates(ws, h, nc, k);
  }

  Buffer<std::uint64_t> block(ws, std::uint64_t{nc} + 1);
  thrust::fill_n(pol, block.get() + nc, 1, std::uint64_t{0});
  thrust::transform(pol, thrust::counting_iterator<std::uint32_t>(0),
                    thrust::counting_iterator<std::uint32_t>(nc), block.get(),
                    VoteCount{dc.offset.get(), cand.count.get()});
  thrust::exclusive_scan(pol, block.get(), block.get() + nc + 1, block.get());
  const std::uint64_t votes = read(ws, block.get(), nc);

  Buffer<Key> rigid_key(ws, nc);
  {
    Buffer<Key> keys(ws, votes);
    Buffer<std::uint32_t> cluster(ws, votes);
    RVLOSS_NN_STAGE("stage2");
    thrust::for_each(
        pol, thrust::counting_iterator<std::uint64_t>(0),
        thrust::counting_iterator<std::uint64_t>(votes),
        CandidateVote{q, p, dc.order.get(), dc.offset.get(), block.get(), nc, cand.count.get(),
                      cand.offset.get(), cand.key.get(), step, cluster.get(), keys.get()});
    if (consistency) {
      const std::uint32_t n_cand = read(ws, cand.offset.get(), nc);
      Buffer<std::uint32_t> cand_of(ws, n_cand), score(ws, n_cand), best_score(ws, nc),
          best_rank(ws, nc);
      const thrust::counting_iterator<std::uint64_t> u(0);
      thrust::reduce_by_key(
          pol,
          thrust::make_transform_iterator(
              u, CandidateOfVote{block.get(), nc, cand.offset.get(), dc.offset.get()}),
          thrust::make_transform_iterator(
              u + static_cast<std::ptrdiff_t>(votes),
              CandidateOfVote{block.get(), nc, cand.offset.get(), dc.offset.get()}),
          thrust::make_transform_iterator(
              u, VoteInBlock{block.get(), nc, cand.offset.get(), cand.count.get(), dc.offset.get(),
                             cand.key.get(), keys.get()}),
          cand_of.get(), score.get());
      const thrust::counting_iterator<std::uint32_t> gi(0);
      thrust::reduce_by_key(
          pol, thrust::make_transform_iterator(gi, CandidateCluster{cand.offset.get(), nc}),
          thrust::make_transform_iterator(gi + n_cand, CandidateCluster{cand.offset.get(), nc}),
          thrust::make_transform_iterator(gi, ScoreAndRank{cand.offset.get(), score.get(), nc}),
          thrust::make_discard_iterator(),
          thrust::make_zip_iterator(thrust::make_tuple(best_score.get(), best_rank.get())),
          thrust::equal_to<std::uint32_t>(), MoreConsistent{});
      thrust::for_each(
          pol, thrust::counting_iterator<std::uint32_t>(0),
          thrust::counting_iterator<std::uint32_t>(nc),
          KeyOfRank{cand.offset.get(), cand.key.get(), best_rank.get(), rigid_key.get()});
    } else {
      const Histogram h = histogram(ws, cluster.get(), keys.get(), votes, nc);
      top_bins(ws, h, nc, rigid_key.get());
    }
  }
  RVLOSS_NN_STAGE("free");
  thrust::for_each(
      pol, thrust::counting_iterator<std::uint64_t>(0), thrust::counting_iterator<std::uint64_t>(n),
      RigidAndFree{q, p, dc.order.get(), dc.cluster.get(), rigid_key.get(), step, rigid, free});
}

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
