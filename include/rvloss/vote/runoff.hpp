#pragma once
/// \file vote/runoff.hpp
/// The two-stage runoff vote and the free-form flow (docs/semantics.md "Runoff vote").
/// Stage 2: every point of a cluster votes once per stage-1 candidate t with the quantized
/// NN(P_i + t, Q) - P_i; the cluster's rigid flow T is the top bin of those votes. The
/// free-form flow is FF_i = NN(P_i + T_i, Q) - P_i. Options::selection and Options::rigid_model
/// change how T is chosen (docs/semantics.md "Beyond the paper").

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <vector>

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/options.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/result.hpp"
#include "rvloss/util/parallel.hpp"
#include "rvloss/util/scratch.hpp"
#include "rvloss/vote/grf.hpp"
#include "rvloss/vote/se2.hpp"
#include "rvloss/vote/votes.hpp"

namespace rvloss {
namespace detail {

/// Positions of `plan` cluster by cluster, each cluster's in the order of `spatial` (the rows of
/// P in a spatially coherent order, e.g. KdTree::leaf_order(); empty = index order), into
/// `visit`; `pos_of` and `cursor` are scratch.
inline void visit_order(const VotePlan& plan, const std::vector<std::uint32_t>& spatial,
                        std::vector<std::uint32_t>& visit, std::vector<std::uint32_t>& pos_of,
                        std::vector<std::uint32_t>& cursor) {
  const ClusterIndex& ci = plan.clusters;
  visit.resize(ci.order.size());
  if (spatial.empty()) {
    for (std::uint32_t pos = 0; pos < visit.size(); ++pos) visit[pos] = pos;
    return;
  }
  require(spatial.size() == visit.size(), "spatial", "has ", spatial.size(),
          " entries for a cloud of ", visit.size(), " points");
  pos_of.resize(ci.order.size());
  for (std::uint32_t pos = 0; pos < pos_of.size(); ++pos) pos_of[ci.order[pos]] = pos;
  cursor.assign(ci.offsets.begin(), ci.offsets.end() - 1);
  for (const std::uint32_t i : spatial) {
    const std::uint32_t pos = pos_of[i];
    visit[cursor[plan.cluster_of[pos]]++] = pos;
  }
}

/// Index of the most consistent candidate of a cluster (Selection::consistency): candidate j's
/// score is the number of its stage-2 votes (vote idx * kc + j of `keys`, idx < n) within the
/// 3 x 3 block of bins around its own bin `cand[j]`; the highest score wins, ties to the smaller
/// j (the better stage-1 rank). `score` is scratch.
inline std::size_t most_consistent(const Key* keys, std::size_t n, const Bin* cand, std::size_t kc,
                                   std::vector<std::uint32_t>& score) {
  score.assign(kc, 0u);
  for (std::size_t idx = 0; idx < n; ++idx) {
    const Key* row = keys + idx * kc;
    for (std::size_t j = 0; j < kc; ++j) {
      const std::int64_t dx = std::int64_t{key_x(row[j])} - key_x(cand[j].key);
      const std::int64_t dy = std::int64_t{key_y(row[j])} - key_y(cand[j].key);
      score[j] += dx >= -1 && dx <= 1 && dy >= -1 && dy <= 1;
    }
  }
  std::size_t best = 0;
  for (std::size_t j = 1; j < kc; ++j)
    if (score[j] > score[best]) best = j;
  return best;
}

/// Storage of a runoff vote, reusable by the next one (Workspace keeps one across calls).
template <class Scalar>
struct RunoffStorage {
  std::vector<std::uint32_t> row_of, pos_of, cursor, cand_order;
  std::vector<TreePos> nn1, free_hint;
  std::vector<Key> keys1, rigid_key;
  std::vector<Eigen::Matrix<Scalar, 3, 1>> ps;
  std::vector<std::size_t> block;
  std::vector<std::uint8_t> reused;
  Scratch<Key> keys2;
  Scratch<TreePos> answers;
  AnySlot votes;  ///< std::vector<Policy::votes_type>, one per thread
  std::vector<std::vector<std::uint32_t>> scores;  ///< Selection::consistency, one per thread
  Se2Storage se2;
};

/// The stage-2 votes of all clusters: cluster c owns votes [block[c], block[c + 1]) of
/// `s.block`, and vote idx * k_c + j of its block is its slot idx shifted by candidate j, with
/// `answers` the tree position of NN(P_i + t_j, Q) and `keys` its quantized motion.
struct CandidateVotes {
  const Key* keys;
  const TreePos* answers;
};

/// Stage 1 (Algorithm 1, guided vote): the slots (`s.row_of`, the rows of P in visiting order,
/// see visit_order()), the points copied into that order (`s.ps`), and per slot the guided NN
/// `s.nn1` with its quantized motion `s.keys1`.
template <class Scalar, class CloudP, class CloudG>
void guided_stage(const CloudP& P, const KdTree<Scalar>& Q, const CloudG& G, const VotePlan& plan,
                  int nt, const std::vector<std::uint32_t>& spatial,
                  const std::vector<std::uint32_t>& hints, RunoffStorage<Scalar>& s) {
  const ClusterIndex& ci = plan.clusters;
  visit_order(plan, spatial, s.row_of, s.pos_of, s.cursor);
  for (std::uint32_t& r : s.row_of) r = ci.order[r];
  guided_motions(P, Q, G, plan, nt, s.row_of, s.nn1, s.keys1,
                 hints.empty() ? nullptr : hints.data());
  s.ps.resize(s.row_of.size());
  for (std::size_t slot = 0; slot < s.ps.size(); ++slot)
    s.ps[slot] = traits::point(P, static_cast<Eigen::Index>(s.row_of[slot]));
}

/// Stage 2 queries: NN(P_i + t, Q) for every point and every stage-1 candidate t of its cluster,
/// point by point over all clusters (chunks of about 2048 queries, so that large clusters spread
/// over threads). Each point visits its candidates in key order, so consecutive shifts are close;
/// each query is seeded with the closest of the point's previous candidate's answer (or its
/// stage-1 answer), its stage-1 answer and the previous point's answer for the same candidate.
template <class Scalar>
CandidateVotes candidate_queries(const KdTree<Scalar>& Q, const VotePlan& plan,
                                 const Candidates& cand, int nt, RunoffStorage<Scalar>& s) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  const ClusterIndex& ci = plan.clusters;
  const std::size_t nc = ci.size(), n_slots = ci.order.size();
  std::vector<std::size_t>& block = s.block;
  block.assign(nc + 1, 0);
  for (std::size_t c = 0; c < nc; ++c)
    block[c + 1] =
        block[c] + std::size_t{ci.cluster_size(c)} * (cand.offsets[c + 1] - cand.offsets[c]);
  require(block[nc] <= plan.max_votes, "k", "the stage-2 vote needs ", block[nc],
          " votes (cluster sizes times their candidates), more than max_votes = ", plan.max_votes,
          " (about 12 bytes and one NN search each); lower k or raise Options::max_votes");
  // Every entry is written below, so the buffers are left uninitialised.
  Key* const keys = s.keys2.get(block[nc]);
  TreePos* const answers = s.answers.get(block[nc]);
  std::vector<std::uint32_t>& visit = s.cand_order;
  visit.resize(cand.bins.size());
  for (std::size_t c = 0; c < nc; ++c) {
    const std::uint32_t o = cand.offsets[c], kc = cand.offsets[c + 1] - o;
    for (std::uint32_t j = 0; j < kc; ++j) visit[o + j] = j;
    std::sort(visit.begin() + o, visit.begin() + o + kc, [&](std::uint32_t a, std::uint32_t b) {
      return cand.bins[o + a].key < cand.bins[o + b].key;
    });
  }
  const std::size_t grain =
      std::max<std::size_t>(1, 2048 * n_slots / std::max<std::size_t>(block[nc], 1));
  parallel_for(n_slots, nt, grain, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t slot = b; slot < e; ++slot) {
      const std::uint32_t c = plan.cluster_of[slot];
      const std::uint32_t o = cand.offsets[c], kc = cand.offsets[c + 1] - o;
      const std::size_t row = block[c] + (slot - ci.offsets[c]) * kc;
      const bool prev_same = slot > b && plan.cluster_of[slot - 1] == c;
      const Vec3 p = s.ps[slot];
      const TreePos guided = s.nn1[slot];
      const double bin = plan.params[c].step;
      TreePos previous = guided;
      for (std::uint32_t step = 0; step < kc; ++step) {
        const std::uint32_t j = visit[o + step];
        const Vec3 q = p + cand.flow(plan, c, j).template cast<Scalar>();
        TreePos hint = previous;
        Scalar hint_d = Q.squared_distance_at(q.data(), hint);
        const auto consider = [&](TreePos other) {
          const Scalar d = Q.squared_distance_at(q.data(), other);
          if (d < hint_d) hint = other, hint_d = d;
        };
        if (step > 0) consider(guided);
        if (prev_same) consider(answers[row - kc + j]);
        previous = Q.nearest_position(q, hint);
        answers[row + j] = previous;
        keys[row + j] = motion_key(Q.point_at(previous), p, bin);
      }
    }
  });
  return {keys, answers};
}

