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
#include "rvloss/points/inputs.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/result.hpp"
#include "rvloss/util/parallel.hpp"
#include "rvloss/vote/grf.hpp"
#include "rvloss/vote/loss.hpp"
#include "rvloss/vote/policy.hpp"
#include "rvloss/vote/runoff.hpp"

namespace rvloss {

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

/// Vote plans (Fig. 2, the clusters): the plans of both clouds (cluster index, per-cluster step),
/// checked against |P1 - P0|, which bounds every motion of both directions.
template <class CloudP0, class CloudP1, class Policy>
void plan_votes(VotePlan& plan0, VotePlan& plan1, const CloudP0& P0, const CloudP1& P1,
                const Eigen::Ref<const Eigen::VectorXi>& c0,
                const Eigen::Ref<const Eigen::VectorXi>& c1, const Options& opt,
                const Policy& policy, double magnitude, int nt) {
  const double bound = motion_bound(P0, P1);
  parallel_for(opt.bidirectional ? 2 : 1, nt, 1, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t side = b; side < e; ++side) {
      if (side == 0) plan0 = make_plan(P0, c0, opt, policy, bound, magnitude);
      if (side == 1) plan1 = make_plan(P1, c1, opt, policy, bound, magnitude);
    }
  });
}

/// Trees: the KD-trees over P1 and, for the backward direction, over P0 + F0 and P0, built
/// concurrently. With `beside` the tree over P0 (not needed before the forward vote) is left to
/// backward_nn(), which builds it beside its queries so that no thread waits.
template <class Scalar, class CloudP0, class CloudP1, class CloudF0>
void build_trees(ComputeStorage<Scalar>& s, bool keep, const CloudP0& P0, const CloudP1& P1,
                 const CloudF0& F0, bool bidirectional, bool beside, int nt, Timings& t) {
  using Vec3 = Eigen::Matrix<Scalar, 3, 1>;
  const StageTimer timer(t.trees);
  const Eigen::Index L0 = traits::size(P0);
  const std::size_t trees = bidirectional ? (beside ? 2 : 3) : 1;
  parallel_for(trees, nt, 1, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t which = b; which < e; ++which) {
      if (which == 0) s.tree1.rebuild(P1, keep);
      if (which == 1)
        s.warped.rebuild(
            L0, [&](Eigen::Index i) -> Vec3 { return traits::point(P0, i) + traits::point(F0, i); },
            keep);
      if (which == 2) s.tree0.rebuild(P0, keep);
    }
  });
}

