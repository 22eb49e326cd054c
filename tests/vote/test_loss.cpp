#include <doctest/doctest.h>

#include <rvloss/vote/loss.hpp>

TEST_CASE("loss: hand-computed value and unit-vector gradient, u(0) = 0") {
  Eigen::MatrixX3d F(2, 3), T(2, 3), FF(2, 3);
  F << 3, 4, 0, 1, 1, 1;
  T << 0, 0, 0, 1, 1, 1;    // |F - T| = 5, 0
  FF << 3, 4, 2, 1, 1, -1;  // |F - FF| = 2, 2
  Eigen::MatrixX3d g;
  const double loss = rvloss::direction_loss(F, T, FF, 2.0, 0.5, &g);
  CHECK(loss == doctest::Approx((2 * 5 + 0.5 * 2 + 2 * 0 + 0.5 * 2) / 2.0));
  CHECK(g.row(0).isApprox(Eigen::RowVector3d(2 * 0.6 / 2, 2 * 0.8 / 2, 0.5 * -1 / 2)));
  CHECK(g.row(1).isApprox(Eigen::RowVector3d(0, 0, 0.5 * 1 / 2)));
  const Eigen::MatrixX3d same = F;
  CHECK(rvloss::direction_loss(F, same, same, 1, 1, &g) == 0);
  CHECK(g.isZero(0));
}