/// Stage 2 vote: the rigid flow T of each cluster (`s.rigid_key`), its top bin of the stage-2
/// votes (Selection::votes) or its most consistent candidate (Selection::consistency). When T is
/// one of the candidates (`s.reused`), that candidate's answers are the free-form NNs and the
/// cluster's rows of `rigid` and `free` are written here; otherwise the closest answer to
/// P_i + T is kept in `s.free_hint` to seed the free-form query. With `keep_nn` (the se2 fit
/// needs it), `s.free_hint` holds NN(P_i + T) for reused clusters too.
template <class Scalar, class Policy>
void rigid_vote(const KdTree<Scalar>& Q, const VotePlan& plan, const Candidates& cand,
                const CandidateVotes& votes2, const Policy&, bool consistency, bool keep_nn, int nt,
                Points<Scalar>& rigid, Points<Scalar>& free, RunoffStorage<Scalar>& s) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  using Votes = typename Policy::votes_type;
  const ClusterIndex& ci = plan.clusters;
  const std::size_t nc = ci.size(), n_slots = ci.order.size();
  const auto threads = static_cast<std::size_t>(nt);
  if (consistency && s.scores.size() < threads) s.scores.resize(threads);
  std::vector<Votes>& votes = s.votes.template get<std::vector<Votes>>();
  if (votes.size() < threads) votes.resize(threads);
  s.rigid_key.resize(nc);
  s.free_hint.resize(n_slots);
  s.reused.resize(nc);
  rigid.resize(static_cast<Eigen::Index>(n_slots), 3);
  free.resize(static_cast<Eigen::Index>(n_slots), 3);
  parallel_for(nc, nt, 16, [&](std::size_t b, std::size_t e, int tid) {
    Votes& v = votes[static_cast<std::size_t>(tid)];
    for (std::size_t c = b; c < e; ++c) {
      const std::size_t n = ci.cluster_size(c), kc = cand.offsets[c + 1] - cand.offsets[c];
      const Key* const keys = votes2.keys + s.block[c];
      const TreePos* const answers = votes2.answers + s.block[c];
      std::size_t same = kc;
      Key key;
      if (consistency) {
        same = most_consistent(keys, n, cand.bins.data() + cand.offsets[c], kc,
                               s.scores[static_cast<std::size_t>(tid)]);
        key = cand.bins[cand.offsets[c] + same].key;
      } else {
        v.clear();
        for (std::size_t f = 0; f < n * kc; ++f) v.add(keys[f]);
        v.finalize();
        key = top_bin(v).key;
        for (std::size_t j = 0; j < kc; ++j)
          if (cand.bins[cand.offsets[c] + j].key == key) same = j;
      }
      s.rigid_key[c] = key;
      const double step = plan.params[c].step;
      const Vec3 T(Scalar(key_x(key) * step), Scalar(key_y(key) * step), Scalar(0));
      s.reused[c] = same < kc;
      for (std::size_t idx = 0; idx < n; ++idx) {
        const std::size_t slot = ci.offsets[c] + idx;
        const TreePos* const row = answers + idx * kc;
        const Vec3& p = s.ps[slot];
        if (s.reused[c]) {
          const auto i = static_cast<Eigen::Index>(s.row_of[slot]);
          rigid.row(i) = T.transpose();
          free.row(i) = (Q.point_at(row[same]) - p).transpose();
          if (keep_nn) s.free_hint[slot] = row[same];
          continue;
        }
        const Vec3 q = p + T;
        TreePos best = s.nn1[slot];
        Scalar best_d = Q.squared_distance_at(q.data(), best);
        for (std::size_t j = 0; j < kc; ++j) {
          const Scalar d = Q.squared_distance_at(q.data(), row[j]);
          if (d < best_d) best_d = d, best = row[j];
        }
        s.free_hint[slot] = best;
      }
    }
  });
}

