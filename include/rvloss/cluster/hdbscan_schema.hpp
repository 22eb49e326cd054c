#pragma once
/// \file cluster/hdbscan_schema.hpp
/// Schema<HdbscanOptions>: the settings of rvloss::hdbscan() as options_schema.hpp rows, and
/// the named presets of their defaults (hdbscan_preset()).

#include <string>

#include "rvloss/cluster/hdbscan.hpp"
#include "rvloss/options_schema.hpp"

namespace rvloss {

inline constexpr Choice<ClusterSelection> kClusterSelectionChoices[] = {
    {"eom", ClusterSelection::eom}, {"leaf", ClusterSelection::leaf}};

/// The settings of rvloss::hdbscan(); defaults are HdbscanOptions{}'s (the package's).
template <>
struct Schema<HdbscanOptions> {
  static constexpr auto fields = std::make_tuple(
      field("min_cluster_size", &HdbscanOptions::min_cluster_size, at_least(2),
            "Smallest group of points that is a cluster."),
      field("min_samples", &HdbscanOptions::min_samples, at_least(0),
            "Neighbourhood size of the core distance; unset (0, Python None) = "
            "min_cluster_size, clamped to #points - 1.",
            true),
      field("cluster_selection_epsilon", &HdbscanOptions::cluster_selection_epsilon, at_least(0),
            "Distance (metres) below which clusters are not split; 0 = off."),
      field("alpha", &HdbscanOptions::alpha, above(0), "Distance scaling of mutual reachability."),
      field("cluster_selection_method", &HdbscanOptions::cluster_selection_method,
            kClusterSelectionChoices,
            "'eom' (excess of mass) or 'leaf' (the condensed tree's leaves)."),
      field("allow_single_cluster", &HdbscanOptions::allow_single_cluster, any_value(),
            "Let excess of mass return the whole cloud as one cluster."),
      field("num_threads", &HdbscanOptions::num_threads, at_least(0),
            "Worker threads, 0 = all cores; the result does not depend on it."));
};

/// The names of the HdbscanOptions presets: "default" (HdbscanOptions{}), "opensceneflow"
/// (HdbscanOptions::opensceneflow(), SeFlow's preprocessing) and "opensceneflow_cluster"
/// (HdbscanOptions::opensceneflow_cluster()).
inline constexpr const char* kHdbscanPresets[] = {"default", "opensceneflow",
                                                  "opensceneflow_cluster"};

/// The preset called `name` (kHdbscanPresets); throws rvloss::invalid_argument("preset").
inline HdbscanOptions hdbscan_preset(const std::string& name) {
  if (name == "default") return HdbscanOptions{};
  if (name == "opensceneflow") return HdbscanOptions::opensceneflow();
  if (name == "opensceneflow_cluster") return HdbscanOptions::opensceneflow_cluster();
  detail::fail("preset", "must be default, opensceneflow or opensceneflow_cluster, got '", name,
               "'");
}

}  // namespace rvloss
