#pragma once
/// \file runoff.hpp
/// The two-stage runoff vote and the free-form flow (SEMANTICS.md "Runoff vote").
/// Stage 2: every point of a cluster votes once per stage-1 candidate t with the quantized
/// NN(P_i + t, Q) - P_i; the cluster's rigid flow T is the top bin of those votes. The
/// free-form flow is FF_i = NN(P_i + T_i, Q) - P_i.

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <limits>
#include <memory>
#include <utility>
#include <vector>

#include "rvloss/grf.hpp"
#include "rvloss/kdtree.hpp"
#include "rvloss/options.hpp"
#include "rvloss/parallel.hpp"
#include "rvloss/points.hpp"
#include "rvloss/votes.hpp"

namespace rvloss {
namespace detail {

/// Checks the options shared by compute() and refine().
inline void check_options(const Options& opt) {
  require(std::isfinite(opt.voting_step) && opt.voting_step > 0, "voting_step",
          "must be finite and > 0, got ", opt.voting_step);
  require(opt.k >= 1, "k", "must be >= 1, got ", opt.k);
  require(std::isfinite(opt.rigid_weight) && opt.rigid_weight >= 0, "rigid_weight",
          "must be finite and >= 0, got ", opt.rigid_weight);
  require(std::isfinite(opt.free_weight) && opt.free_weight >= 0, "free_weight",
          "must be finite and >= 0, got ", opt.free_weight);
  require(opt.num_threads >= 0, "num_threads", "must be >= 0, got ", opt.num_threads);
}

/// Checks the source side of a runoff vote: `P` non-empty and finite, `F` and `labels` of
/// matching length, both within coordinate_limit(). Returns the largest |coordinate| of `P`
/// and of `F`.
template <class CloudP, class CloudF>
std::pair<double, double> check_source(const CloudP& P, const char* p_name, const CloudF& F,
                                       const char* f_name,
                                       const Eigen::Ref<const Eigen::VectorXi>& labels,
                                       const char* c_name) {
  using Scalar = traits::scalar_t<CloudP>;
  require(traits::size(P) > 0, p_name, "is empty");
  const double p = check_cloud(P, p_name);
  check_magnitude<Scalar>(p, p_name);
  const double f = check_cloud(F, f_name, traits::size(P), p_name);
  check_magnitude<Scalar>(f, f_name);
  require(labels.size() == traits::size(P), c_name, "has ", labels.size(), " entries but ", p_name,
          " has ", traits::size(P), " rows");
  return {p, f};
}

/// Checks the inputs refine() takes: the options, `P0` with `F0` and `c0`, and `P1`. Returns
/// the clouds' magnitude: the largest |coordinate| of P0 and P1 plus that of F0 (make_plan
/// checks each step against the scalar type's spacing there).
template <class CloudP0, class CloudF0, class CloudP1>
double check_inputs(const Options& opt, const CloudP0& P0, const CloudF0& F0,
                    const Eigen::Ref<const Eigen::VectorXi>& c0, const CloudP1& P1) {
  check_options(opt);
  const auto [p0, f0] = check_source(P0, "P0", F0, "F0", c0, "c0");
  require(traits::size(P1) > 0, "P1", "is empty");
  const double p1 = check_cloud(P1, "P1");
  check_magnitude<traits::scalar_t<CloudP1>>(p1, "P1");
  return std::max(p0, p1) + f0;
}

/// Checks the inputs compute() takes: those of refine(), `c1` matching `P1`, and weights small
/// enough that the loss cannot overflow. Returns the clouds' magnitude.
template <class CloudP0, class CloudF0, class CloudP1>
double check_inputs(const Options& opt, const CloudP0& P0, const CloudF0& F0,
                    const Eigen::Ref<const Eigen::VectorXi>& c0, const CloudP1& P1,
                    const Eigen::Ref<const Eigen::VectorXi>& c1) {
  using Scalar = traits::scalar_t<CloudP0>;
  const double magnitude = check_inputs(opt, P0, F0, c0, P1);
  require(c1.size() == traits::size(P1), "c1", "has ", c1.size(), " entries but P1 has ",
          traits::size(P1), " rows");
  // Each point's term is at most (w_r + w_f) * 7 * magnitude, a gradient row (both directions)
  // 4 (w_r + w_f); the loss is summed in double and returned in Scalar.
  const double term = (opt.rigid_weight + opt.free_weight) * std::max(8 * magnitude, 4.0);
  const auto rows = static_cast<double>(std::max(traits::size(P0), traits::size(P1)));
  require(term <= static_cast<double>(std::numeric_limits<Scalar>::max()) &&
              term * rows <= std::numeric_limits<double>::max(),
          opt.rigid_weight >= opt.free_weight ? "rigid_weight" : "free_weight",
          "too large: with coordinates and flows up to ", magnitude, " m the loss would overflow ",
          scalar_name<Scalar>(),
          " (rigid_weight + free_weight = ", opt.rigid_weight + opt.free_weight, ")");
  return magnitude;
}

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

/// An array of `T` that keeps its storage across calls and leaves new elements uninitialised.
template <class T>
class Scratch {
 public:
  /// Storage for `n` elements (contents unspecified).
  T* get(std::size_t n) {
    if (n > size_) {
      data_.reset(new T[n]);
      size_ = n;
    }
    return data_.get();
  }