/// Free-form flow FF_i = NN(P_i + T, Q) - P_i of the clusters whose T is not a candidate (the
/// others were written by rigid_vote()), seeded by `s.free_hint`; with `keep_nn` the answers
/// replace the hints. Returns the number of queries.
template <class Scalar>
std::size_t free_form(const KdTree<Scalar>& Q, const VotePlan& plan, bool keep_nn, int nt,
                      Points<Scalar>& rigid, Points<Scalar>& free, RunoffStorage<Scalar>& s) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  parallel_for(s.ps.size(), nt, 1024, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t slot = b; slot < e; ++slot) {
      const std::uint32_t c = plan.cluster_of[slot];
      if (s.reused[c]) continue;
      const double step = plan.params[c].step;
      const Vec3 T(Scalar(key_x(s.rigid_key[c]) * step), Scalar(key_y(s.rigid_key[c]) * step),
                   Scalar(0));
      const Vec3& p = s.ps[slot];
      const TreePos a = Q.nearest_position(Vec3(p + T), s.free_hint[slot]);
      const auto i = static_cast<Eigen::Index>(s.row_of[slot]);
      rigid.row(i) = T.transpose();
      free.row(i) = (Q.point_at(a) - p).transpose();
      if (keep_nn) s.free_hint[slot] = a;
    }
  });
  std::size_t queries = 0;
  for (std::size_t c = 0; c < plan.clusters.size(); ++c)
    if (!s.reused[c]) queries += plan.clusters.cluster_size(c);
  return queries;
}

