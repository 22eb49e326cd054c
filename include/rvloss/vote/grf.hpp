#pragma once
/// \file vote/grf.hpp
/// GRF, guided rigid flow (stage 1 of the runoff vote): per cluster, the k_eff best peaks of
/// the histogram of quantized guided NN motions M_i = NN(P_i + G_i, Q) - P_i.

#include <Eigen/Core>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <vector>

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/errors.hpp"
#include "rvloss/points/checks.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/util/parallel.hpp"
#include "rvloss/util/timing.hpp"
#include "rvloss/vote/clusters.hpp"
#include "rvloss/vote/policy.hpp"
#include "rvloss/vote/votes.hpp"

namespace rvloss {

/// "No hint" in the per-point hint arrays of guided_motions() and runoff().
constexpr std::uint32_t kNoHint = 0xffffffffu;

/// Clusters of a source cloud with their voting parameters.
struct VotePlan {
  ClusterIndex clusters;
  std::vector<VoteOptions> params;              ///< per cluster
  std::vector<std::uint32_t> cluster_of;        ///< per position in `clusters.order`
  std::size_t max_votes = Options{}.max_votes;  ///< Options::max_votes of the call
};

/// Stage-1 output: cluster c's candidates are `bins[offsets[c] .. offsets[c + 1])`, best first.
struct Candidates {
  std::vector<std::uint32_t> offsets;
  std::vector<Bin> bins;
  /// Candidate j of cluster c as a flow (ix * step, iy * step, 0), metres.
  Eigen::Vector3d flow(const VotePlan& plan, std::size_t c, std::size_t j) const {
    const Key key = bins[offsets[c] + j].key;
    const double step = plan.params[c].step;
    return {key_x(key) * step, key_y(key) * step, 0.0};
  }
};

namespace detail {

/// Bound on |Q - P| in x and y over all pairs of points: every motion any stage of a runoff
/// vote of P against Q (or of Q against P) can produce lies within it, in metres.
template <class CloudP, class CloudQ>
double motion_bound(const CloudP& P, const CloudQ& Q) {
  auto extent = [](const auto& cloud, Eigen::Vector2d& lo, Eigen::Vector2d& hi) {
    lo.setConstant(std::numeric_limits<double>::infinity());
    hi = -lo;
    for (Eigen::Index i = 0; i < traits::size(cloud); ++i) {
      const Eigen::Vector2d p = traits::point(cloud, i).template head<2>().template cast<double>();
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  };
  Eigen::Vector2d pmin, pmax, qmin, qmax;
  extent(P, pmin, pmax);
  extent(Q, qmin, qmax);
  return std::max((qmax - pmin).maxCoeff(), (pmax - qmin).maxCoeff());
}

/// Quantized motion from source point `p` to target point `q`.
template <class Vec>
Key motion_key(const Vec& q, const Vec& p, double step) {
  return make_key(quantize(double(q.x()) - double(p.x()), step),
                  quantize(double(q.y()) - double(p.y()), step));
}

/// Spacing of `Scalar` numbers at `m` (>= 0, at most coordinate_limit()): the gap from m to the
/// next representable number, in metres.
template <class Scalar>
double spacing_at(double m) {
  const auto s = static_cast<Scalar>(m);
  return static_cast<double>(std::nextafter(s, std::numeric_limits<Scalar>::infinity())) -
         static_cast<double>(s);
}

}  // namespace detail

/// Groups `P` (#P by 3) by `labels` (#P) and asks `policy` for each cluster's step and k.
/// `bound` (metres, from detail::motion_bound) is checked against every step so that all bin
/// indices fit the key type, and `magnitude` (metres, from detail::check_inputs: a bound on
/// every coordinate the searches meet) so that the scalar type's spacing there is at most
/// step / 8.
template <class Cloud, class Policy>
VotePlan make_plan(const Cloud& P, const Eigen::Ref<const Eigen::VectorXi>& labels,
                   const Options& opt, const Policy& policy, double bound, double magnitude = 0) {
  using Scalar = traits::scalar_t<Cloud>;
  const double spacing = detail::spacing_at<Scalar>(magnitude);
  VotePlan plan;
  plan.max_votes = opt.max_votes;
  plan.clusters = make_clusters(labels);
  const ClusterIndex& ci = plan.clusters;
  plan.params.reserve(ci.size());
  plan.cluster_of.resize(ci.order.size());
  for (std::size_t c = 0; c < ci.size(); ++c) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (std::uint32_t pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos) {
      sum += traits::point(P, ci.order[pos]).template cast<double>();
      plan.cluster_of[pos] = static_cast<std::uint32_t>(c);
    }
    const auto size = static_cast<Eigen::Index>(ci.cluster_size(c));
    const VoteOptions vp =
        policy.params(ClusterInfo{ci.labels[c], size, sum / static_cast<double>(size)}, opt);
    detail::require(std::isfinite(vp.step) && vp.step > 0, "voting_step",
                    "must be finite and > 0, got ", vp.step, " for cluster ", ci.labels[c]);
    detail::require(vp.k >= 1, "k", "must be >= 1, got ", vp.k, " for cluster ", ci.labels[c]);
    detail::require(bound / vp.step + 0.5 <= max_bin_index, "voting_step",
                    "too small for the extent of the clouds: motions up to ", bound,
                    " m give bin indices beyond the 32-bit key range at step ", vp.step);
    detail::require(8 * spacing <= vp.step, "voting_step", "too fine for ",
                    detail::scalar_name<Scalar>(), " at the clouds' magnitude: coordinates up to ",
                    magnitude, " m are ", spacing, " m apart there, more than step / 8 at step ",
                    vp.step, " (recentre the clouds or use double)");
    plan.params.push_back(vp);
  }
  return plan;
}

/// Stage-1 guided NN motions M_i = NN(P_i + G_i, Q) - P_i of every point, by slot: slot s
/// stands for row `rows[s]` of P, and each cluster's rows fill its slot range
/// [offsets[c], offsets[c + 1]) (`plan.clusters.order` does, in index order; visit_order() in
/// runoff.hpp gives a spatial one). Writes `nn[s]`, the tree position of the answer, and
/// `keys[s]`, the quantized motion. Each query is seeded with the previous slot's answer, or
/// with `hints[rows[s]]` (an index into Q; kNoHint = none; null = no hints) when that is closer.
/// The answers depend on neither.
template <class Scalar, class CloudP, class CloudG>
void guided_motions(const CloudP& P, const KdTree<Scalar>& Q, const CloudG& G, const VotePlan& plan,
                    int threads, const std::vector<std::uint32_t>& rows, std::vector<TreePos>& nn,
                    std::vector<Key>& keys, const std::uint32_t* hints = nullptr) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  nn.resize(rows.size());
  keys.resize(rows.size());
  parallel_for(rows.size(), threads, 512, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t slot = b; slot < e; ++slot) {
      const std::uint32_t row = rows[slot];
      const Vec3 p = traits::point(P, static_cast<Eigen::Index>(row));
      const Vec3 q = p + traits::point(G, static_cast<Eigen::Index>(row));
      bool seeded = slot > b;
      TreePos hint = seeded ? nn[slot - 1] : TreePos{};
      if (hints && hints[row] != kNoHint) {
        const TreePos h = Q.position_of(hints[row]);
        if (!seeded || Q.squared_distance_at(q.data(), h) < Q.squared_distance_at(q.data(), hint))
          hint = h, seeded = true;
      }
      nn[slot] = seeded ? Q.nearest_position(q, hint) : Q.nearest_position(q);
      keys[slot] =
          detail::motion_key(Q.point_at(nn[slot]), p, plan.params[plan.cluster_of[slot]].step);
    }
  });
}