 private:
  std::unique_ptr<T[]> data_;
  std::size_t size_ = 0;
};

/// One object of any default-constructible type, kept across calls (for the policy's vote
/// containers, whose type the storage does not know in advance).
class AnySlot {
 public:
  template <class T>
  T& get() {
    static const char tag = 0;
    if (tag_ != &tag) {
      object_ = Holder(new T(), [](void* p) { delete static_cast<T*>(p); });
      tag_ = &tag;
    }
    return *static_cast<T*>(object_.get());
  }

 private:
  using Holder = std::unique_ptr<void, void (*)(void*)>;
  Holder object_{nullptr, [](void*) {}};
  const void* tag_ = nullptr;
};

/// Storage of a runoff vote, reusable by the next one (Workspace keeps one across calls).
template <class Scalar>
struct RunoffStorage {
  std::vector<std::uint32_t> row_of, pos_of, cursor, nn1, cand_order, free_hint;
  std::vector<Key> keys1, rigid_key;
  std::vector<Eigen::Matrix<Scalar, 3, 1>> ps;
  std::vector<std::size_t> block;
  std::vector<std::uint8_t> reused;
  Scratch<Key> keys2;
  Scratch<std::uint32_t> answers;
  AnySlot votes;  ///< std::vector<Policy::votes_type>, one per thread
};

/// Runoff vote of `P` guided by `G` against the tree `Q`, with the clusters and parameters of
/// `plan`. Writes rows of `rigid` and `free` (#P by 3) and adds stage times to `t`. Points are
/// visited cluster by cluster in the order of `spatial` (see visit_order()); `hints` (per row of
/// P, indices into Q near P_i + G_i, kNoHint = none; empty = none) seed stage 1, and `s` holds
/// the buffers (reused from earlier calls). The results depend on none of them.
///
/// Every per-point array is kept in visiting order ("slots": cluster c owns the slots
/// [offsets[c], offsets[c + 1])), the points are copied into that order once, and answers are
/// tree positions, so the passes read memory in order. Each NN query is seeded with a nearby
/// answer: the previous point's in stage 1 (or the hint, if closer), the closest of the point's
/// previous candidate's, its stage-1 answer and the previous point's answer for the same
/// candidate in stage 2, the closest stage-2 answer for the free form.
template <class Scalar, class CloudP, class CloudG, class Policy>
void runoff(const CloudP& P, const KdTree<Scalar>& Q, const CloudG& G, const VotePlan& plan,
            const Policy& policy, int threads, Points<Scalar>& rigid, Points<Scalar>& free,
            Timings& t, const std::vector<std::uint32_t>& spatial,
            const std::vector<std::uint32_t>& hints, RunoffStorage<Scalar>& s) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  using Votes = typename Policy::votes_type;
  const ClusterIndex& ci = plan.clusters;
  const std::size_t nc = ci.size(), n_slots = ci.order.size();
  const int nt = resolve_threads(threads);
  require(hints.empty() || hints.size() == n_slots, "hints", "has ", hints.size(),
          " entries for a cloud of ", n_slots, " points");

