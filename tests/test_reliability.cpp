// Regression tests of issue 16's findings in the library (each failed before its fix), and
// of the limits that fixed them (docs/semantics.md, "Errors").

#include <doctest/doctest.h>

#include <Eigen/Core>
#include <chrono>
#include <cmath>
#include <limits>
#include <rvloss/ann/spatial_order.hpp>
#include <rvloss/cluster/dbscan.hpp>
#include <rvloss/cluster/hdbscan.hpp>
#include <rvloss/compute.hpp>
#include <rvloss/refine.hpp>
#include <rvloss/workspace.hpp>
#include <string>
#include <vector>

#include "scenes.hpp"

namespace {

using Cloudf = Eigen::Matrix<float, Eigen::Dynamic, 3>;

/// The argument an rvloss::invalid_argument thrown by `fn` names ("" if none is thrown).
template <class Fn>
std::string refused_argument(Fn&& fn) {
  try {
    fn();
  } catch (const rvloss::invalid_argument& e) {
    return e.argument();
  }
  return "";
}

/// Brute-force nearest neighbour in the arithmetic of `Scalar`, ties to the smallest index.
template <class Scalar>
Eigen::Index brute_nn(const Eigen::Matrix<Scalar, Eigen::Dynamic, 3>& Q,
                      const Eigen::Matrix<Scalar, 3, 1>& q) {
  Eigen::Index best = 0;
  Scalar bd = std::numeric_limits<Scalar>::infinity();
  for (Eigen::Index j = 0; j < Q.rows(); ++j) {
    const Scalar dx = q[0] - Q(j, 0), dy = q[1] - Q(j, 1), dz = q[2] - Q(j, 2);
    const Scalar d = dx * dx + dy * dy + dz * dz;
    if (d < bd) bd = d, best = j;
  }
  return best;
}

bool is_permutation_of_rows(std::vector<std::uint32_t> order, std::size_t n) {
  if (order.size() != n) return false;
  std::sort(order.begin(), order.end());
  for (std::size_t i = 0; i < n; ++i)
    if (order[i] != i) return false;
  return true;
}

}  // namespace

TEST_CASE("reliability: finding 1: hdbscan refuses clouds whose squared distances overflow") {
  // (2e154)^2 overflows double: the core-distance search used to keep only the point itself
  // and read past the end of its neighbour list (heap-buffer-overflow).
  Eigen::MatrixX3d P = Eigen::MatrixX3d::Zero(2, 3);
  P(1, 0) = 2e154;
  rvloss::HdbscanOptions h;
  h.min_cluster_size = 2;
  CHECK(refused_argument([&] { rvloss::hdbscan(P, h); }) == "points");
  P(1, 0) = -2e154;
  CHECK(refused_argument([&] { rvloss::hdbscan(P, h); }) == "points");
  // Up to the documented limit, 2^508 (8.4e152) per coordinate, the distances are finite.
  P.setZero();
  P(1, 0) = std::ldexp(1.0, 508);
  P(0, 2) = -std::ldexp(1.0, 508);
  const Eigen::VectorXi labels = rvloss::hdbscan(P, h);
  CHECK(labels.size() == 2);
  // dbscan: the same limit per scalar type (2^60 for float), and eps^2 beyond the float range
  // (once a float-cast-overflow) simply reaches every point.
  Cloudf F = Cloudf::Zero(3, 3);
  F(1, 0) = 1e30f;
  CHECK(refused_argument([&] { rvloss::dbscan(F, 1.0, 1); }) == "points");
  F(1, 0) = 1e17f;
  F(2, 1) = -1e17f;
  CHECK(rvloss::dbscan(F, 1e30, 3) == Eigen::VectorXi::Zero(3));
  CHECK(rvloss::dbscan(F, 1.0, 2) == Eigen::VectorXi::Constant(3, -1));
}

TEST_CASE("reliability: finding 2: float P0 + F0 beyond the float range is refused") {
  // P0 and F0 near 3e38 are finite but their sum is +inf: the tree over P0 + F0 got NaN box
  // distances and the backward nn was wrong for 18 of 40 points.
  const int n = 40;
  scenes::Rng rng(7);
  Cloudf P0(n, 3), P1(n, 3), F0(n, 3);
  for (int i = 0; i < n; ++i) {
    P0.row(i) << float(rng.uniform(1.5e38, 3e38)), float(rng.uniform(-1e38, 1e38)), 0.f;
    F0.row(i) << float(rng.uniform(1.5e38, 3e38)), float(rng.uniform(-1e38, 1e38)), 0.f;
    P1.row(i) << float(rng.uniform(1.5e38, 3e38)), float(rng.uniform(-1e38, 1e38)), 0.f;
  }
  const Eigen::VectorXi c = Eigen::VectorXi::Constant(n, -1);
  rvloss::Options opt;
  opt.voting_step = 1e30;  // passes the key-range check
  CHECK(refused_argument([&] { rvloss::compute(P0, P1, F0, c, c, opt); }) == "P0");
  CHECK(refused_argument([&] { rvloss::refine(P0, P1, F0, c, opt); }) == "P0");
  // Clouds within the limit (2^60 for float) but flows that carry them past it.
  P0 /= 1e21f;
  P1 /= 1e21f;
  CHECK(refused_argument([&] { rvloss::compute(P0, P1, F0, c, c, opt); }) == "F0");
  // Within the limits the backward nn is the exact nearest neighbour in float arithmetic.
  F0 /= 1e21f;
  opt.voting_step = 1e12;
  const auto r = rvloss::compute(P0, P1, F0, c, c, opt);
  const Cloudf warped = P0 + F0;
  for (int j = 0; j < n; ++j) REQUIRE(r.nn[j] == brute_nn<float>(warped, P1.row(j).transpose()));
  CHECK(std::isfinite(r.loss));
}

