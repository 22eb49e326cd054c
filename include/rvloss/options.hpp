#pragma once
/// \file options.hpp
/// Options of compute() and refine().

#include <cstddef>
#include <string>

#include "rvloss/errors.hpp"

namespace rvloss {

/// How a cluster's rigid flow is chosen from its stage-2 votes (docs/semantics.md "Selection").
enum class Selection {
  votes,        ///< the bin with most stage-2 votes (the paper's runoff)
  consistency,  ///< the candidate whose own shifted points land most often within its 3 x 3 block
};

/// The motion model of a cluster's rigid flow (docs/semantics.md "Rigid model").
enum class RigidModel {
  translation,  ///< one translation per cluster (the paper's)
  se2,          ///< a translation plus a yaw about the cluster's centroid, fitted and kept only
                ///< when more points support it than the translation
};

/// "votes" or "consistency".
inline const char* to_string(Selection s) {
  return s == Selection::votes ? "votes" : "consistency";
}

/// "translation" or "se2".
inline const char* to_string(RigidModel m) {
  return m == RigidModel::translation ? "translation" : "se2";
}

/// The Selection named `name` ("votes", "consistency"); throws rvloss::invalid_argument
/// ("selection") otherwise.
inline Selection selection_from_string(const std::string& name) {
  if (name == "votes") return Selection::votes;
  if (name == "consistency") return Selection::consistency;
  detail::fail("selection", "must be votes or consistency, got '", name, "'");
}

/// The RigidModel named `name` ("translation", "se2"); throws rvloss::invalid_argument
/// ("rigid_model") otherwise.
inline RigidModel rigid_model_from_string(const std::string& name) {
  if (name == "translation") return RigidModel::translation;
  if (name == "se2") return RigidModel::se2;
  detail::fail("rigid_model", "must be translation or se2, got '", name, "'");
}

/// Settings of the runoff vote and the loss. Defaults are the paper's. Schema<Options>
/// (options_schema.hpp) lists every field with its allowed values and doc: a new field needs a
/// row there, which gives it to every face (checks, Python keywords, command lines).
struct Options {
  double voting_step = 0.01;                         ///< bin size delta in metres (> 0)
  int k = 10;                                        ///< stage-1 candidates per cluster (>= 1)
  Selection selection = Selection::votes;            ///< how the rigid flow is selected
  RigidModel rigid_model = RigidModel::translation;  ///< translation or translation + yaw
  double yaw_step = 0.005;                           ///< se2: yaw bin in radians (finite, > 0)
  double se2_gate = 0.5;      ///< se2: inlier radius of the yaw fit in metres (finite, > 0)
  int se2_iterations = 10;    ///< se2: most fit updates per cluster (>= 1)
  bool bidirectional = true;  ///< add the backward term P1 -> P0
  double rigid_weight = 1.0;  ///< w_r, weight of |T - F| (finite, >= 0)
  double free_weight = 1.0;   ///< w_f, weight of |FF - F| (finite, >= 0)
  int num_threads = 0;        ///< worker threads, 0 = all cores; results do not depend on it
  /// Most stage-2 votes (sum over clusters of size x k_eff) one runoff vote may take: about 12
  /// bytes and one NN search each. A call that needs more throws rvloss::invalid_argument("k")
  /// before it allocates them (docs/semantics.md, "Magnitudes, precision and memory").
  std::size_t max_votes = std::size_t{1} << 24;
};

}  // namespace rvloss
