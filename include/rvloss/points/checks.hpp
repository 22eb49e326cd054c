#pragma once
/// \file points/checks.hpp
/// Input checks of point clouds: shape, finite coordinates, and magnitudes that the searches'
/// arithmetic in float or double can take.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <type_traits>

#include "rvloss/errors.hpp"
#include "rvloss/points/traits.hpp"

namespace rvloss {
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
