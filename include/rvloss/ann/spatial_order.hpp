#pragma once
/// \file ann/spatial_order.hpp
/// A spatially coherent order of a cloud's points (Morton order on a 1024^3 grid over the
/// cloud's bounding box), for visiting queries so that consecutive ones lie close together.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/points/traits.hpp"

namespace rvloss {
namespace detail {

/// The 10 low bits of `v` spread to every third bit.
inline std::uint64_t spread_bits(std::uint32_t v) {
  std::uint64_t x = v & 0x3ffu;
  x = (x | (x << 16)) & 0x030000ffull;
  x = (x | (x << 8)) & 0x0300f00full;
  x = (x | (x << 4)) & 0x030c30c3ull;
  x = (x | (x << 2)) & 0x09249249ull;
  return x;
}

}  // namespace detail

/// Row indices of `P` (#P by 3, any finite values) in Morton order of their cells on a 1024^3 grid
/// over the bounding box (cubic cells, so no axis is favoured); points of one cell stay in index
/// order.
template <class Cloud>
std::vector<std::uint32_t> spatial_order(const Cloud& P) {
  const Eigen::Index n = traits::size(P);
  detail::require(static_cast<std::uint64_t>(n) < std::numeric_limits<std::uint32_t>::max(), "P",
                  "too many points: ", n);
  Eigen::Vector3d lo = Eigen::Vector3d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector3d hi = -lo;
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d p = traits::point(P, i).template cast<double>();
    lo = lo.cwiseMin(p);
    hi = hi.cwiseMax(p);
  }
  const double extent = n > 0 ? (hi - lo).maxCoeff() : 0.0;
  // Halved coordinates when the extent overflows (clouds spanning the double range).
  const double f = std::isfinite(extent) ? 1.0 : 0.5;
  const double scale = extent > 0 ? 1023.0 / (hi * f - lo * f).maxCoeff() : 0.0;
  std::vector<std::uint64_t> keyed(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const Eigen::Vector3d c = (traits::point(P, i).template cast<double>() * f - lo * f) * scale;
    std::uint64_t code = 0;
    for (int a = 0; a < 3; ++a) {
      // Cells 0..1023; NaN (0 * inf, for a denormal extent) is cell 0.
      const double cell = c[a] > 0 ? std::min(c[a], 1023.0) : 0.0;
      code |= detail::spread_bits(static_cast<std::uint32_t>(cell)) << a;
    }
    keyed[static_cast<std::size_t>(i)] = code << 32 | static_cast<std::uint64_t>(i);
  }
  std::sort(keyed.begin(), keyed.end());
  std::vector<std::uint32_t> order(keyed.size());
  for (std::size_t k = 0; k < keyed.size(); ++k) order[k] = static_cast<std::uint32_t>(keyed[k]);
  return order;
}

}  // namespace rvloss
