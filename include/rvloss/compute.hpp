#pragma once
/// \file compute.hpp
/// rvloss::compute(): RVLoss with its gradient and pseudo labels, in both directions.

#include <Eigen/Core>
#include <algorithm>
#include <chrono>
#include <cstdint>
#include <type_traits>
#include <vector>

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/ann/spatial_order.hpp"
#include "rvloss/options.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/util/parallel.hpp"
#include "rvloss/vote/grf.hpp"
#include "rvloss/vote/loss.hpp"
#include "rvloss/vote/policy.hpp"
#include "rvloss/vote/runoff.hpp"

namespace rvloss {

/// Loss, gradient and pseudo labels. Shapes: L0 = #P0, L1 = #P1; metres.
template <class Scalar>
struct Result {
  Scalar loss = 0;        ///< loss0 + loss1 (loss0 alone when not bidirectional)
  Points<Scalar> grad;    ///< dloss/dF0, L0 by 3
  Points<Scalar> rigid0;  ///< T0'', L0 by 3 (z = 0)
  Points<Scalar> free0;   ///< F0'', L0 by 3
  Points<Scalar> flow1;   ///< F1 = -F0[nn], L1 by 3 (empty when not bidirectional)
  Points<Scalar> rigid1;  ///< T1'', L1 by 3 (empty when not bidirectional)
  Points<Scalar> free1;   ///< F1'', L1 by 3 (empty when not bidirectional)
  Eigen::VectorXi nn;     ///< nn_j = argmin_i |P1_j - (P0_i + F0_i)|, L1 (empty likewise)
  Timings timings;
};

namespace detail {

/// Everything a compute() call allocates besides its inputs: kept by a Workspace across calls.
template <class Scalar>
struct ComputeStorage {
  KdTree<Scalar> tree1, warped, tree0;
  RunoffStorage<Scalar> runoff;
  std::vector<std::uint32_t> order0, order1, nn, hints0;
  Eigen::MatrixX3d grad, grad1;
  Result<Scalar> result;
};

/// compute() into `s.result`. With `keep` the trees keep their build buffers for the next call.
template <class Scalar, class CloudP0, class CloudP1, class CloudF0, class Policy>
void compute_into(ComputeStorage<Scalar>& s, bool keep, const CloudP0& P0, const CloudP1& P1,
                  const CloudF0& F0, const Eigen::Ref<const Eigen::VectorXi>& c0,
                  const Eigen::Ref<const Eigen::VectorXi>& c1, const Options& opt,
                  const Policy& policy) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  static_assert(std::is_same<Scalar, traits::scalar_t<CloudP0>>::value &&
                    std::is_same<Scalar, traits::scalar_t<CloudP1>>::value &&
                    std::is_same<Scalar, traits::scalar_t<CloudF0>>::value,
                "rvloss::compute: P0, P1 and F0 must have the same scalar type (a Workspace's)");
  const auto start = std::chrono::steady_clock::now();
  const double magnitude = check_inputs(opt, P0, F0, c0, P1, c1);

  Result<Scalar>& r = s.result;
  r.loss = 0;
  r.timings = {};
  Timings& t = r.timings;
  const Eigen::Index L0 = traits::size(P0), L1 = traits::size(P1);
  const int nt = resolve_threads(opt.num_threads);

