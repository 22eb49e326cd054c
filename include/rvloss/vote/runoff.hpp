#pragma once
/// \file vote/runoff.hpp
/// The two-stage runoff vote and the free-form flow (docs/semantics.md "Runoff vote").
/// Stage 2: every point of a cluster votes once per stage-1 candidate t with the quantized
/// NN(P_i + t, Q) - P_i; the cluster's rigid flow T is the top bin of those votes. The
/// free-form flow is FF_i = NN(P_i + T_i, Q) - P_i. Options::selection and Options::rigid_model
/// change how T is chosen (docs/semantics.md "Beyond the paper").

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <memory>
#include <utility>
#include <vector>

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/options.hpp"
#include "rvloss/points/checks.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/result.hpp"
#include "rvloss/util/parallel.hpp"
#include "rvloss/vote/grf.hpp"
#include "rvloss/vote/votes.hpp"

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
  require(opt.selection == Selection::votes || opt.selection == Selection::consistency, "selection",
          "must be Selection::votes or Selection::consistency, got ",
          static_cast<int>(opt.selection));
  require(opt.rigid_model == RigidModel::translation || opt.rigid_model == RigidModel::se2,
          "rigid_model", "must be RigidModel::translation or RigidModel::se2, got ",
          static_cast<int>(opt.rigid_model));
  require(std::isfinite(opt.yaw_step) && opt.yaw_step > 0 && opt.yaw_step <= 3.141592653589793,
          "yaw_step", "must be finite and in (0, pi], got ", opt.yaw_step);
  require(std::isfinite(opt.se2_gate) && opt.se2_gate > 0, "se2_gate",
          "must be finite and > 0, got ", opt.se2_gate);
  require(opt.se2_iterations >= 1, "se2_iterations", "must be >= 1, got ", opt.se2_iterations);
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

/// A cluster's pose under RigidModel::se2: yaw `m * yaw_step` (rad) about its centroid and
/// translation `(jx, jy) * step` (m); m, jx, jy are integers held in doubles.
struct Se2Pose {
  double m = 0, jx = 0, jy = 0;
  bool operator==(const Se2Pose& o) const { return m == o.m && jx == o.jx && jy == o.jy; }
};

/// The rigid flow of a pose at a point `a = xy(p) - centroid` (m):
/// `t + (R(theta) - I) a`, so that theta = 0 gives `t` exactly.
struct Se2Flow {
  double tx, ty, cm1, sn;  ///< translation (m), cos(theta) - 1, sin(theta)
  Se2Flow(const Se2Pose& pose, double step, double yaw_step)
      : tx(pose.jx * step),
        ty(pose.jy * step),
        cm1(std::cos(pose.m * yaw_step) - 1.0),
        sn(std::sin(pose.m * yaw_step)) {}
  double x(double ax, double ay) const { return tx + (cm1 * ax - sn * ay); }
  double y(double ax, double ay) const { return ty + (sn * ax + cm1 * ay); }
};

/// Per-cluster and per-point state of the se2 fits, kept across calls.
struct Se2Storage {
  std::vector<std::uint32_t> slot_of, support;
  std::vector<Se2Pose> pose;
  std::vector<Eigen::Vector2d> centroid;
  std::vector<std::uint8_t> state;
};

