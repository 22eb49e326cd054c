#pragma once
/// \file workspace.hpp
/// rvloss::Workspace: compute() and refine() with their storage kept across calls.

#include <Eigen/Core>

#include "rvloss/compute.hpp"
#include "rvloss/options.hpp"
#include "rvloss/refine.hpp"
#include "rvloss/vote/policy.hpp"

namespace rvloss {

/// Storage for repeated compute() or refine() calls (one per training loop or refinement job
/// and thread): the KD-trees, the per-point and per-vote arrays and the result are kept from
/// call to call, so that calls on clouds no larger than before allocate little: only the vote
/// plans (clusters and their parameters) and, for refine(), the Morton order of P0 are made
/// anew. Results are those of compute() and refine(). Not for concurrent calls; the storage of
/// the largest call so far stays allocated.
///
///   rvloss::Workspace<float> ws;  // the clouds' scalar type
///   for (...) { const auto& r = ws.compute(P0, P1, F0, c0, c1, opt); ... }
template <class Scalar>
class Workspace {
 public:
  Workspace() = default;
  Workspace(const Workspace&) = delete;
  Workspace& operator=(const Workspace&) = delete;

  /// compute() of the same arguments (clouds of scalar type `Scalar`). The result stays valid
  /// until the next compute() on this workspace (after a throwing call its contents are
  /// unspecified).
  template <class CloudP0, class CloudP1, class CloudF0, class Policy = DefaultPolicy>
  const Result<Scalar>& compute(const CloudP0& P0, const CloudP1& P1, const CloudF0& F0,
                                const Eigen::Ref<const Eigen::VectorXi>& c0,
                                const Eigen::Ref<const Eigen::VectorXi>& c1,
                                const Options& opt = {}, const Policy& policy = {}) {
    detail::compute_into(storage_, true, P0, P1, F0, c0, c1, opt, policy);
    return storage_.result;
  }

  /// refine() of the same arguments; the result stays valid until the next refine() on this
  /// workspace.
  template <class CloudP0, class CloudP1, class CloudF0, class Policy = DefaultPolicy>
  const RefineResult<Scalar>& refine(const CloudP0& P0, const CloudP1& P1, const CloudF0& F0,
                                     const Eigen::Ref<const Eigen::VectorXi>& c0,
                                     const Options& opt = {}, const Policy& policy = {}) {
    detail::refine_into(storage_.tree1, storage_.runoff, refined_, true, P0, P1, F0, c0, opt,
                        policy);
    return refined_;
  }

 private:
  detail::ComputeStorage<Scalar> storage_;
  RefineResult<Scalar> refined_;
};

}  // namespace rvloss
