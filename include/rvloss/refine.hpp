#pragma once
/// \file refine.hpp
/// rvloss::refine(): the runoff vote as offline refinement of a predicted flow.

#include <Eigen/Core>
#include <type_traits>

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/ann/spatial_order.hpp"
#include "rvloss/options.hpp"
#include "rvloss/points/inputs.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/result.hpp"
#include "rvloss/vote/grf.hpp"
#include "rvloss/vote/policy.hpp"
#include "rvloss/vote/runoff.hpp"

namespace rvloss {

/// Refined flows of the source cloud.
template <class Scalar>
struct RefineResult {
  Points<Scalar> rigid;  ///< T'' (#P0 by 3): the cluster's voted rigid flow, z = 0, metres
  Points<Scalar> free;   ///< F'' (#P0 by 3): NN(P0 + T'', P1) - P0, metres
  Timings timings;
};

namespace detail {

/// refine() into `r` with the tree and runoff buffers given; with `keep` the tree keeps its
/// build buffers for the next call.
template <class Scalar, class CloudP0, class CloudP1, class CloudF0, class Policy>
void refine_into(KdTree<Scalar>& tree1, RunoffStorage<Scalar>& storage, RefineResult<Scalar>& r,
                 bool keep, const CloudP0& P0, const CloudP1& P1, const CloudF0& F0,
                 const Eigen::Ref<const Eigen::VectorXi>& c0, const Options& opt,
                 const Policy& policy) {
  static_assert(std::is_same<Scalar, traits::scalar_t<CloudP0>>::value &&
                    std::is_same<Scalar, traits::scalar_t<CloudP1>>::value &&
                    std::is_same<Scalar, traits::scalar_t<CloudF0>>::value,
                "rvloss::refine: P0, P1 and F0 must have the same scalar type (a Workspace's)");
  r.timings = {};
  const StageTimer whole(r.timings.total);
  const double magnitude = check_inputs(opt, P0, F0, c0, P1);
  const VotePlan plan = make_plan(P0, c0, opt, policy, motion_bound(P0, P1), magnitude);
  {
    const StageTimer timer(r.timings.trees);
    tree1.rebuild(P1, keep);
  }
  const std::vector<std::uint32_t> order = spatial_order(P0), no_hints;
  runoff(P0, tree1, F0, RunoffSetup<Policy>{plan, policy, opt.num_threads, order, no_hints, opt},
         RunoffOutput<Scalar>{r.rigid, r.free, r.timings, storage});
}

}  // namespace detail

/// Runoff vote of `P0` (#P0 by 3) against `P1` (#P1 by 3) guided by the predicted flow `F0`
/// (#P0 by 3), clustered by `c0` (#P0, < 0 = singleton). Only the forward direction; no loss.
/// Throws rvloss::invalid_argument on bad input (docs/semantics.md).
template <class CloudP0, class CloudP1, class CloudF0, class Policy = DefaultPolicy>
RefineResult<traits::scalar_t<CloudP0>> refine(const CloudP0& P0, const CloudP1& P1,
                                               const CloudF0& F0,
                                               const Eigen::Ref<const Eigen::VectorXi>& c0,
                                               const Options& opt = {}, const Policy& policy = {}) {
  using Scalar = traits::scalar_t<CloudP0>;
  KdTree<Scalar> tree1;
  detail::RunoffStorage<Scalar> storage;
  RefineResult<Scalar> r;
  detail::refine_into(tree1, storage, r, false, P0, P1, F0, c0, opt, policy);
  return r;
}

}  // namespace rvloss
