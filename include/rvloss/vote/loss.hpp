#pragma once
/// \file vote/loss.hpp
/// The loss of one direction, its unweighted terms and its gradient, with the pseudo labels
/// held constant:
///   loss = (1/L) sum_i ( w_r |T_i - F_i| + w_f |FF_i - F_i| )
///   rigid = (1/L) sum_i |T_i - F_i|,  free = (1/L) sum_i |FF_i - F_i|
///   dloss/dF_i = (1/L) ( w_r u(F_i - T_i) + w_f u(F_i - FF_i) ),  u(v) = v/|v|, u(0) = 0.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <vector>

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

/// The gradient row of one point: (w_r / |dr|) dr + (w_f / |df|) df, a part left out where its
/// norm or its weight is 0.
inline Eigen::Vector3d gradient_row(double w_r, double nr, const Eigen::Vector3d& dr, double w_f,
                                    double nf, const Eigen::Vector3d& df) {
  Eigen::Vector3d g = Eigen::Vector3d::Zero();
  if (nr > 0 && w_r != 0) g += scaled_unit(w_r, nr, dr);
  if (nf > 0 && w_f != 0) g += scaled_unit(w_f, nf, df);
  return g;
}

/// Sum of x[0..n) summed pairwise: halves (split at a multiple of 8) down to 128 values, then
/// 8 interleaved partial sums added as ((0+1)+(2+3))+((4+5)+(6+7)), then the rest in order.
inline double pairwise_sum(const double* x, std::size_t n) {
  if (n < 8) {
    double s = 0;
    for (std::size_t i = 0; i < n; ++i) s += x[i];
    return s;
  }
  if (n <= 128) {
    double r[8];
    for (std::size_t j = 0; j < 8; ++j) r[j] = x[j];
    std::size_t i = 8;
    for (; i < n - n % 8; i += 8)
      for (std::size_t j = 0; j < 8; ++j) r[j] += x[i + j];
    double s = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
    for (; i < n; ++i) s += x[i];
    return s;
  }
  std::size_t half = n / 2;
  half -= half % 8;
  return pairwise_sum(x, half) + pairwise_sum(x + half, n - half);
}

/// A sum of values pushed in order, in blocks of 8192 added in order, each summed by
/// pairwise_sum(): numpy's order of float64 `add.reduce` over a contiguous array, so a term's
/// mean equals numpy's `norms.mean()` to the bit. Keeps one block (64 KiB) at most.
class BlockedSum {
 public:
  static constexpr std::size_t kBlock = 8192;
  explicit BlockedSum(std::size_t n) { block_.reserve(std::min(n, kBlock)); }
  void push(double v) {
    block_.push_back(v);
    if (block_.size() == kBlock) flush();
  }
  double total() {
    flush();
    return total_;
  }

 private:
  void flush() {
    if (!block_.empty()) total_ += pairwise_sum(block_.data(), block_.size());
    block_.clear();
  }
  std::vector<double> block_;
  double total_ = 0;
};

}  // namespace detail

/// The unweighted terms of one direction: the means over its L rows of |T - F| (rigid) and of
/// |FF - F| (free), metres. Summed pairwise (detail::BlockedSum), in index order.
struct DirectionTerms {
  double rigid = 0;
  double free = 0;
};

/// Loss of flow `F` (#P by 3) against rigid `T` and free-form `FF` pseudo labels (#P by 3).
/// If `grad` is given it is resized to #P by 3 and receives dloss/dF. Sums run in index
/// order in double, so the value does not depend on threads. If `terms` is given it receives
/// the unweighted terms (the loss is w_r rigid + w_f free up to rounding: it is summed point by
/// point).
template <class CloudF, class Scalar>
double direction_loss(const CloudF& F, const Points<Scalar>& T, const Points<Scalar>& FF,
                      double w_r, double w_f, Eigen::MatrixX3d* grad = nullptr,
                      DirectionTerms* terms = nullptr) {
  const Eigen::Index n = traits::size(F);
  if (grad) grad->resize(n, 3);
  const double inv_n = n > 0 ? 1.0 / static_cast<double>(n) : 0.0;
  double sum = 0;
  const std::size_t blocks = terms ? static_cast<std::size_t>(n) : 0;
  detail::BlockedSum rigid(blocks), free(blocks);
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d f = traits::point(F, i).template cast<double>();
    const Eigen::Vector3d dr = f - T.row(i).transpose().template cast<double>();
    const Eigen::Vector3d df = f - FF.row(i).transpose().template cast<double>();
    const double nr = detail::norm(dr), nf = detail::norm(df);
    sum += w_r * nr + w_f * nf;
    if (terms) {
      rigid.push(nr);
      free.push(nf);
    }
    if (grad) {
      Eigen::Vector3d g = Eigen::Vector3d::Zero();
      if (nr > 0) g += detail::scaled_unit(w_r, nr, dr);
      if (nf > 0) g += detail::scaled_unit(w_f, nf, df);
      grad->row(i) = inv_n * g.transpose();
    }
  }
  if (terms && n > 0) {
    const auto count = static_cast<double>(n);  // a division, as numpy's mean
    *terms = {rigid.total() / count, free.total() / count};
  } else if (terms) {
    *terms = {};
  }
  return sum * inv_n;
}

/// Gradient of the weighted terms g_r rigid + g_f free of one direction with respect to `F`
/// (#P by 3), the pseudo labels `T`, `FF` held fixed: row i is
/// (1/L) ( g_r u(F_i - T_i) + g_f u(F_i - FF_i) ), a part left out where its weight is 0.
/// Row i of `grad` (#P by 3, or more rows when `rows` maps them) receives it at rows[i] with
/// `sign` (+1 or -1) added to what is there; without `rows` rows are i and grad is resized and
/// set.
template <class CloudF, class CloudT, class CloudFF>
void direction_terms_gradient(const CloudF& F, const CloudT& T, const CloudFF& FF, double g_r,
                              double g_f, Eigen::MatrixX3d& grad, const int* rows = nullptr,
                              double sign = 1) {
  const Eigen::Index n = traits::size(F);
  if (!rows) grad.setZero(n, 3);
  const double inv_n = n > 0 ? 1.0 / static_cast<double>(n) : 0.0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d f = traits::point(F, i).template cast<double>();
    const Eigen::Vector3d dr = f - traits::point(T, i).template cast<double>();
    const Eigen::Vector3d df = f - traits::point(FF, i).template cast<double>();
    const Eigen::Vector3d g =
        detail::gradient_row(g_r, detail::norm(dr), dr, g_f, detail::norm(df), df);
    if (!rows) {
      grad.row(i) = (g * inv_n).transpose();
    } else if (sign < 0) {
      grad.row(rows[i]) -= (g * inv_n).transpose();
    } else {
      grad.row(rows[i]) += (g * inv_n).transpose();
    }
  }
}

}  // namespace rvloss
