#pragma once
/// \file vote/loss.hpp
/// The loss of one direction and its gradient, with the pseudo labels held constant:
///   loss = (1/L) sum_i ( w_r |T_i - F_i| + w_f |FF_i - F_i| )
///   dloss/dF_i = (1/L) ( w_r u(F_i - T_i) + w_f u(F_i - FF_i) ),  u(v) = v/|v|, u(0) = 0.

#include <Eigen/Core>
#include <cmath>
#include <limits>

#include "rvloss/points/traits.hpp"

namespace rvloss {

namespace detail {

/// |v|: the square root of the sum of squares, or, where that underflows to 0 for a non-zero v
/// (components below about 1e-162), the same of v scaled by its largest component.
inline double norm(const Eigen::Vector3d& v) {
  const double n = v.norm();
  if (n > 0 || (v.array() == 0).all()) return n;
  const double s = v.cwiseAbs().maxCoeff();
  return s * (v / s).norm();
}

/// w * v / n for a vector v of norm n > 0: (w / n) * v, or, where w / n overflows (a large
/// weight over a tiny n) or n is subnormal (too coarse to divide by), w times the unit vector of
/// v scaled by its largest component.
inline Eigen::Vector3d scaled_unit(double w, double n, const Eigen::Vector3d& v) {
  const double s = w / n;
  if (std::isfinite(s) && n >= std::numeric_limits<double>::min()) return s * v;
  const Eigen::Vector3d u = v / v.cwiseAbs().maxCoeff();
  return (w / u.norm()) * u;
}

}  // namespace detail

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
    const double nr = detail::norm(dr), nf = detail::norm(df);
    sum += w_r * nr + w_f * nf;
    if (grad) {
      Eigen::Vector3d g = Eigen::Vector3d::Zero();
      if (nr > 0) g += detail::scaled_unit(w_r, nr, dr);
      if (nf > 0) g += detail::scaled_unit(w_f, nf, df);
      grad->row(i) = inv_n * g.transpose();
    }
  }
  return sum * inv_n;
}

}  // namespace rvloss
