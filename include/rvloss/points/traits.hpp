#pragma once
/// \file points/traits.hpp
/// Point-cloud views. Algorithms touch clouds only through `traits::size(cloud)` and
/// `traits::point(cloud, i)`, so any type with a `traits::Traits` specialization works.
/// Provided: Eigen `#P by 3` dense expressions (row- or column-major, float or double, `Map`,
/// `Ref`, blocks) and `std::vector` of Eigen 3-vectors.

#include <Eigen/Core>
#include <cstddef>
#include <type_traits>
#include <vector>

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

}  // namespace rvloss