TEST_CASE("reliability: finding 3: refine() with z = +-1e308 is refused, spatial_order copes") {
  // The key-range check looked at x and y only, and spatial_order converted NaN to uint32.
  Eigen::MatrixX3d P0 = Eigen::MatrixX3d::Zero(4, 3);
  P0(1, 2) = 1e308;
  P0(2, 2) = -1e308;
  P0(3, 0) = 1;
  const Eigen::MatrixX3d F0 = Eigen::MatrixX3d::Zero(4, 3);
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(4);
  CHECK(refused_argument([&] { rvloss::refine(P0, P0, F0, c); }) == "P0");
  // spatial_order on its own accepts any finite cloud, even one spanning the double range.
  Eigen::MatrixX3d Q(5, 3);
  const double big = std::numeric_limits<double>::max();
  Q << 0, 0, big, 0, 0, -big, big, -big, 0, 1, 2, 3, 5e-324, 0, 0;
  CHECK(is_permutation_of_rows(rvloss::spatial_order(Q), 5));
  CHECK(is_permutation_of_rows(rvloss::spatial_order(P0), 4));
}

TEST_CASE("reliability: finding 4: a stage-2 vote beyond max_votes is refused before it runs") {
  // One cluster of 4500 points whose guided motions scatter: about 4500 candidates per point,
  // 2e7 votes (k = 1e6 on 20 k points once took 90 s and 8.9 GB; 50 k points ran out of memory).
  const int n = 4500;
  scenes::Rng rng(11);
  Eigen::MatrixX3d P0(n, 3), P1(n, 3), F0(n, 3);
  for (int i = 0; i < n; ++i) {
    P0.row(i) << rng.uniform(0, 50), rng.uniform(0, 50), 0;
    P1.row(i) << rng.uniform(0, 50), rng.uniform(0, 50), 0;
    F0.row(i) << rng.uniform(-20, 20), rng.uniform(-20, 20), 0;
  }
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(n);
  rvloss::Options opt;
  opt.k = 1000000;
  opt.bidirectional = false;
  const auto start = std::chrono::steady_clock::now();
  CHECK(refused_argument([&] { rvloss::refine(P0, P1, F0, c, opt); }) == "k");
  CHECK(refused_argument([&] { rvloss::compute(P0, P1, F0, c, c, opt); }) == "k");
  rvloss::Workspace<double> ws;
  CHECK(refused_argument([&] { ws.compute(P0, P1, F0, c, c, opt); }) == "k");
  // Refused after stage 1 (n NN searches), not after 2e7.
  CHECK(std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count() < 20);
}

TEST_CASE("reliability: finding 5: float clouds too far out for the step, double near 1e300") {
  // A box moving by (0.5, 0.2) at 1e6 m lost up to 7 cm of rigid flow to float rounding
  // (spacing 0.0625 m there); double clouds at +-1e300 with step 1e299 gave loss = inf.
  const auto box = scenes::translated_box(300, 3, Eigen::RowVector3d(0.5, 0.2, 0));
  const Eigen::MatrixX3d G =
      Eigen::MatrixX3d::Zero(300, 3).rowwise() + Eigen::RowVector3d(0.48, 0.21, 0);
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(300);
  const Eigen::RowVector3d far(1e6, -1e6, 0);
  const Cloudf P0 = (box.P.rowwise() + far).cast<float>(),
               P1 = (box.Q.rowwise() + far).cast<float>();
  const Cloudf Gf = G.cast<float>();
  CHECK(refused_argument([&] { rvloss::refine(P0, P1, Gf, c); }) == "voting_step");
  CHECK(refused_argument([&] { rvloss::compute(P0, P1, Gf, c, c); }) == "voting_step");
  // A step of 8 float spacings (0.5 m at 1e6 m) is accepted.
  rvloss::Options coarse;
  coarse.voting_step = 0.5;
  CHECK_NOTHROW(rvloss::refine(P0, P1, Gf, c, coarse));
  // At 8 km the float spacing (1e-3 m) is below step / 8: accepted, and the rigid flow is the
  // true motion to the step.
  const Eigen::RowVector3d near(8000, 3000, 0);
  const Cloudf N0 = (box.P.rowwise() + near).cast<float>(),
               N1 = (box.Q.rowwise() + near).cast<float>();
  const auto r = rvloss::refine(N0, N1, Gf, c);
  for (int i = 0; i < 300; ++i)
    REQUIRE((r.rigid.row(i).cast<double>() - Eigen::RowVector3d(0.5, 0.2, 0)).norm() < 0.011);
  // Double clouds at +-1e300: refused (2^508 limit), instead of loss = inf.
  Eigen::MatrixX3d D0 = Eigen::MatrixX3d::Zero(2, 3), D1 = D0, DF = D0;
  D0(0, 0) = 1e300;
  D0(1, 0) = -1e300;
  D1(0, 1) = 1e300;
  D1(1, 1) = -1e300;
  const Eigen::VectorXi c2 = Eigen::VectorXi::Constant(2, -1);
  rvloss::Options huge;
  huge.voting_step = 1e299;
  CHECK(refused_argument([&] { rvloss::compute(D0, D1, DF, c2, c2, huge); }) == "P0");
  // Huge weights whose loss would overflow the scalar type are refused too.
  rvloss::Options heavy;
  heavy.rigid_weight = 1e300;
  const auto s = scenes::random_scene(2, 2, 20, 10, 0.05);
  const Cloudf S0 = s.P0.cast<float>(), S1 = s.P1.cast<float>(), SF = s.F0.cast<float>();
  CHECK(refused_argument([&] { rvloss::compute(S0, S1, SF, s.c0, s.c1, heavy); }) ==
        "rigid_weight");
}