/// RigidModel::se2 (docs/semantics.md "Rigid model") on the result of a translation runoff:
/// `rigid_key[c]` is cluster c's translation, `corr[slot]` the tree position of
/// NN(P_slot + T_c, Q) (overwritten). Rows of `rigid` and `free` change only for the clusters
/// whose fitted pose has a yaw and more support than the translation.
template <class Scalar>
void fit_se2(const KdTree<Scalar>& Q, const VotePlan& plan, const Options& opt, int nt,
             const std::vector<Eigen::Matrix<Scalar, 3, 1>>& ps,
             const std::vector<std::uint32_t>& row_of, std::vector<TreePos>& corr,
             const std::vector<Key>& rigid_key, Points<Scalar>& rigid, Points<Scalar>& free,
             Se2Storage& s, Timings& t) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  enum : std::uint8_t { kTranslation, kActive, kFitted };
  const ClusterIndex& ci = plan.clusters;
  const std::size_t nc = ci.size(), n_slots = ci.order.size();
  const double yaw_step = opt.yaw_step, gate2 = opt.se2_gate * opt.se2_gate;
  s.slot_of.resize(n_slots);
  for (std::uint32_t slot = 0; slot < n_slots; ++slot) s.slot_of[row_of[slot]] = slot;
  s.pose.resize(nc);
  s.centroid.resize(nc);
  s.support.resize(nc);
  s.state.assign(nc, kTranslation);
  const auto point_xy = [&](std::uint32_t slot) {
    return Eigen::Vector2d(double(ps[slot].x()), double(ps[slot].y()));
  };
  const auto target_xy = [&](std::uint32_t slot) {
    const Vec3 q = Q.point_at(corr[slot]);
    return Eigen::Vector2d(double(q.x()), double(q.y()));
  };
  // One fit update of cluster c from the correspondences at its pose: the inliers (residual
  // against the pose's flow within the gate), their 2-D Procrustes yaw about their mean,
  // quantized, and the translation that yaw implies, quantized. False with < 3 inliers.
  const auto update = [&](std::size_t c, Se2Pose& next) {
    const double step = plan.params[c].step;
    const Se2Flow f(s.pose[c], step, yaw_step);
    const Eigen::Vector2d cen = s.centroid[c];
    const auto inlier = [&](std::uint32_t slot, Eigen::Vector2d& a, Eigen::Vector2d& b) {
      const Eigen::Vector2d p = point_xy(slot), q = target_xy(slot);
      a = p - cen;
      b = q - cen;
      const double rx = (q.x() - p.x()) - f.x(a.x(), a.y());
      const double ry = (q.y() - p.y()) - f.y(a.x(), a.y());
      return rx * rx + ry * ry <= gate2;
    };
    std::size_t n_in = 0;
    Eigen::Vector2d sa = Eigen::Vector2d::Zero(), sb = Eigen::Vector2d::Zero(), a, b;
    for (std::uint32_t pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos)
      if (inlier(s.slot_of[ci.order[pos]], a, b)) ++n_in, sa += a, sb += b;
    if (n_in < 3) return false;
    const Eigen::Vector2d abar = sa / double(n_in), bbar = sb / double(n_in);
    double dot = 0, cross = 0;
    for (std::uint32_t pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos)
      if (inlier(s.slot_of[ci.order[pos]], a, b)) {
        const Eigen::Vector2d u = a - abar, v = b - bbar;
        dot += u.x() * v.x() + u.y() * v.y();
        cross += u.x() * v.y() - u.y() * v.x();
      }
    const double theta = dot == 0 && cross == 0 ? 0.0 : std::atan2(cross, dot);
    next.m = std::floor(theta / yaw_step + 0.5);
    const double cs = std::cos(next.m * yaw_step), sn = std::sin(next.m * yaw_step);
    next.jx = std::floor((bbar.x() - (cs * abar.x() - sn * abar.y())) / step + 0.5);
    next.jy = std::floor((bbar.y() - (sn * abar.x() + cs * abar.y())) / step + 0.5);
    return true;
  };
  // Correspondences at the poses of the active clusters.
  const auto correspond = [&]() {
    std::atomic<std::size_t> queries{0};
    parallel_for(n_slots, nt, 1024, [&](std::size_t b, std::size_t e, int) {
      std::size_t made = 0;
      for (std::size_t slot = b; slot < e; ++slot) {
        const std::uint32_t c = plan.cluster_of[slot];
        if (s.state[c] != kActive) continue;
        const Se2Flow f(s.pose[c], plan.params[c].step, yaw_step);
        const Eigen::Vector2d a = point_xy(static_cast<std::uint32_t>(slot)) - s.centroid[c];
        const Vec3 q =
            ps[slot] + Vec3(Scalar(f.x(a.x(), a.y())), Scalar(f.y(a.x(), a.y())), Scalar(0));
        corr[slot] = Q.nearest_position(q, corr[slot]);
        ++made;
      }
      queries += made;
    });
    t.nn_queries += queries;
  };

  // First update, from the translation's correspondences.
  parallel_for(nc, nt, 16, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t c = b; c < e; ++c) {
      if (ci.cluster_size(c) < 3) continue;
      Eigen::Vector2d sum = Eigen::Vector2d::Zero();
      for (std::uint32_t pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos)
        sum += point_xy(s.slot_of[ci.order[pos]]);
      s.centroid[c] = sum / double(ci.cluster_size(c));
      const Key key = rigid_key[c];
      s.pose[c] = {0.0, double(key_x(key)), double(key_y(key))};
      std::uint32_t support = 0;
      for (std::uint32_t slot = ci.offsets[c]; slot < ci.offsets[c + 1]; ++slot) {
        const Key m = motion_key(Q.point_at(corr[slot]), ps[slot], plan.params[c].step);
        const std::int64_t dx = std::int64_t{key_x(m)} - key_x(key);
        const std::int64_t dy = std::int64_t{key_y(m)} - key_y(key);
        support += dx >= -1 && dx <= 1 && dy >= -1 && dy <= 1;
      }
      s.support[c] = support;
      Se2Pose next;
      if (!update(c, next) || next.m == 0) continue;
      s.pose[c] = next;
      s.state[c] = kActive;
    }
  });
  // Further updates until the pose repeats, at most se2_iterations in all.
  const auto any_active = [&]() {
    return std::find(s.state.begin(), s.state.end(), std::uint8_t{kActive}) != s.state.end();
  };
  for (int round = 1; round < opt.se2_iterations && any_active(); ++round) {
    correspond();
    parallel_for(nc, nt, 16, [&](std::size_t b, std::size_t e, int) {
      for (std::size_t c = b; c < e; ++c) {
        if (s.state[c] != kActive) continue;
        Se2Pose next;
        if (!update(c, next) || next == s.pose[c]) {
          s.state[c] = kFitted;
          continue;
        }
        s.pose[c] = next;
      }
    });
  }
  if (any_active()) correspond();

  // The fitted pose replaces the translation when it has a yaw and more points within the 3 x 3
  // bins around their own flow than the translation has around its bin.
  parallel_for(nc, nt, 16, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t c = b; c < e; ++c) {
      if (s.state[c] == kTranslation || s.pose[c].m == 0) continue;
      const double step = plan.params[c].step;
      const Se2Flow f(s.pose[c], step, yaw_step);
      std::uint32_t support = 0;
      for (std::uint32_t slot = ci.offsets[c]; slot < ci.offsets[c + 1]; ++slot) {
        const Eigen::Vector2d a = point_xy(slot) - s.centroid[c];
        const Key m = motion_key(Q.point_at(corr[slot]), ps[slot], step);
        const double dx = double(key_x(m)) - std::floor(f.x(a.x(), a.y()) / step + 0.5);
        const double dy = double(key_y(m)) - std::floor(f.y(a.x(), a.y()) / step + 0.5);
        support += dx >= -1 && dx <= 1 && dy >= -1 && dy <= 1;
      }
      if (support <= s.support[c]) continue;
      for (std::uint32_t slot = ci.offsets[c]; slot < ci.offsets[c + 1]; ++slot) {
        const Eigen::Vector2d a = point_xy(slot) - s.centroid[c];
        const auto i = static_cast<Eigen::Index>(row_of[slot]);
        rigid.row(i) =
            Vec3(Scalar(f.x(a.x(), a.y())), Scalar(f.y(a.x(), a.y())), Scalar(0)).transpose();
        free.row(i) = (Q.point_at(corr[slot]) - ps[slot]).transpose();
      }
    }
  });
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