/// Stage-1 peaks: per cluster, histogram of `keys`, NMS and top-k with the policy's types.
template <class Policy>
Candidates select_candidates(const VotePlan& plan, const std::vector<Key>& keys, const Policy&,
                             int threads) {
  using Votes = typename Policy::votes_type;
  const ClusterIndex& ci = plan.clusters;
  const std::size_t nc = ci.size();
  // Upper bound on each cluster's candidates: k, and at most 9 cells per vote.
  Candidates out;
  out.offsets.resize(nc + 1, 0);
  for (std::size_t c = 0; c < nc; ++c)
    out.offsets[c + 1] = out.offsets[c] + static_cast<std::uint32_t>(std::min<std::uint64_t>(
                                              static_cast<std::uint64_t>(plan.params[c].k),
                                              9ull * ci.cluster_size(c)));
  out.bins.resize(out.offsets[nc]);
  std::vector<std::uint32_t> kept(nc);
  const int t = resolve_threads(threads);
  struct Scratch {
    Votes votes;
    std::vector<Bin> peaks;
  };
  std::vector<Scratch> scratch(static_cast<std::size_t>(t));
  const typename Policy::nms_type nms{};
  parallel_for(nc, t, 64, [&](std::size_t b, std::size_t e, int tid) {
    Scratch& s = scratch[static_cast<std::size_t>(tid)];
    for (std::size_t c = b; c < e; ++c) {
      s.votes.clear();
      for (std::uint32_t pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos)
        s.votes.add(keys[pos]);
      s.votes.finalize();
      nms.select(s.votes, plan.params[c].k, s.peaks);
      if (s.peaks.empty() || s.peaks.size() > out.offsets[c + 1] - out.offsets[c])
        throw std::logic_error(
            "rvloss: the NMS policy must return between 1 and min(k, 9 * size) "
            "candidates for every cluster");
      kept[c] = static_cast<std::uint32_t>(s.peaks.size());
      std::copy(s.peaks.begin(), s.peaks.end(),
                out.bins.begin() + static_cast<std::ptrdiff_t>(out.offsets[c]));
    }
  });
  // Compact to the candidates actually found (k_eff per cluster).
  std::uint32_t w = 0;
  for (std::size_t c = 0; c < nc; ++c) {
    const std::uint32_t from = out.offsets[c];
    out.offsets[c] = w;
    for (std::uint32_t j = 0; j < kept[c]; ++j) out.bins[w++] = out.bins[from + j];
  }
  out.offsets[nc] = w;
  out.bins.resize(w);
  return out;
}

