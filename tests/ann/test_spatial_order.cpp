#include <doctest/doctest.h>

#include <algorithm>
#include <cstdint>
#include <numeric>
#include <rvloss/ann/spatial_order.hpp>
#include <vector>

#include "scenes.hpp"

namespace {

/// Morton code of the brute-force definition: bit b of cell axis a goes to bit 3 b + a.
std::uint64_t morton(const Eigen::Vector3d& p, const Eigen::Vector3d& lo, double extent) {
  std::uint64_t code = 0;
  for (int a = 0; a < 3; ++a) {
    const double c = extent > 0 ? (p[a] - lo[a]) * (1023.0 / extent) : 0.0;
    const auto cell = static_cast<std::uint64_t>(std::min(c, 1023.0));
    for (int b = 0; b < 10; ++b) code |= ((cell >> b) & 1u) << (3 * b + a);
  }
  return code;
}

double path_length(const Eigen::MatrixX3d& P, const std::vector<std::uint32_t>& order) {
  double sum = 0;
  for (std::size_t k = 1; k < order.size(); ++k)
    sum += (P.row(order[k]) - P.row(order[k - 1])).norm();
  return sum;
}

}  // namespace

TEST_CASE("spatial_order: a permutation in Morton order, ties in index order") {
  scenes::Rng rng(21);
  for (const double scale : {1e-3, 1.0, 1e5}) {
    Eigen::MatrixX3d P(3000, 3);
    for (Eigen::Index i = 0; i < P.rows(); ++i)
      P.row(i) << scale * rng.uniform(-50, 50), scale * rng.uniform(-50, 50),
          scale * rng.uniform(0, 5);
    P.row(17) = P.row(5);  // a duplicate: same cell, index order
    const auto order = rvloss::spatial_order(P);
    std::vector<std::uint32_t> sorted = order;
    std::sort(sorted.begin(), sorted.end());
    std::vector<std::uint32_t> iota(order.size());
    std::iota(iota.begin(), iota.end(), 0u);
    REQUIRE(sorted == iota);
    const Eigen::Vector3d lo = P.colwise().minCoeff().transpose();
    const double extent = (P.colwise().maxCoeff() - P.colwise().minCoeff()).maxCoeff();
    for (std::size_t k = 1; k < order.size(); ++k) {
      const auto a = morton(P.row(order[k - 1]).transpose(), lo, extent);
      const auto b = morton(P.row(order[k]).transpose(), lo, extent);
      REQUIRE((a < b || (a == b && order[k - 1] < order[k])));
    }
    // Consecutive points are close: far shorter a path than index order on random points.
    CHECK(path_length(P, order) < 0.2 * path_length(P, iota));
  }
}

TEST_CASE("spatial_order: empty, one point, all points equal") {
  CHECK(rvloss::spatial_order(Eigen::MatrixX3d(0, 3)).empty());
  CHECK(rvloss::spatial_order(Eigen::MatrixX3d::Ones(1, 3)) == std::vector<std::uint32_t>{0});
  CHECK(rvloss::spatial_order(Eigen::MatrixX3d::Constant(4, 3, 2.5)) ==
        std::vector<std::uint32_t>{0, 1, 2, 3});
}
