#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <rvloss/compute.hpp>
#include <rvloss/vote/loss.hpp>
#include <vector>

#include "scenes.hpp"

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

TEST_CASE("loss: the terms are the means of the norms, summed pairwise in numpy's order") {
  Eigen::MatrixX3d F(2, 3), T(2, 3), FF(2, 3);
  F << 3, 4, 0, 1, 1, 1;
  T << 0, 0, 0, 1, 1, 1;
  FF << 3, 4, 2, 1, 1, -1;
  rvloss::DirectionTerms t;
  const double loss = rvloss::direction_loss(F, T, FF, 2.0, 0.5, nullptr, &t);
  CHECK(t.rigid == 2.5);
  CHECK(t.free == 2.0);
  CHECK(loss == doctest::Approx(2.0 * t.rigid + 0.5 * t.free));
  // The blocked pairwise order: against a direct transcription for sizes around its cut-offs.
  for (std::size_t n : {0, 1, 7, 8, 9, 127, 128, 129, 136, 1000, 8191, 8192, 8193, 20000}) {
    std::vector<double> x(n);
    for (std::size_t i = 0; i < n; ++i) x[i] = std::sqrt(static_cast<double>(i % 97) + 0.1);
    rvloss::detail::BlockedSum s(n);
    double expect = 0;
    for (std::size_t b = 0; b < n; b += 8192)
      expect += rvloss::detail::pairwise_sum(x.data() + b, std::min<std::size_t>(8192, n - b));
    for (double v : x) s.push(v);
    CHECK(s.total() == expect);
    double plain = 0;
    for (double v : x) plain += v;
    CHECK(expect == doctest::Approx(plain).epsilon(1e-13));
  }
  // pairwise_sum itself: 9 values = 8 partial sums then the 9th; 136 = halves of 64 and 72.
  std::vector<double> x(136);
  for (std::size_t i = 0; i < x.size(); ++i) x[i] = 1.0 / static_cast<double>(i + 1);
  const double* p = x.data();
  CHECK(rvloss::detail::pairwise_sum(p, 9) ==
        ((p[0] + p[1]) + (p[2] + p[3])) + ((p[4] + p[5]) + (p[6] + p[7])) + p[8]);
  CHECK(rvloss::detail::pairwise_sum(p, 136) ==
        rvloss::detail::pairwise_sum(p, 64) + rvloss::detail::pairwise_sum(p + 64, 72));
}

TEST_CASE(
    "loss: terms_gradient() is the loss's gradient with the loss's weights, and each term's") {
  const auto s = scenes::random_scene(5, 3, 40, 35, 0.2);
  rvloss::Options opt;
  opt.rigid_weight = 0.7;
  opt.free_weight = 1.3;
  const auto r = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  const rvloss::LossTerms w{0.7, 1.3, 0.7, 1.3};
  const Eigen::MatrixX3d g =
      rvloss::terms_gradient(s.F0, r.rigid0, r.free0, r.flow1, r.rigid1, r.free1, r.nn, w);
  CHECK(g == r.grad);  // double clouds: Result::grad is the same double gradient
  CHECK(r.loss == doctest::Approx(0.7 * (r.terms.rigid0 + r.terms.rigid1) +
                                  1.3 * (r.terms.free0 + r.terms.free1))
                      .epsilon(1e-14));
  // Each term alone: its value against its labels, its gradient against central differences
  // with the labels held fixed (no residual is near 0 on this scene at this step).
  const auto term = [&](const Eigen::MatrixX3d& F, int which) {
    const Eigen::MatrixX3d F1 = -F(r.nn, Eigen::all);
    rvloss::DirectionTerms t0, t1;
    rvloss::direction_loss(F, r.rigid0, r.free0, 1, 1, nullptr, &t0);
    rvloss::direction_loss(F1, r.rigid1, r.free1, 1, 1, nullptr, &t1);
    const double v[4] = {t0.rigid, t0.free, t1.rigid, t1.free};
    return v[which];
  };
  const double values[4] = {r.terms.rigid0, r.terms.free0, r.terms.rigid1, r.terms.free1};
  for (int which = 0; which < 4; ++which) {
    INFO(which);
    CHECK(term(s.F0, which) == values[which]);
    rvloss::LossTerms one;
    (which == 0 ? one.rigid0 : which == 1 ? one.free0 : which == 2 ? one.rigid1 : one.free1) = 1;
    const Eigen::MatrixX3d gt =
        rvloss::terms_gradient(s.F0, r.rigid0, r.free0, r.flow1, r.rigid1, r.free1, r.nn, one);
    const double h = 1e-6;
    for (Eigen::Index i = 0; i < s.F0.rows(); i += 7)
      for (Eigen::Index c = 0; c < 3; ++c) {
        Eigen::MatrixX3d a = s.F0, b = s.F0;
        a(i, c) += h;
        b(i, c) -= h;
        CHECK(
            gt(i, c) ==
            doctest::Approx((term(a, which) - term(b, which)) / (2 * h)).epsilon(1e-5).scale(1e-9));
      }
  }
  const rvloss::Points<double> short0 = r.rigid0.topRows(3);
  CHECK_THROWS_AS(
      rvloss::terms_gradient(s.F0, short0, r.free0, r.flow1, r.rigid1, r.free1, r.nn, w),
      rvloss::invalid_argument);
  Eigen::VectorXi bad = r.nn;
  bad[0] = static_cast<int>(s.F0.rows());
  CHECK_THROWS_AS(
      rvloss::terms_gradient(s.F0, r.rigid0, r.free0, r.flow1, r.rigid1, r.free1, bad, w),
      rvloss::invalid_argument);
}