/// Backward NN: nn_j = argmin_i |P1_j - (P0_i + F0_i)| and F1 = -F0[nn]. It comes
/// first because its answers seed both stage-1 searches: the backward query P1_j + F1_j lies
/// within |P1_j - (P0 + F0)[nn_j]| of P0[nn_j], and a j with nn_j = i puts P1_j near the forward
/// query P0_i + F0_i (`s.hints0`). With `beside`, work item 0 builds the tree over P0 and the
/// step's time is shared between trees and backward NN in proportion to their work.
template <class Scalar, class CloudP0, class CloudP1, class CloudF0>
void backward_nn(ComputeStorage<Scalar>& s, bool keep, const CloudP0& P0, const CloudP1& P1,
                 const CloudF0& F0, bool beside, int nt, Timings& t) {
  Result<Scalar>& r = s.result;
  const StageTimer timer(t.backward_nn);
  const Eigen::Index L0 = traits::size(P0), L1 = traits::size(P1);
  std::vector<std::uint32_t>& nn = s.nn;
  nn.resize(static_cast<std::size_t>(L1));
  s.tree1.leaf_order(s.order1);
  const auto query = [&](std::size_t j) { return traits::point(P1, static_cast<Eigen::Index>(j)); };
  if (!beside) {
    s.warped.nearest_batch(nn.size(), query, nn.data(), nt, s.order1.data());
  } else {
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
    const double share = timer.elapsed() * build / std::max(build + searching, 1e-12);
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
  t.nn_queries += nn.size();
}

/// Gradient scatter: the backward gradient flows to F0 through F1_j = -F0[nn_j], with a minus sign.
template <class Scalar>
void scatter_backward_gradient(ComputeStorage<Scalar>& s) {
  const Eigen::VectorXi& nn = s.result.nn;
  for (Eigen::Index j = 0; j < nn.size(); ++j) s.grad.row(nn[j]) -= s.grad1.row(j);
}

/// compute() into `s.result`, step by step as in the paper's Fig. 2 and Algorithm 1: vote
/// plans, trees, backward NN, forward vote (runoff of P0 towards P1 along F0) and its loss,
/// backward vote (P1 towards P0 along F1) and its loss, gradient scatter. With `keep` the trees
/// keep their build buffers for the next call.
template <class Scalar, class CloudP0, class CloudP1, class CloudF0, class Policy>
void compute_into(ComputeStorage<Scalar>& s, bool keep, const CloudP0& P0, const CloudP1& P1,
                  const CloudF0& F0, const Eigen::Ref<const Eigen::VectorXi>& c0,
                  const Eigen::Ref<const Eigen::VectorXi>& c1, const Options& opt,
                  const Policy& policy) {
  static_assert(std::is_same<Scalar, traits::scalar_t<CloudP0>>::value &&
                    std::is_same<Scalar, traits::scalar_t<CloudP1>>::value &&
                    std::is_same<Scalar, traits::scalar_t<CloudF0>>::value,
                "rvloss::compute: P0, P1 and F0 must have the same scalar type (a Workspace's)");
  Result<Scalar>& r = s.result;
  r.loss = 0;
  r.terms = {};
  r.timings = {};
  Timings& t = r.timings;
  const StageTimer whole(t.total);
  const double magnitude = check_inputs(opt, P0, F0, c0, P1, c1);
  const int nt = resolve_threads(opt.num_threads);
  const bool bidirectional = opt.bidirectional, beside = bidirectional && nt > 1;

  VotePlan plan0, plan1;
  plan_votes(plan0, plan1, P0, P1, c0, c1, opt, policy, magnitude, nt);
  build_trees(s, keep, P0, P1, F0, bidirectional, beside, nt, t);
  s.hints0.clear();
  if (bidirectional) {
    backward_nn(s, keep, P0, P1, F0, beside, nt, t);
  } else {
    r.nn.resize(0);
    r.flow1.resize(0, 3);
    r.rigid1.resize(0, 3);
    r.free1.resize(0, 3);
  }

  // Forward vote. Queries go in the trees' leaf orders of their source clouds, so that
  // consecutive queries are close and each answer seeds the next search well.
  if (bidirectional)
    s.tree0.leaf_order(s.order0);
  else
    s.order0 = spatial_order(P0);
  runoff(P0, s.tree1, F0, RunoffSetup<Policy>{plan0, policy, nt, s.order0, s.hints0, opt},
         RunoffOutput<Scalar>{r.rigid0, r.free0, t, s.runoff});
  if (!keep) {
    s.runoff = RunoffStorage<Scalar>();
    s.tree1.clear();
  }
  double loss = 0;
  DirectionTerms terms;
  {
    const StageTimer timer(t.loss);
    loss =
        direction_loss(F0, r.rigid0, r.free0, opt.rigid_weight, opt.free_weight, &s.grad, &terms);
    r.terms.rigid0 = terms.rigid;
    r.terms.free0 = terms.free;
  }

  if (bidirectional) {
    runoff(P1, s.tree0, r.flow1, RunoffSetup<Policy>{plan1, policy, nt, s.order1, s.nn, opt},
           RunoffOutput<Scalar>{r.rigid1, r.free1, t, s.runoff});
    const StageTimer timer(t.loss);
    loss += direction_loss(r.flow1, r.rigid1, r.free1, opt.rigid_weight, opt.free_weight, &s.grad1,
                           &terms);
    r.terms.rigid1 = terms.rigid;
    r.terms.free1 = terms.free;
    scatter_backward_gradient(s);
  }
  r.loss = static_cast<Scalar>(loss);
  r.grad = s.grad.template cast<Scalar>();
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

/// Gradient of the weighted sum of the loss terms, g.rigid0 rigid0 + g.free0 free0 +
/// g.rigid1 rigid1 + g.free1 free1 (LossTerms), with respect to the flow `F0` (#P0 by 3) that
/// gave the pseudo labels `rigid0`, `free0` (#P0 by 3) and, for the backward terms, `flow1`,
/// `rigid1`, `free1` (#P1 by 3) with `nn` (#P1): the backward flow F1 = -F0[nn] sends its
/// gradient to the rows nn with a minus sign, in j order. Labels are held fixed; a zero weight
/// leaves its term out. `rigid1`..`nn` may be empty when g.rigid1 = g.free1 = 0. Returns #P0 by
/// 3 in double: with every weight the loss's (w_r, w_f, w_r, w_f) it equals Result::grad in
/// double. Throws rvloss::invalid_argument naming a cloud of the wrong size.
template <class CloudF0, class CloudL0, class CloudF1, class CloudL1>
Eigen::MatrixX3d terms_gradient(const CloudF0& F0, const CloudL0& rigid0, const CloudL0& free0,
                                const CloudF1& flow1, const CloudL1& rigid1, const CloudL1& free1,
                                const Eigen::Ref<const Eigen::VectorXi>& nn, const LossTerms& g) {
  const Eigen::Index L0 = traits::size(F0), L1 = traits::size(flow1);
  detail::require(traits::size(rigid0) == L0, "rigid0", "has ", traits::size(rigid0),
                  " rows but F0 has ", L0);
  detail::require(traits::size(free0) == L0, "free0", "has ", traits::size(free0),
                  " rows but F0 has ", L0);
  Eigen::MatrixX3d grad;
  direction_terms_gradient(F0, rigid0, free0, g.rigid0, g.free0, grad);
  if (g.rigid1 == 0 && g.free1 == 0) return grad;
  detail::require(traits::size(rigid1) == L1, "rigid1", "has ", traits::size(rigid1),
                  " rows but flow1 has ", L1);
  detail::require(traits::size(free1) == L1, "free1", "has ", traits::size(free1),
                  " rows but flow1 has ", L1);
  detail::require(nn.size() == L1, "nn", "has ", nn.size(), " entries but flow1 has ", L1, " rows");
  for (Eigen::Index j = 0; j < L1; ++j)
    detail::require(nn[j] >= 0 && nn[j] < L0, "nn", "entry ", j, " is ", nn[j],
                    ", not a row of F0 (", L0, " rows)");
  direction_terms_gradient(flow1, rigid1, free1, g.rigid1, g.free1, grad, nn.data(), -1.0);
  return grad;
}

}  // namespace rvloss
