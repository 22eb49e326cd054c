#pragma once
// Brute-force, obviously-correct implementation of SEMANTICS.md for tests: O(n^2) nearest
// neighbours, std::map histograms, no policies, no threads. Ties in NN go to the smallest index.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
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
};

inline Runoff runoff(const Mat& P, const Mat& Q, const Mat& G, const Eigen::VectorXi& c,
                     double step, int k) {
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
    for (const auto& t : cand)
      for (auto i : members) {
        const Eigen::Vector3d p = P.row(i).transpose();
        const Eigen::Vector3d shift = flow(t, step);
        ++v2[bin(Q.row(nn(Q, p + shift)).transpose() - p, step)];
      }
    Ranked best{v2.begin()->first, v2.begin()->second};
    for (const auto& kv : v2)
      if (better({kv.first, kv.second}, best)) best = {kv.first, kv.second};
    const Eigen::Vector3d T = flow(best.key, step);
    for (auto i : members) {
      const Eigen::Vector3d p = P.row(i).transpose();
      r.rigid.row(i) = T.transpose();
      r.free.row(i) = Q.row(nn(Q, p + T)) - p.transpose();
    }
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
                       double wr = 1, double wf = 1) {
  Compute out;
  const auto L0 = static_cast<double>(P0.rows()), L1 = static_cast<double>(P1.rows());
  Runoff f = runoff(P0, P1, F0, c0, step, k);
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
  Runoff b = runoff(P1, P0, out.flow1, c1, step, k);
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
