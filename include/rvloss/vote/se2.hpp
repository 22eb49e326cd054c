#pragma once
/// \file vote/se2.hpp
/// RigidModel::se2 (docs/semantics.md "Rigid model"): a cluster's yaw about its centroid with
/// its translation, fitted after the translation runoff vote.

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/options.hpp"
#include "rvloss/result.hpp"
#include "rvloss/util/parallel.hpp"
#include "rvloss/vote/grf.hpp"
#include "rvloss/vote/keys.hpp"
#include "rvloss/vote/votes.hpp"

namespace rvloss {
namespace detail {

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

}  // namespace detail
}  // namespace rvloss
