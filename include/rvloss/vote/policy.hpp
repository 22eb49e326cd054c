#pragma once
/// \file vote/policy.hpp
/// Voting policies: per cluster, the bin size and k, and the vote container and NMS types.
///
/// A policy is any type with
///   using votes_type = ...;   // vote container (votes.hpp contract)
///   using nms_type = ...;     // peak selection (nms.hpp contract)
///   VoteOptions params(const ClusterInfo& cluster, const Options& opt) const;
/// Derive from DefaultPolicy and override what you need, e.g. a step that grows with range:
///
///   struct RangeStep : rvloss::DefaultPolicy {
///     rvloss::VoteOptions params(const rvloss::ClusterInfo& c, const rvloss::Options& o) const {
///       return {o.voting_step * std::max(1.0, c.centroid.head<2>().norm() / 20.0), o.k};
///     }
///   };
///   auto r = rvloss::compute(P0, P1, F0, c0, c1, opt, RangeStep{});

#include <Eigen/Core>

#include "rvloss/options.hpp"
#include "rvloss/vote/nms.hpp"
#include "rvloss/vote/votes.hpp"

namespace rvloss {

/// What a policy knows about a cluster of the source cloud of a runoff vote.
struct ClusterInfo {
  int label;                 ///< cluster label (the point's own label for singletons, < 0)
  Eigen::Index size;         ///< number of points
  Eigen::Vector3d centroid;  ///< mean of its points, metres
};

/// Voting parameters of one cluster.
struct VoteOptions {
  double step;  ///< bin size in metres (> 0)
  int k;        ///< stage-1 candidates (>= 1)
};

/// The paper's and docs/semantics.md's voting: fixed `opt.voting_step` and `opt.k` for every
/// cluster, sorted-key votes, 3 x 3 peak suppression.
struct DefaultPolicy {
  using votes_type = SortedVotes;
  using nms_type = PeakNms;
  VoteOptions params(const ClusterInfo&, const Options& opt) const {
    return {opt.voting_step, opt.k};
  }
};

/// Opt-in ablation: the paper listing's max-pool dilation in place of suppression.
struct PaperMaxPoolPolicy : DefaultPolicy {
  using nms_type = MaxPoolNms;
};

}  // namespace rvloss