  // |P1 - P0| bounds every motion of both directions; the plans check it against each step.
  const double bound = motion_bound(P0, P1);
  VotePlan plan0, plan1;
  parallel_for(opt.bidirectional ? 2 : 1, nt, 1, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t side = b; side < e; ++side) {
      if (side == 0) plan0 = make_plan(P0, c0, opt, policy, bound, magnitude);
      if (side == 1) plan1 = make_plan(P1, c1, opt, policy, bound, magnitude);
    }
  });

  // The trees over P1, and for the backward direction over P0 + F0 and P0, built concurrently.
  // With several threads the tree over P0 (not needed before the forward vote) is built beside
  // the backward NN instead, so that no thread waits while it alone is built.
  const bool beside = opt.bidirectional && nt > 1;
  auto t0 = std::chrono::steady_clock::now();
  const std::size_t trees = opt.bidirectional ? (beside ? 2 : 3) : 1;
  parallel_for(trees, nt, 1, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t which = b; which < e; ++which) {
      KdTree<Scalar>& tree = which == 0 ? s.tree1 : which == 1 ? s.warped : s.tree0;
      if (which == 0) tree.rebuild(P1, keep);
      if (which == 1)
        tree.rebuild(
            L0, [&](Eigen::Index i) -> Vec3 { return traits::point(P0, i) + traits::point(F0, i); },
            keep);
      if (which == 2) tree.rebuild(P0, keep);
    }
  });
  t.trees += seconds_since(t0);

  // The backward NN comes first: its answers seed both stage-1 searches. The backward query
  // P1_j + F1_j = P1_j - F0[nn_j] lies within |P1_j - (P0 + F0)[nn_j]| of P0[nn_j], and a j
  // with nn_j = i puts P1_j near the forward query P0_i + F0_i.
  s.hints0.clear();
  if (opt.bidirectional) {
    t0 = std::chrono::steady_clock::now();
    std::vector<std::uint32_t>& nn = s.nn;
    nn.resize(static_cast<std::size_t>(L1));
    s.tree1.leaf_order(s.order1);
    const auto query = [&](std::size_t j) {
      return traits::point(P1, static_cast<Eigen::Index>(j));
    };
    if (!beside) {
      s.warped.nearest_batch(nn.size(), query, nn.data(), nt, s.order1.data());
    } else {
      // Work item 0 builds the tree over P0, the others are chunks of the NN queries; the
      // step's time is shared between trees and backward NN in proportion to their work.
      constexpr std::size_t chunk = 1024;
      const std::size_t chunks = (nn.size() + chunk - 1) / chunk;
      double build = 0;
      std::vector<double> busy(static_cast<std::size_t>(nt), 0.0);
      parallel_for(chunks + 1, nt, 1, [&](std::size_t b, std::size_t e, int tid) {
        for (std::size_t item = b; item < e; ++item) {
          const auto t_item = std::chrono::steady_clock::now();
          if (item == 0) {
            s.tree0.rebuild(P0, keep);
            build = seconds_since(t_item);
            continue;
          }
          const std::size_t first = (item - 1) * chunk;
          s.warped.nearest_batch(std::min(chunk, nn.size() - first), query, nn.data(), 1,
                                 s.order1.data() + first);
          busy[static_cast<std::size_t>(tid)] += seconds_since(t_item);
        }
      });
      double searching = 0;
      for (const double b : busy) searching += b;
      const double share = seconds_since(t0) * build / std::max(build + searching, 1e-12);
      t.trees += share;
      t.backward_nn -= share;
    }
    r.nn.resize(L1);
    r.flow1.resize(L1, 3);
    s.hints0.assign(static_cast<std::size_t>(L0), kNoHint);
    for (Eigen::Index j = 0; j < L1; ++j) {
      const std::uint32_t i = nn[static_cast<std::size_t>(j)];
      r.nn[j] = static_cast<int>(i);
      r.flow1.row(j) = -traits::point(F0, r.nn[j]).transpose();
      if (s.hints0[i] == kNoHint) s.hints0[i] = static_cast<std::uint32_t>(j);
    }
    if (!keep) s.warped.clear();  // its memory serves the rest of the call
    t.backward_nn += seconds_since(t0);
    t.nn_queries += nn.size();
  } else {
    r.nn.resize(0);
    r.flow1.resize(0, 3);
    r.rigid1.resize(0, 3);
    r.free1.resize(0, 3);
  }

  // Queries go in the trees' leaf orders of their source clouds, so that consecutive queries
  // are close and each answer seeds the next search well.
  if (opt.bidirectional)
    s.tree0.leaf_order(s.order0);
  else
    s.order0 = spatial_order(P0);
  runoff(P0, s.tree1, F0, plan0, policy, nt, r.rigid0, r.free0, t, s.order0, s.hints0, s.runoff,
         opt);
  if (!keep) {
    s.runoff = RunoffStorage<Scalar>();
    s.tree1.clear();
  }
  double loss = direction_loss(F0, r.rigid0, r.free0, opt.rigid_weight, opt.free_weight, &s.grad);

  if (opt.bidirectional) {
    runoff(P1, s.tree0, r.flow1, plan1, policy, nt, r.rigid1, r.free1, t, s.order1, s.nn, s.runoff,
           opt);
    t0 = std::chrono::steady_clock::now();
    loss += direction_loss(r.flow1, r.rigid1, r.free1, opt.rigid_weight, opt.free_weight, &s.grad1);
    // F1_j = -F0[nn_j]: the backward gradient flows to F0 with a minus sign.
    for (Eigen::Index j = 0; j < L1; ++j) s.grad.row(r.nn[j]) -= s.grad1.row(j);
    t.loss += seconds_since(t0);
  }
  r.loss = static_cast<Scalar>(loss);
  r.grad = s.grad.template cast<Scalar>();
  t.total = seconds_since(start);
}

}  // namespace detail

/// RVLoss of the predicted flow `F0` (#P0 by 3) of source `P0` (#P0 by 3) towards target `P1`
/// (#P1 by 3), with cluster labels `c0` (#P0) and `c1` (#P1), < 0 = singleton.
/// Clouds are any type with `traits` (Eigen N x 3 float or double, any storage order, Map,
/// Ref, std::vector of 3-vectors). Throws rvloss::invalid_argument on bad input.
template <class CloudP0, class CloudP1, class CloudF0, class Policy = DefaultPolicy>
Result<traits::scalar_t<CloudP0>> compute(const CloudP0& P0, const CloudP1& P1, const CloudF0& F0,
                                          const Eigen::Ref<const Eigen::VectorXi>& c0,
                                          const Eigen::Ref<const Eigen::VectorXi>& c1,
                                          const Options& opt = {}, const Policy& policy = {}) {
  detail::ComputeStorage<traits::scalar_t<CloudP0>> s;
  detail::compute_into(s, false, P0, P1, F0, c0, c1, opt, policy);
  return std::move(s.result);
}

}  // namespace rvloss