/// GRF on its own, for inspection and tests: candidates of every cluster of `P` (#P by 3)
/// guided by `G` (#P by 3) against `Q` (#Q by 3).
template <class CloudP, class CloudQ, class CloudG, class Policy = DefaultPolicy>
std::pair<VotePlan, Candidates> grf(const CloudP& P, const CloudQ& Q, const CloudG& G,
                                    const Eigen::Ref<const Eigen::VectorXi>& labels,
                                    const Options& opt = {}, const Policy& policy = {}) {
  using Scalar = traits::scalar_t<CloudP>;
  detail::require(traits::size(P) > 0, "P", "is empty");
  detail::require(traits::size(Q) > 0, "Q", "is empty");
  const double p = detail::check_cloud(P, "P"), q = detail::check_cloud(Q, "Q");
  const double g = detail::check_cloud(G, "G", traits::size(P), "P");
  detail::check_magnitude<Scalar>(p, "P");
  detail::check_magnitude<Scalar>(q, "Q");
  detail::check_magnitude<Scalar>(g, "G");
  detail::require(labels.size() == traits::size(P), "labels", "has ", labels.size(),
                  " entries but P has ", traits::size(P), " rows");
  VotePlan plan = make_plan(P, labels, opt, policy, detail::motion_bound(P, Q), std::max(p, q) + g);
  const KdTree<Scalar> tree(Q);
  std::vector<TreePos> nn;
  std::vector<Key> keys;
  guided_motions(P, tree, G, plan, opt.num_threads, plan.clusters.order, nn, keys);
  Candidates cand = select_candidates(plan, keys, policy, opt.num_threads);
  return {std::move(plan), std::move(cand)};
}

}  // namespace rvloss
