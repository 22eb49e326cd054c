#pragma once
/// \file vote/loss.hpp
/// The loss of one direction and its gradient, with the pseudo labels held constant:
///   loss = (1/L) sum_i ( w_r |T_i - F_i| + w_f |FF_i - F_i| )
///   dloss/dF_i = (1/L) ( w_r u(F_i - T_i) + w_f u(F_i - FF_i) ),  u(v) = v/|v|, u(0) = 0.

#include <Eigen/Core>

#include "rvloss/points/traits.hpp"

namespace rvloss {

/// Loss of flow `F` (#P by 3) against rigid `T` and free-form `FF` pseudo labels (#P by 3).
/// If `grad` is given it is resized to #P by 3 and receives dloss/dF. Sums run in index
/// order in double, so the value does not depend on threads.
template <class CloudF, class Scalar>
double direction_loss(const CloudF& F, const Points<Scalar>& T, const Points<Scalar>& FF,
                      double w_r, double w_f, Eigen::MatrixX3d* grad = nullptr) {
  const Eigen::Index n = traits::size(F);
  if (grad) grad->resize(n, 3);
  const double inv_n = n > 0 ? 1.0 / static_cast<double>(n) : 0.0;
  double sum = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d f = traits::point(F, i).template cast<double>();
    const Eigen::Vector3d dr = f - T.row(i).transpose().template cast<double>();
    const Eigen::Vector3d df = f - FF.row(i).transpose().template cast<double>();
    const double nr = dr.norm(), nf = df.norm();
    sum += w_r * nr + w_f * nf;
    if (grad) {
      Eigen::Vector3d g = Eigen::Vector3d::Zero();
      if (nr > 0) g += (w_r / nr) * dr;
      if (nf > 0) g += (w_f / nf) * df;
      grad->row(i) = inv_n * g.transpose();
    }
  }
  return sum * inv_n;
}

}  // namespace rvloss
