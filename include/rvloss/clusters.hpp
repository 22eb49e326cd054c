#pragma once
/// \file clusters.hpp
/// Groups points by cluster label. Labels >= 0 are cluster ids (any values, not necessarily
/// contiguous); every point with a label < 0 is a singleton cluster of its own.

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "rvloss/errors.hpp"

namespace rvloss {

/// Points grouped by cluster: cluster c holds `order[offsets[c] .. offsets[c + 1])`.
/// Clusters with labels >= 0 come first by ascending label (points by ascending index), then
/// one singleton per negative label in index order.
struct ClusterIndex {
  std::vector<std::uint32_t> order;    ///< point indices, grouped by cluster
  std::vector<std::uint32_t> offsets;  ///< #clusters + 1 offsets into `order`
  std::vector<int> labels;             ///< label of each cluster (the point's own if < 0)

  std::size_t size() const { return labels.size(); }
  std::uint32_t cluster_size(std::size_t c) const { return offsets[c + 1] - offsets[c]; }
};

/// Builds the cluster index of `labels` (#P).
inline ClusterIndex make_clusters(const Eigen::Ref<const Eigen::VectorXi>& labels) {
  const Eigen::Index n = labels.size();
  detail::require(static_cast<std::uint64_t>(n) < std::numeric_limits<std::uint32_t>::max(),
                  "labels", "too many points: ", n);
  std::vector<std::pair<int, std::uint32_t>> labelled;
  labelled.reserve(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i)
    if (labels[i] >= 0) labelled.emplace_back(labels[i], static_cast<std::uint32_t>(i));
  std::sort(labelled.begin(), labelled.end());

  ClusterIndex ci;
  ci.order.reserve(static_cast<std::size_t>(n));
  for (std::size_t i = 0; i < labelled.size(); ++i) {
    if (i == 0 || labelled[i].first != labelled[i - 1].first) {
      ci.offsets.push_back(static_cast<std::uint32_t>(ci.order.size()));
      ci.labels.push_back(labelled[i].first);
    }
    ci.order.push_back(labelled[i].second);
  }
  for (Eigen::Index i = 0; i < n; ++i)
    if (labels[i] < 0) {
      ci.offsets.push_back(static_cast<std::uint32_t>(ci.order.size()));
      ci.labels.push_back(labels[i]);
      ci.order.push_back(static_cast<std::uint32_t>(i));
    }
  ci.offsets.push_back(static_cast<std::uint32_t>(ci.order.size()));
  return ci;
}

}  // namespace rvloss
