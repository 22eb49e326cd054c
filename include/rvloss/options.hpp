#pragma once
/// \file options.hpp
/// Options of compute() and refine().

#include <cstddef>

namespace rvloss {

/// Settings of the runoff vote and the loss. Defaults are the paper's.
struct Options {
  double voting_step = 0.01;  ///< bin size delta in metres (> 0)
  int k = 10;                 ///< stage-1 candidates per cluster (>= 1)
  bool bidirectional = true;  ///< add the backward term P1 -> P0
  double rigid_weight = 1.0;  ///< w_r, weight of |T - F| (finite, >= 0)
  double free_weight = 1.0;   ///< w_f, weight of |FF - F| (finite, >= 0)
  int num_threads = 0;        ///< worker threads, 0 = all cores; results do not depend on it
  /// Most stage-2 votes (sum over clusters of size x k_eff) one runoff vote may take: about 12
  /// bytes and one NN search each. A call that needs more throws rvloss::invalid_argument("k")
  /// before it allocates them (docs/semantics.md, "Magnitudes, precision and memory").
  std::size_t max_votes = std::size_t{1} << 24;
};

/// Wall-clock seconds spent in each stage (both directions summed), and the number of NN searches.
/// Where two stages run side by side (the tree over P0 beside the backward NN, with several
/// threads), their common time is shared in proportion to the work of each.
struct Timings {
  double trees = 0;            ///< building the KD-trees
  double stage1 = 0;           ///< guided NN queries and their quantization
  double vote1 = 0;            ///< stage-1 histograms, NMS and top-k
  double stage2 = 0;           ///< candidate NN queries and the stage-2 vote
  double free = 0;             ///< free-form NN queries
  double backward_nn = 0;      ///< nn_j = argmin_i |P1_j - (P0_i + F0_i)|
  double loss = 0;             ///< loss and gradient
  double total = 0;            ///< the whole call
  std::size_t nn_queries = 0;  ///< exact NN searches made (guided, stage 2, free form, backward)
};

}  // namespace rvloss
