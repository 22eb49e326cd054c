#pragma once
/// \file result.hpp
/// What compute() returns: rvloss::Result (loss, gradient, pseudo labels) and its Timings.

#include <Eigen/Core>
#include <cstddef>

#include "rvloss/points/traits.hpp"

namespace rvloss {

/// Wall-clock seconds spent in each stage (both directions summed), and the number of NN searches.
/// Where two stages run side by side (the tree over P0 beside the backward NN, with several
/// threads), their common time is shared in proportion to the work of each.
struct Timings {
  double trees = 0;            ///< building the KD-trees
  double stage1 = 0;           ///< guided NN queries and their quantization
  double vote1 = 0;            ///< stage-1 histograms, NMS and top-k
  double stage2 = 0;           ///< candidate NN queries and the stage-2 vote
  double free = 0;             ///< free-form NN queries
  double se2 = 0;              ///< the yaw fits of RigidModel::se2, their NN queries included
  double backward_nn = 0;      ///< nn_j = argmin_i |P1_j - (P0_i + F0_i)|
  double loss = 0;             ///< loss and gradient
  double total = 0;            ///< the whole call
  std::size_t nn_queries = 0;  ///< exact NN searches made (guided, stage 2, free form, se2,
                               ///< backward)
};

/// The unweighted terms of the loss, metres: means over the rows of each direction (forward:
/// L0 rows of P0, backward: L1 rows of P1), each summed pairwise in index order
/// (vote/loss.hpp, detail::BlockedSum):
///   rigid0 = mean_i |T0''_i - F0_i|    free0 = mean_i |F0''_i - F0_i|
///   rigid1 = mean_j |T1''_j - F1_j|    free1 = mean_j |F1''_j - F1_j|  (0 when not
///   bidirectional)
/// loss = w_r (rigid0 + rigid1) + w_f (free0 + free1) up to rounding (the loss is summed point by
/// point). The same struct holds the weights of terms_gradient().
struct LossTerms {
  double rigid0 = 0;
  double free0 = 0;
  double rigid1 = 0;
  double free1 = 0;
};

/// Loss, its terms, gradient and pseudo labels. Shapes: L0 = #P0, L1 = #P1; metres.
template <class Scalar>
struct Result {
  Scalar loss = 0;        ///< loss0 + loss1 (loss0 alone when not bidirectional)
  LossTerms terms;        ///< the unweighted terms of the loss, in double
  Points<Scalar> grad;    ///< dloss/dF0, L0 by 3
  Points<Scalar> rigid0;  ///< T0'', L0 by 3 (z = 0)
  Points<Scalar> free0;   ///< F0'', L0 by 3
  Points<Scalar> flow1;   ///< F1 = -F0[nn], L1 by 3 (empty when not bidirectional)
  Points<Scalar> rigid1;  ///< T1'', L1 by 3 (empty when not bidirectional)
  Points<Scalar> free1;   ///< F1'', L1 by 3 (empty when not bidirectional)
  Eigen::VectorXi nn;     ///< nn_j = argmin_i |P1_j - (P0_i + F0_i)|, L1 (empty likewise)
  Timings timings;
};

}  // namespace rvloss