/// Runoff vote of `P` guided by `G` against the tree `Q`, with the clusters and parameters of
/// `plan` (the paper's Fig. 2, one direction): guided stage-1 vote, candidates by NMS and
/// top-k, stage-2 vote of every point under every candidate, the rigid flow T per cluster, the
/// free-form flow NN(P + T) - P, and with RigidModel::se2 the yaw fit. Writes rows of `rigid`
/// and `free` (#P by 3) and adds stage times to `t`. Points are visited cluster by cluster in the
/// order of `spatial` (see visit_order()); `hints` (per row of P, indices into Q near P_i + G_i,
/// kNoHint = none; empty = none) seed stage 1, and `s` holds the buffers (reused from earlier
/// calls). The results depend on none of them.
///
/// Every per-point array is kept in visiting order ("slots": cluster c owns the slots
/// [offsets[c], offsets[c + 1])), the points are copied into that order once, and answers are
/// tree positions, so the passes read memory in order; every NN query is seeded with a nearby
/// earlier answer. `rule` gives the selection and the rigid model (Options::selection,
/// rigid_model and the se2 settings; the defaults are the paper's).
template <class Scalar, class CloudP, class CloudG, class Policy>
void runoff(const CloudP& P, const KdTree<Scalar>& Q, const CloudG& G, const VotePlan& plan,
            const Policy& policy, int threads, Points<Scalar>& rigid, Points<Scalar>& free,
            Timings& t, const std::vector<std::uint32_t>& spatial,
            const std::vector<std::uint32_t>& hints, RunoffStorage<Scalar>& s,
            const Options& rule = Options{}) {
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