  // Stage 1: guided queries in slot order; the points are copied into that order once.
  auto t0 = std::chrono::steady_clock::now();
  std::vector<std::uint32_t>& row_of = s.row_of;  // slot -> row of P
  visit_order(plan, spatial, row_of, s.pos_of, s.cursor);
  for (std::uint32_t& r : row_of) r = ci.order[r];
  std::vector<std::uint32_t>& nn1 = s.nn1;
  guided_motions(P, Q, G, plan, nt, row_of, nn1, s.keys1, hints.empty() ? nullptr : hints.data());
  std::vector<Vec3>& ps = s.ps;
  ps.resize(n_slots);
  for (std::size_t slot = 0; slot < n_slots; ++slot)
    ps[slot] = traits::point(P, static_cast<Eigen::Index>(row_of[slot]));
  t.stage1 += seconds_since(t0);

  // Slots hold the same clusters as positions, so the histograms see the same votes.
  t0 = std::chrono::steady_clock::now();
  const Candidates cand = select_candidates(plan, s.keys1, policy, nt);
  t.vote1 += seconds_since(t0);

  // Stage 2 queries, point by point over all clusters (chunks of about 2048 queries), so that
  // large clusters spread over threads. Cluster c owns votes [block[c], block[c + 1]); vote idx *
  // k_c + j of its block is its slot idx shifted by candidate j.
  t0 = std::chrono::steady_clock::now();
  std::vector<std::size_t>& block = s.block;
  block.assign(nc + 1, 0);
  for (std::size_t c = 0; c < nc; ++c)
    block[c + 1] =
        block[c] + std::size_t{ci.cluster_size(c)} * (cand.offsets[c + 1] - cand.offsets[c]);
  require(block[nc] <= plan.max_votes, "k", "the stage-2 vote needs ", block[nc],
          " votes (cluster sizes times their candidates), more than max_votes = ", plan.max_votes,
          " (about 12 bytes and one NN search each); lower k or raise Options::max_votes");
  // Every entry is written below, so the buffers are left uninitialised.
  Key* const keys2 = s.keys2.get(block[nc]);
  std::uint32_t* const answers = s.answers.get(block[nc]);
  // Each point visits its cluster's candidates in key order, so consecutive shifts are close
  // and each answer is a good seed for the next query.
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
      const Vec3 p = ps[slot];
      const std::uint32_t guided = nn1[slot];
      const double bin = plan.params[c].step;
      std::uint32_t previous = guided;
      for (std::uint32_t step = 0; step < kc; ++step) {
        const std::uint32_t j = visit[o + step];
        const Vec3 q = p + cand.flow(plan, c, j).template cast<Scalar>();
        // Seeds: this point's previous candidate's answer (or its stage-1 answer), its stage-1
        // answer and the previous point's answer for this candidate, whichever is closest.
        std::uint32_t hint = previous;
        Scalar hint_d = Q.squared_distance_at(q.data(), hint);
        const auto consider = [&](std::uint32_t other) {
          const Scalar d = Q.squared_distance_at(q.data(), other);
          if (d < hint_d) hint = other, hint_d = d;
        };
        if (step > 0) consider(guided);
        if (prev_same) consider(answers[row - kc + j]);
        previous = Q.nearest_position(q, hint);
        answers[row + j] = previous;
        keys2[row + j] = motion_key(Q.point_at(previous), p, bin);
      }
    }
  });

  // Stage 2 votes: the rigid flow T of a cluster is its top bin. When T is one of the
  // candidates, that candidate's answers are the free-form NNs; otherwise the closest answer
  // seeds the free-form query.
  std::vector<Key>& rigid_key = s.rigid_key;
  rigid_key.resize(nc);
  std::vector<std::uint32_t>& free_hint = s.free_hint;
  free_hint.resize(n_slots);
  std::vector<std::uint8_t>& reused = s.reused;
  reused.resize(nc);
  rigid.resize(static_cast<Eigen::Index>(n_slots), 3);
  free.resize(static_cast<Eigen::Index>(n_slots), 3);
  std::vector<Votes>& votes = s.votes.template get<std::vector<Votes>>();
  if (votes.size() < static_cast<std::size_t>(nt)) votes.resize(static_cast<std::size_t>(nt));
  parallel_for(nc, nt, 16, [&](std::size_t b, std::size_t e, int tid) {
    Votes& v = votes[static_cast<std::size_t>(tid)];
    for (std::size_t c = b; c < e; ++c) {
      v.clear();
      for (std::size_t f = block[c]; f < block[c + 1]; ++f) v.add(keys2[f]);
      v.finalize();
      const Key key = top_bin(v).key;
      rigid_key[c] = key;
      const double step = plan.params[c].step;
      const Vec3 T(Scalar(key_x(key) * step), Scalar(key_y(key) * step), Scalar(0));
      const std::size_t n = ci.cluster_size(c), kc = cand.offsets[c + 1] - cand.offsets[c];
      std::size_t same = kc;
      for (std::size_t j = 0; j < kc; ++j)
        if (cand.bins[cand.offsets[c] + j].key == key) same = j;
      reused[c] = same < kc;
      for (std::size_t idx = 0; idx < n; ++idx) {
        const std::size_t slot = ci.offsets[c] + idx, row = block[c] + idx * kc;
        const Vec3& p = ps[slot];
        if (reused[c]) {
          const auto i = static_cast<Eigen::Index>(row_of[slot]);
          rigid.row(i) = T.transpose();
          free.row(i) = (Q.point_at(answers[row + same]) - p).transpose();
          continue;
        }
        const Vec3 q = p + T;
        std::uint32_t best = nn1[slot];
        Scalar best_d = Q.squared_distance_at(q.data(), best);
        for (std::size_t j = 0; j < kc; ++j) {
          const Scalar d = Q.squared_distance_at(q.data(), answers[row + j]);
          if (d < best_d) best_d = d, best = answers[row + j];
        }
        free_hint[slot] = best;
      }
    }
  });
  t.stage2 += seconds_since(t0);
  t.nn_queries += n_slots + block[nc];
  for (std::size_t c = 0; c < nc; ++c)
    if (!reused[c]) t.nn_queries += ci.cluster_size(c);

  t0 = std::chrono::steady_clock::now();
  parallel_for(n_slots, nt, 1024, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t slot = b; slot < e; ++slot) {
      const std::uint32_t c = plan.cluster_of[slot];
      if (reused[c]) continue;
      const double step = plan.params[c].step;
      const Vec3 T(Scalar(key_x(rigid_key[c]) * step), Scalar(key_y(rigid_key[c]) * step),
                   Scalar(0));
      const Vec3& p = ps[slot];
      const std::uint32_t a = Q.nearest_position(Vec3(p + T), free_hint[slot]);
      const auto i = static_cast<Eigen::Index>(row_of[slot]);
      rigid.row(i) = T.transpose();
      free.row(i) = (Q.point_at(a) - p).transpose();
    }
  });
  t.free += seconds_since(t0);
}

}  // namespace detail
}  // namespace rvloss
