#pragma once
/// \file vote/clusters.hpp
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

/// Builds the cluster index of `labels` (#P). Each label is read exactly once (into a copy):
/// labels that another thread changes during the call give the index of the values read,
/// never an out-of-range access.
inline ClusterIndex make_clusters(const Eigen::Ref<const Eigen::VectorXi>& labels) {
  const Eigen::Index n = labels.size();
  detail::require(static_cast<std::uint64_t>(n) < std::numeric_limits<std::uint32_t>::max(),
                  "labels", "too many points: ", n);
  const std::vector<int> label(labels.data(), labels.data() + n);
  const auto count = static_cast<std::size_t>(n);
  ClusterIndex ci;
  ci.order.reserve(count);
  std::int64_t lo = std::numeric_limits<int>::max(), hi = -1;
  for (const int l : label)
    if (l >= 0) lo = std::min<std::int64_t>(lo, l), hi = std::max<std::int64_t>(hi, l);
  if (hi >= 0 && hi - lo < 4 * static_cast<std::int64_t>(n) + 1024) {
    // Counting sort over the label range: stable, so points stay in index order.
    std::vector<std::uint32_t> start(static_cast<std::size_t>(hi - lo + 2), 0);
    for (const int l : label)
      if (l >= 0) ++start[static_cast<std::size_t>(l - lo + 1)];
    for (std::int64_t v = 0; v <= hi - lo; ++v) {
      const auto u = static_cast<std::size_t>(v);
      if (start[u + 1] > 0) {
        ci.offsets.push_back(start[u]);
        ci.labels.push_back(static_cast<int>(lo + v));
      }
      start[u + 1] += start[u];
    }
    ci.order.resize(start.back());
    for (std::size_t i = 0; i < count; ++i)
      if (label[i] >= 0)
        ci.order[start[static_cast<std::size_t>(label[i] - lo)]++] = static_cast<std::uint32_t>(i);
  } else if (hi >= 0) {
    std::vector<std::pair<int, std::uint32_t>> labelled;
    for (std::size_t i = 0; i < count; ++i)
      if (label[i] >= 0) labelled.emplace_back(label[i], static_cast<std::uint32_t>(i));
    std::sort(labelled.begin(), labelled.end());
    for (std::size_t i = 0; i < labelled.size(); ++i) {
      if (i == 0 || labelled[i].first != labelled[i - 1].first) {
        ci.offsets.push_back(static_cast<std::uint32_t>(ci.order.size()));
        ci.labels.push_back(labelled[i].first);
      }
      ci.order.push_back(labelled[i].second);
    }
  }
  for (std::size_t i = 0; i < count; ++i)
    if (label[i] < 0) {
      ci.offsets.push_back(static_cast<std::uint32_t>(ci.order.size()));
      ci.labels.push_back(label[i]);
      ci.order.push_back(static_cast<std::uint32_t>(i));
    }
  ci.offsets.push_back(static_cast<std::uint32_t>(ci.order.size()));
  return ci;
}

}  // namespace rvloss