/// What a runoff vote reads beside its clouds: the clusters and per-cluster parameters of
/// `plan` with their `policy`, the worker `threads`, the query order `spatial` (rows of P in a
/// spatially coherent order, see visit_order(); empty = index order), the stage-1 `hints` (per
/// row of P, indices into Q near P_i + G_i, kNoHint = none; empty = none) and the `rule`
/// (Options::selection, rigid_model and the se2 settings; the defaults are the paper's). The
/// results depend on neither `threads`, `spatial` nor `hints`.
template <class Policy>
struct RunoffSetup {
  const VotePlan& plan;
  const Policy& policy;
  int threads;
  const std::vector<std::uint32_t>& spatial;
  const std::vector<std::uint32_t>& hints;
  const Options& rule;
};

/// Where a runoff vote writes: the rows of `rigid` and `free` (#P by 3), the stage times added
/// to `timings`, and the buffers `storage` (reused from earlier calls).
template <class Scalar>
struct RunoffOutput {
  Points<Scalar>& rigid;
  Points<Scalar>& free;
  Timings& timings;
  RunoffStorage<Scalar>& storage;
};

/// Runoff vote of `P` guided by `G` against the tree `Q` (the paper's Fig. 2, one direction):
/// guided stage-1 vote, candidates by NMS and top-k, stage-2 vote of every point under every
/// candidate, the rigid flow T per cluster, the free-form flow NN(P + T) - P, and with
/// RigidModel::se2 the yaw fit.
///
/// Every per-point array is kept in visiting order ("slots": cluster c owns the slots
/// [offsets[c], offsets[c + 1])), the points are copied into that order once, and answers are
/// tree positions, so the passes read memory in order; every NN query is seeded with a nearby
/// earlier answer.
template <class Scalar, class CloudP, class CloudG, class Policy>
void runoff(const CloudP& P, const KdTree<Scalar>& Q, const CloudG& G,
            const RunoffSetup<Policy>& setup, const RunoffOutput<Scalar>& out) {
  const VotePlan& plan = setup.plan;
  const Policy& policy = setup.policy;
  const Options& rule = setup.rule;
  const std::vector<std::uint32_t>& spatial = setup.spatial;
  const std::vector<std::uint32_t>& hints = setup.hints;
  Points<Scalar>& rigid = out.rigid;
  Points<Scalar>& free = out.free;
  Timings& t = out.timings;
  RunoffStorage<Scalar>& s = out.storage;
  const int threads = setup.threads;
  const std::size_t n_slots = plan.clusters.order.size();
  const int nt = resolve_threads(threads);
  require(hints.empty() || hints.size() == n_slots, "hints", "has ", hints.size(),
          " entries for a cloud of ", n_slots, " points");
  const bool consistency = rule.selection == Selection::consistency;
  const bool se2 = rule.rigid_model == RigidModel::se2;

  {
    const StageTimer timer(t.stage1);
    guided_stage(P, Q, G, plan, nt, spatial, hints, s);
  }
  const Candidates cand = [&] {
    const StageTimer timer(t.vote1);
    return select_candidates(plan, s.keys1, policy, nt);
  }();
  {
    const StageTimer timer(t.stage2);
    const CandidateVotes votes2 = candidate_queries(Q, plan, cand, nt, s);
    rigid_vote(Q, plan, cand, votes2, policy, consistency, se2, nt, rigid, free, s);
  }
  t.nn_queries += n_slots + s.block.back();
  {
    const StageTimer timer(t.free);
    t.nn_queries += free_form(Q, plan, se2, nt, rigid, free, s);
  }
  if (se2) {
    const StageTimer timer(t.se2);
    fit_se2(Q, plan, rule, nt, s.ps, s.row_of, s.free_hint, s.rigid_key, rigid, free, s.se2, t);
  }
}

}  // namespace detail
}  // namespace rvloss
