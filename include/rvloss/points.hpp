#pragma once
/// \file points.hpp
/// Point-cloud views. Algorithms touch clouds only through `traits::size(cloud)` and
/// `traits::point(cloud, i)`, so any type with a `traits::Traits` specialization works.
/// Provided: Eigen `#P by 3` dense expressions (row- or column-major, float or double, `Map`,
/// `Ref`, blocks) and `std::vector` of Eigen 3-vectors.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <limits>
#include <type_traits>
#include <vector>

#include "rvloss/errors.hpp"

namespace rvloss {
namespace traits {

/// Specialize for a cloud type `T`:
///   using scalar_type = ...;                                   // float or double
///   static Eigen::Index size(const T&);                       // #P
///   static Eigen::Matrix<scalar_type, 3, 1> point(const T&, Eigen::Index i);
///   static Eigen::Index dims(const T&);                       // must be 3
template <class T, class Enable = void>
struct Traits;

template <class T>
struct Traits<T, std::enable_if_t<std::is_base_of<Eigen::DenseBase<T>, T>::value>> {
  using scalar_type = typename T::Scalar;
  static Eigen::Index size(const T& m) { return m.rows(); }
  static Eigen::Index dims(const T& m) { return m.cols(); }
  static Eigen::Matrix<scalar_type, 3, 1> point(const T& m, Eigen::Index i) {
    return {m(i, 0), m(i, 1), m(i, 2)};
  }
};

template <class S, int Opt, class Alloc>
struct Traits<std::vector<Eigen::Matrix<S, 3, 1, Opt, 3, 1>, Alloc>> {
  using scalar_type = S;
  using cloud_type = std::vector<Eigen::Matrix<S, 3, 1, Opt, 3, 1>, Alloc>;
  static Eigen::Index size(const cloud_type& v) { return static_cast<Eigen::Index>(v.size()); }
  static Eigen::Index dims(const cloud_type&) { return 3; }
  static Eigen::Matrix<S, 3, 1> point(const cloud_type& v, Eigen::Index i) {
    return v[static_cast<std::size_t>(i)];
  }
};

template <class T>
using scalar_t = typename Traits<T>::scalar_type;

template <class T>
Eigen::Index size(const T& cloud) {
  return Traits<T>::size(cloud);
}

template <class T>
Eigen::Matrix<scalar_t<T>, 3, 1> point(const T& cloud, Eigen::Index i) {
  return Traits<T>::point(cloud, i);
}

template <class T>
Eigen::Index dims(const T& cloud) {
  return Traits<T>::dims(cloud);
}

}  // namespace traits

/// `#P by 3` matrix of the library's outputs (column-major, like Eigen's default).
template <class Scalar>
using Points = Eigen::Matrix<Scalar, Eigen::Dynamic, 3>;

namespace detail {

/// Checks that `cloud` is `#P by 3` with finite coordinates; `rows` >= 0 also fixes #P.
/// Returns the largest |coordinate| (0 for an empty cloud).
template <class Cloud>
double check_cloud(const Cloud& cloud, const char* name, Eigen::Index rows = -1,
                   const char* rows_of = nullptr) {
  require(traits::dims(cloud) == 3, name, "expected 3 columns, got ", traits::dims(cloud));
  const Eigen::Index n = traits::size(cloud);
  if (rows >= 0) require(n == rows, name, "has ", n, " rows but ", rows_of, " has ", rows);
  double largest = 0;
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto p = traits::point(cloud, i);
    require(std::isfinite(p.x()) && std::isfinite(p.y()) && std::isfinite(p.z()), name,
            "non-finite value in row ", i);
    for (int a = 0; a < 3; ++a) largest = std::max(largest, std::abs(static_cast<double>(p[a])));
  }
  return largest;
}

/// "float" or "double".
template <class Scalar>
const char* scalar_name() {
  return std::is_same<Scalar, float>::value ? "float" : "double";
}

/// Largest |coordinate| of points and flows that searches in `Scalar` arithmetic accept:
/// 2^60 (1.2e18) for float, 2^508 (8.4e152) for double. Below it the squared distance between
/// any two points made of them (a point plus a flow or motion: up to 7 times the limit per
/// axis) stays finite.
template <class Scalar>
double coordinate_limit() {
  return std::ldexp(1.0, std::numeric_limits<Scalar>::max_exponent / 2 - 4);
}

/// Checks `largest` (a cloud's largest |coordinate|) against coordinate_limit<Scalar>().
template <class Scalar>
void check_magnitude(double largest, const char* name) {
  require(largest <= coordinate_limit<Scalar>(), name, "coordinates up to ", largest,
          " exceed the limit of ", coordinate_limit<Scalar>(), " for ", scalar_name<Scalar>(),
          " (squared distances would overflow)");
}

}  // namespace detail
}  // namespace rvloss