TEST_CASE("reliability: max_votes bounds the stage-2 vote exactly, and huge thread counts") {
  const auto s = scenes::random_scene(5, 3, 30, 20, 0.05);
  rvloss::Options opt;
  opt.bidirectional = false;
  const auto ref = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
  // The votes of this call: sum over clusters of size x k_eff, each at most k = 10.
  std::size_t lo = 1, hi = 10 * static_cast<std::size_t>(s.P0.rows());
  while (lo < hi) {  // the smallest max_votes that is accepted
    opt.max_votes = (lo + hi) / 2;
    if (refused_argument([&] { rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt); }).empty())
      hi = opt.max_votes;
    else
      lo = opt.max_votes + 1;
  }
  opt.max_votes = lo;
  const auto at = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
  CHECK(at.rigid == ref.rigid);
  CHECK(at.free == ref.free);
  opt.max_votes = lo - 1;
  CHECK(refused_argument([&] { rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt); }) == "k");
  // More threads than the cap run as the cap (results never depend on the count).
  opt.max_votes = rvloss::Options{}.max_votes;
  opt.num_threads = std::numeric_limits<int>::max();
  const auto many = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
  CHECK(many.rigid == ref.rigid);
  CHECK(rvloss::resolve_threads(std::numeric_limits<int>::max()) == rvloss::kMaxThreads);
}

TEST_CASE("reliability: hdbscan refuses neighbour lists beyond the memory bound") {
  // min_samples is clamped to #P - 1, so a large min_cluster_size meant #P^2 neighbour entries.
  const int n = 20000;
  scenes::Rng rng(3);
  Eigen::MatrixX3d P(n, 3);
  for (int i = 0; i < n; ++i) P.row(i) << rng.uniform(0, 10), rng.uniform(0, 10), 0;
  rvloss::HdbscanOptions h;
  h.min_cluster_size = n;
  CHECK(refused_argument([&] { rvloss::hdbscan(P, h); }) == "min_samples");
}

TEST_CASE("reliability: huge weights over tiny differences: finite gradient, exact loss") {
  // Found by fuzzing (tests/fuzz/regressions/compute/huge-weight-denormal-difference-52fb4587):
  // (w / |d|) * d overflowed for w = 1e300 and |d| ~ 1e-45 although w * (d / |d|) is w; and
  // |d| underflowed to 0 below 1e-162 (no gradient, no loss); a subnormal |d| is too coarse to
  // divide by (tests/fuzz/regressions/compute/subnormal-difference-689830bc).
  const Eigen::MatrixX3d P = Eigen::MatrixX3d::Zero(2, 3);
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(2);
  rvloss::Options opt;
  opt.rigid_weight = opt.free_weight = 1e300;
  for (const double d : {1e-45, 1e-200, std::numeric_limits<double>::denorm_min()})
    for (const bool bidirectional : {false, true}) {
      opt.bidirectional = bidirectional;
      const Eigen::MatrixX3d F = Eigen::MatrixX3d::Constant(2, 3, d);
      const auto r = rvloss::compute(P, P, F, c, c, opt);
      REQUIRE(r.grad.allFinite());
      REQUIRE(std::isfinite(r.loss));
      if (bidirectional) continue;
      // T = FF = 0: the loss is (w_r + w_f) |F_i| averaged, each gradient row (w_r + w_f) / 2
      // times the unit vector of F_i.
      CHECK(r.loss == doctest::Approx(2e300 * d * std::sqrt(3.0)));
      for (int a = 0; a < 3; ++a) CHECK(r.grad(0, a) == doctest::Approx(1e300 / std::sqrt(3.0)));
    }
}
