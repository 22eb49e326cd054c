#pragma once
// Brute-force, obviously-correct implementation of SEMANTICS.md for tests: O(n^2) nearest
// neighbours, std::map histograms, no policies, no threads. Ties in NN go to the smallest index.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <map>
#include <utility>
#include <vector>

namespace oracle {

using Mat = Eigen::MatrixX3d;
using BinIx = std::pair<long long, long long>;

inline Eigen::Index nn(const Mat& Q, const Eigen::Vector3d& q) {
  Eigen::Index best = 0;
  double bd = INFINITY;
  for (Eigen::Index j = 0; j < Q.rows(); ++j) {
    double d = 0;
    for (int a = 0; a < 3; ++a) d += (q[a] - Q(j, a)) * (q[a] - Q(j, a));
    if (d < bd) bd = d, best = j;
  }
  return best;
}

inline BinIx bin(const Eigen::Vector3d& m, double step) {
  return {static_cast<long long>(std::floor(m.x() / step + 0.5)),
          static_cast<long long>(std::floor(m.y() / step + 0.5))};
}

inline Eigen::Vector3d flow(const BinIx& b, double step) {
  return {static_cast<double>(b.first) * step, static_cast<double>(b.second) * step, 0.0};
}

/// Clusters as lists of point indices: labels >= 0 by label, then one singleton per label < 0.
inline std::vector<std::vector<Eigen::Index>> clusters(const Eigen::VectorXi& c) {
  std::map<int, std::vector<Eigen::Index>> by_label;
  std::vector<std::vector<Eigen::Index>> out;
  for (Eigen::Index i = 0; i < c.size(); ++i)
    if (c[i] >= 0) by_label[c[i]].push_back(i);
  for (auto& kv : by_label) out.push_back(kv.second);
  for (Eigen::Index i = 0; i < c.size(); ++i)
    if (c[i] < 0) out.push_back({i});
  return out;
}

struct Ranked {
  BinIx key;
  int count;
};
inline bool better(const Ranked& a, const Ranked& b) {
  return a.count != b.count ? a.count > b.count : a.key < b.key;
}

/// Stage-1 candidates of one cluster: NMS over 3 x 3 then top-k.
inline std::vector<BinIx> grf_cluster(const std::map<BinIx, int>& votes, int k) {
  std::vector<Ranked> survivors;
  for (const auto& kv : votes) {
    bool keep = true;
    for (long long dx = -1; dx <= 1; ++dx)
      for (long long dy = -1; dy <= 1; ++dy) {
        if (!dx && !dy) continue;
        const BinIx n{kv.first.first + dx, kv.first.second + dy};
        const auto it = votes.find(n);
        const int cn = it == votes.end() ? 0 : it->second;
        if (cn > kv.second || (cn == kv.second && n < kv.first)) keep = false;
      }
    if (keep) survivors.push_back({kv.first, kv.second});
  }
  std::sort(survivors.begin(), survivors.end(), better);
  std::vector<BinIx> out;
  for (std::size_t i = 0; i < survivors.size() && static_cast<int>(i) < k; ++i)
    out.push_back(survivors[i].key);
  return out;
}

struct Runoff {
  Mat rigid, free;
  std::vector<std::vector<BinIx>> candidates;  // per cluster, in clusters() order
  std::vector<BinIx> translation;              // per cluster: the selected translation's bin
  std::vector<long long> yaw;  // per cluster: m of the se2 yaw m * yaw_step, 0 if none
};

/// Selection and rigid model (docs/semantics.md "Beyond the paper"); the defaults are the paper's.
struct Rule {
  bool consistency = false;  // Selection::consistency instead of votes
  bool se2 = false;          // RigidModel::se2 instead of translation
  double yaw_step = 0.005, gate = 0.5;
  int iterations = 10;
};

inline bool within_block(const BinIx& b, const BinIx& t) {
  return std::llabs(b.first - t.first) <= 1 && std::llabs(b.second - t.second) <= 1;
}

/// RigidModel::se2 of one cluster, written from the rule in docs/semantics.md: returns the yaw
/// index m (0 = the translation stays) and, when m != 0, the rigid and free-form rows.
inline long long se2_cluster(const Mat& P, const Mat& Q, const std::vector<Eigen::Index>& members,
                             const BinIx& t0, double step, const Rule& rule, Mat& rigid,
                             Mat& free) {
  const auto n = members.size();
  if (n < 3) return 0;
  double cx = 0, cy = 0;
  for (auto i : members) cx += P(i, 0), cy += P(i, 1);
  cx /= static_cast<double>(n);
  cy /= static_cast<double>(n);
  struct Pose {
    double m, jx, jy;
  };
  const auto flow = [&](const Pose& pose, Eigen::Index i, double& fx, double& fy) {
    const double th = pose.m * rule.yaw_step, cm1 = std::cos(th) - 1.0, sn = std::sin(th);
    const double ax = P(i, 0) - cx, ay = P(i, 1) - cy;
    fx = pose.jx * step + (cm1 * ax - sn * ay);
    fy = pose.jy * step + (sn * ax + cm1 * ay);
  };
  const auto correspond = [&](const Pose& pose) {
    std::vector<Eigen::Index> q;
    for (auto i : members) {
      double fx, fy;
      flow(pose, i, fx, fy);
      q.push_back(nn(Q, Eigen::Vector3d(P(i, 0) + fx, P(i, 1) + fy, P(i, 2) + 0.0)));
    }
    return q;
  };
  // One update: false with fewer than 3 inliers.
  const auto update = [&](const Pose& pose, const std::vector<Eigen::Index>& q, Pose& next) {
    std::vector<std::size_t> in;
    for (std::size_t u = 0; u < n; ++u) {
      const Eigen::Index i = members[u], j = q[u];
      double fx, fy;
      flow(pose, i, fx, fy);
      const double rx = (Q(j, 0) - P(i, 0)) - fx, ry = (Q(j, 1) - P(i, 1)) - fy;
      if (rx * rx + ry * ry <= rule.gate * rule.gate) in.push_back(u);
    }
    if (in.size() < 3) return false;
    double sax = 0, say = 0, sbx = 0, sby = 0;
    for (auto u : in) {
      sax += P(members[u], 0) - cx, say += P(members[u], 1) - cy;
      sbx += Q(q[u], 0) - cx, sby += Q(q[u], 1) - cy;
    }
    const double m = static_cast<double>(in.size());
    const double abx = sax / m, aby = say / m, bbx = sbx / m, bby = sby / m;
    double dot = 0, cross = 0;
    for (auto u : in) {
      const double ux = (P(members[u], 0) - cx) - abx, uy = (P(members[u], 1) - cy) - aby;
      const double vx = (Q(q[u], 0) - cx) - bbx, vy = (Q(q[u], 1) - cy) - bby;
      dot += ux * vx + uy * vy;
      cross += ux * vy - uy * vx;
    }
    const double theta = dot == 0 && cross == 0 ? 0.0 : std::atan2(cross, dot);
    next.m = std::floor(theta / rule.yaw_step + 0.5);
    const double cs = std::cos(next.m * rule.yaw_step), sn = std::sin(next.m * rule.yaw_step);
    next.jx = std::floor((bbx - (cs * abx - sn * aby)) / step + 0.5);
    next.jy = std::floor((bby - (sn * abx + cs * aby)) / step + 0.5);
    return true;
  };
  Pose pose{0, static_cast<double>(t0.first), static_cast<double>(t0.second)};
  std::vector<Eigen::Index> q = correspond(pose);
  int support_t = 0;
  for (std::size_t u = 0; u < n; ++u)
    support_t +=
        within_block(bin(Q.row(q[u]).transpose() - P.row(members[u]).transpose(), step), t0);
  Pose next;
  if (!update(pose, q, next) || next.m == 0) return 0;
  pose = next;
  bool fitted = false;
  for (int s = 2; s <= rule.iterations; ++s) {
    q = correspond(pose);
    if (!update(pose, q, next) || (next.m == pose.m && next.jx == pose.jx && next.jy == pose.jy)) {
      fitted = true;
      break;
    }
    pose = next;
  }
  if (!fitted) q = correspond(pose);
  if (pose.m == 0) return 0;
  int support = 0;
  for (std::size_t u = 0; u < n; ++u) {
    const Eigen::Index i = members[u];
    double fx, fy;
    flow(pose, i, fx, fy);
    const BinIx b = bin(Q.row(q[u]).transpose() - P.row(i).transpose(), step);
    support += std::abs(static_cast<double>(b.first) - std::floor(fx / step + 0.5)) <= 1 &&
               std::abs(static_cast<double>(b.second) - std::floor(fy / step + 0.5)) <= 1;
  }
  if (support <= support_t) return 0;
  for (std::size_t u = 0; u < n; ++u) {
    const Eigen::Index i = members[u];
    double fx, fy;
    flow(pose, i, fx, fy);
    rigid.row(i) = Eigen::RowVector3d(fx, fy, 0.0);
    free.row(i) = Q.row(q[u]) - P.row(i);
  }
  return static_cast<long long>(pose.m);
}

inline Runoff runoff(const Mat& P, const Mat& Q, const Mat& G, const Eigen::VectorXi& c,
                     double step, int k, const Rule& rule = {}) {
  Runoff r;
  r.rigid.resize(P.rows(), 3);
  r.free.resize(P.rows(), 3);
  for (const auto& members : clusters(c)) {
    std::map<BinIx, int> v1;
    for (auto i : members) {
      const Eigen::Vector3d p = P.row(i).transpose();
      const Eigen::Vector3d g = G.row(i).transpose();
      ++v1[bin(Q.row(nn(Q, p + g)).transpose() - p, step)];
    }
    const auto cand = grf_cluster(v1, k);
    r.candidates.push_back(cand);
    std::map<BinIx, int> v2;
    std::vector<int> score;  // Selection::consistency: votes of t within t's 3 x 3 block
    for (const auto& t : cand) {
      score.push_back(0);
      for (auto i : members) {
        const Eigen::Vector3d p = P.row(i).transpose();
        const Eigen::Vector3d shift = flow(t, step);
        const BinIx b = bin(Q.row(nn(Q, p + shift)).transpose() - p, step);
        ++v2[b];
        score.back() += within_block(b, t);
      }
    }
    Ranked best{v2.begin()->first, v2.begin()->second};
    for (const auto& kv : v2)
      if (better({kv.first, kv.second}, best)) best = {kv.first, kv.second};
    if (rule.consistency) {
      std::size_t j = 0;
      for (std::size_t u = 1; u < cand.size(); ++u)
        if (score[u] > score[j]) j = u;
      best.key = cand[j];
    }
    r.translation.push_back(best.key);
    const Eigen::Vector3d T = flow(best.key, step);
    for (auto i : members) {
      const Eigen::Vector3d p = P.row(i).transpose();
      r.rigid.row(i) = T.transpose();
      r.free.row(i) = Q.row(nn(Q, p + T)) - p.transpose();
    }
    r.yaw.push_back(rule.se2 ? se2_cluster(P, Q, members, best.key, step, rule, r.rigid, r.free)
                             : 0);
  }
  return r;
}

struct Compute {
  double loss = 0;
  Mat grad, rigid0, free0, flow1, rigid1, free1;
  std::vector<Eigen::Index> nn;
};

/// |v| without underflow: scaled by its largest component first.
inline double norm(const Eigen::Vector3d& v) {
  const double s = v.cwiseAbs().maxCoeff();
  return s > 0 ? s * (v / s).norm() : 0.0;
}

inline Eigen::Vector3d unit(const Eigen::Vector3d& v) {
  const double s = v.cwiseAbs().maxCoeff();
  return s > 0 ? Eigen::Vector3d((v / s) / (v / s).norm()) : Eigen::Vector3d::Zero();
}

inline Compute compute(const Mat& P0, const Mat& P1, const Mat& F0, const Eigen::VectorXi& c0,
                       const Eigen::VectorXi& c1, double step, int k, bool bidirectional,
                       double wr = 1, double wf = 1, const Rule& rule = {}) {
  Compute out;
  const auto L0 = static_cast<double>(P0.rows()), L1 = static_cast<double>(P1.rows());
  Runoff f = runoff(P0, P1, F0, c0, step, k, rule);
  out.rigid0 = f.rigid;
  out.free0 = f.free;
  out.grad = Mat::Zero(P0.rows(), 3);
  for (Eigen::Index i = 0; i < P0.rows(); ++i) {
    const Eigen::Vector3d F = F0.row(i).transpose();
    const Eigen::Vector3d dr = F - f.rigid.row(i).transpose(), df = F - f.free.row(i).transpose();
    out.loss += (wr * norm(dr) + wf * norm(df)) / L0;
    out.grad.row(i) += ((wr * unit(dr) + wf * unit(df)) / L0).transpose();
  }
  if (!bidirectional) return out;
  const Mat warped = P0 + F0;
  out.flow1.resize(P1.rows(), 3);
  for (Eigen::Index j = 0; j < P1.rows(); ++j) {
    out.nn.push_back(nn(warped, P1.row(j).transpose()));
    out.flow1.row(j) = -F0.row(out.nn.back());
  }
  Runoff b = runoff(P1, P0, out.flow1, c1, step, k, rule);
  out.rigid1 = b.rigid;
  out.free1 = b.free;
  for (Eigen::Index j = 0; j < P1.rows(); ++j) {
    const Eigen::Vector3d F = out.flow1.row(j).transpose();
    const Eigen::Vector3d dr = F - b.rigid.row(j).transpose(), df = F - b.free.row(j).transpose();
    out.loss += (wr * norm(dr) + wf * norm(df)) / L1;
    out.grad.row(out.nn[static_cast<std::size_t>(j)]) -=
        ((wr * unit(dr) + wf * unit(df)) / L1).transpose();
  }
  return out;
}

}  // namespace oracle
