#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <rvloss/compute.hpp>
#include <vector>

#include "oracle.hpp"
#include "results.hpp"
#include "scenes.hpp"

using results::check_identical;
using results::same_labels;

TEST_CASE("compute: equals the brute-force oracle (loss, gradient, labels, both directions)") {
  for (std::uint64_t seed = 1; seed <= 10; ++seed) {
    const auto s = scenes::random_scene(seed, 1 + static_cast<int>(seed % 4), 30, 25, 0.2);
    for (bool bidi : {true, false}) {
      rvloss::Options opt;
      opt.bidirectional = bidi;
      opt.k = seed % 2 ? 10 : 3;
      opt.rigid_weight = 1.0;
      opt.free_weight = seed % 3 ? 1.0 : 0.25;
      const auto r = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      const auto o = oracle::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt.voting_step, opt.k, bidi,
                                     opt.rigid_weight, opt.free_weight);
      REQUIRE(r.rigid0 == o.rigid0);
      REQUIRE(r.free0 == o.free0);
      CHECK(r.loss == doctest::Approx(o.loss).epsilon(1e-12));
      CHECK((r.grad - o.grad).cwiseAbs().maxCoeff() < 1e-12);
      if (bidi) {
        REQUIRE(r.flow1 == o.flow1);
        REQUIRE(r.rigid1 == o.rigid1);
        REQUIRE(r.free1 == o.free1);
        for (Eigen::Index j = 0; j < r.nn.size(); ++j)
          REQUIRE(r.nn[j] == o.nn[static_cast<std::size_t>(j)]);
      } else {
        CHECK(r.flow1.rows() == 0);
        CHECK(r.rigid1.rows() == 0);
        CHECK(r.free1.rows() == 0);
      }
    }
  }
}

TEST_CASE("compute: a hand-checked bidirectional pair") {
  Eigen::MatrixX3d P0(2, 3), P1(3, 3), F0(2, 3);
  P0 << 0, 0, 0, 5, 0, 0;
  P1 << 1, 0, 0, 5, 2, 0, 5, 2.5, 0;
  F0 << 0.9, 0.1, 0, 0, 1.9, 0.2;
  const Eigen::VectorXi c0 = Eigen::VectorXi::Constant(2, -1),
                        c1 = Eigen::VectorXi::Constant(3, -1);
  const auto r = rvloss::compute(P0, P1, F0, c0, c1);
  CHECK(r.rigid0.row(0) == Eigen::RowVector3d(1, 0, 0));
  CHECK(r.rigid0.row(1) == Eigen::RowVector3d(0, 2, 0));
  CHECK(r.free0.row(1) == Eigen::RowVector3d(0, 2, 0));
  CHECK(r.nn == Eigen::Vector3i(0, 1, 1));
  CHECK(r.flow1.row(2) == Eigen::RowVector3d(0, -1.9, -0.2));
  CHECK(r.rigid1.row(0).isApprox(Eigen::RowVector3d(-1, 0, 0)));
  CHECK(r.rigid1.row(1).isApprox(Eigen::RowVector3d(0, -2, 0)));
  CHECK(r.rigid1.row(2).isApprox(Eigen::RowVector3d(0, -2.5, 0)));
  CHECK(r.free1.row(2).isApprox(Eigen::RowVector3d(0, -2.5, 0)));
  const double loss0 = std::sqrt(0.02) + std::sqrt(0.05);
  const double loss1 = 2.0 / 3.0 * (std::sqrt(0.02) + std::sqrt(0.05) + std::sqrt(0.4));
  CHECK(r.loss == doctest::Approx(loss0 + loss1).epsilon(1e-12));
  auto u = [](Eigen::RowVector3d v) { return Eigen::RowVector3d(v / v.norm()); };
  const Eigen::RowVector3d g0 = u({-1, 1, 0}) * (1.0 + 2.0 / 3.0);
  const Eigen::RowVector3d g1 =
      u({0, -0.1, 0.2}) - 2.0 / 3.0 * (u({0, 0.1, -0.2}) + u({0, 0.6, -0.2}));
  CHECK((r.grad.row(0) - g0).norm() < 1e-12);
  CHECK((r.grad.row(1) - g1).norm() < 1e-12);
  rvloss::Options fwd;
  fwd.bidirectional = false;
  CHECK(rvloss::compute(P0, P1, F0, c0, c1, fwd).loss == doctest::Approx(loss0).epsilon(1e-12));
}

TEST_CASE("compute: gradient matches central finite differences of the loss (double)") {
  const auto s = scenes::random_scene(31, 3, 25, 20, 0.25);
  const auto r = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1);
  const double h = 1e-6;
  int checked = 0, total = 0;
  for (Eigen::Index i = 0; i < s.F0.rows(); i += 3)
    for (int a = 0; a < 3; ++a, ++total) {
      Eigen::MatrixX3d Fp = s.F0, Fm = s.F0;
      Fp(i, a) += h;
      Fm(i, a) -= h;
      const auto rp = rvloss::compute(s.P0, s.P1, Fp, s.c0, s.c1);
      const auto rm = rvloss::compute(s.P0, s.P1, Fm, s.c0, s.c1);
      if (!same_labels(rp, r) || !same_labels(rm, r)) continue;  // a label boundary
      ++checked;
      const double fd = (rp.loss - rm.loss) / (2 * h);
      REQUIRE(fd == doctest::Approx(r.grad(i, a)).epsilon(1e-5).scale(1.0));
    }
  CHECK(checked >= total * 9 / 10);
}

TEST_CASE("compute: outputs do not depend on the thread count or on repetition") {
  const auto s = scenes::random_scene(5, 40, 120, 3000, 0.3);
  rvloss::Options opt;
  opt.num_threads = 1;
  const auto one = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  for (int t : {2, 3, 8, 0}) {
    opt.num_threads = t;
    check_identical(rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt), one);
  }
  opt.num_threads = 2;
  check_identical(rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt), one);
}

TEST_CASE("compute: every cloud view gives the same answer and float agrees with double") {
  const auto s = scenes::random_scene(9, 4, 60, 40, 0.2);
  const auto ref = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1);
  using RowMajor = Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>;
  const RowMajor P0r = s.P0, P1r = s.P1, F0r = s.F0;
  const Eigen::Map<const RowMajor> P0m(P0r.data(), P0r.rows(), 3);
  check_identical(rvloss::compute(P0m, P1r, F0r, s.c0, s.c1), ref);
  std::vector<Eigen::Vector3d> v0, v1, f0;
  for (Eigen::Index i = 0; i < s.P0.rows(); ++i) {
    v0.emplace_back(s.P0.row(i).transpose());
    f0.emplace_back(s.F0.row(i).transpose());
  }
  for (Eigen::Index i = 0; i < s.P1.rows(); ++i) v1.emplace_back(s.P1.row(i).transpose());
  check_identical(rvloss::compute(v0, v1, f0, s.c0, s.c1), ref);
  const Eigen::MatrixXd dyn = s.P0;  // dynamic columns, checked to be 3 at run time
  check_identical(rvloss::compute(dyn, s.P1, s.F0, s.c0, s.c1), ref);

  const Eigen::MatrixX3f P0f = s.P0.cast<float>(), P1f = s.P1.cast<float>(),
                         F0f = s.F0.cast<float>();
  const auto rf = rvloss::compute(P0f, P1f, F0f, s.c0, s.c1);
  static_assert(std::is_same<decltype(rf.loss), float>::value, "");
  int same = 0;
  for (Eigen::Index i = 0; i < s.P0.rows(); ++i)
    same += (rf.rigid0.row(i).cast<double>() - ref.rigid0.row(i)).norm() < 1e-6;
  CHECK(same >= s.P0.rows() * 99 / 100);
  CHECK(static_cast<double>(rf.loss) == doctest::Approx(ref.loss).epsilon(1e-3));
}

TEST_CASE("compute: huge and tiny coordinates") {
  auto s = scenes::random_scene(12, 3, 40, 20, 0.2);
  const auto ref = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1);
  // A shift by an exact power of two keeps every difference exact in double.
  const Eigen::RowVector3d far(131072.0, -65536.0, 0.0);
  Eigen::MatrixX3d P0 = s.P0.rowwise() + far, P1 = s.P1.rowwise() + far;
  const auto r = rvloss::compute(P0, P1, s.F0, s.c0, s.c1);
  int same = 0;
  for (Eigen::Index i = 0; i < s.P0.rows(); ++i) same += r.rigid0.row(i) == ref.rigid0.row(i);
  CHECK(same >= s.P0.rows() * 99 / 100);
  // The same scene at millimetre scale with a 1e-5 m step votes the same bins.
  rvloss::Options tiny;
  tiny.voting_step = 1e-5;
  const auto rt = rvloss::compute(Eigen::MatrixX3d(s.P0 * 1e-3), Eigen::MatrixX3d(s.P1 * 1e-3),
                                  Eigen::MatrixX3d(s.F0 * 1e-3), s.c0, s.c1, tiny);
  same = 0;
  for (Eigen::Index i = 0; i < s.P0.rows(); ++i)
    same += (rt.rigid0.row(i) * 1e3 - ref.rigid0.row(i)).norm() < 1e-9;
  CHECK(same >= s.P0.rows() * 95 / 100);
  CHECK(std::isfinite(rt.loss));
}

TEST_CASE("compute: labels may be any int value") {
  auto s = scenes::random_scene(14, 3, 30, 10, 0.1);
  const auto ref = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1);
  Eigen::VectorXi c0 = s.c0, c1 = s.c1;
  for (Eigen::Index i = 0; i < c0.size(); ++i) {
    if (c0[i] >= 0)
      c0[i] = c0[i] == 3 ? std::numeric_limits<int>::max() : c0[i] * 1000003;
    else
      c0[i] = std::numeric_limits<int>::min() + static_cast<int>(i);
  }
  for (Eigen::Index i = 0; i < c1.size(); ++i) c1[i] = c1[i] < 0 ? -7 : c1[i] + 123456789;
  check_identical(rvloss::compute(s.P0, s.P1, s.F0, c0, c1), ref);
}

TEST_CASE("compute: custom step/k policies plug in without editing the library") {
  // A step that grows with range and a k from cluster size.
  struct RangeStepSizeK : rvloss::DefaultPolicy {
    rvloss::VoteOptions params(const rvloss::ClusterInfo& c, const rvloss::Options& o) const {
      const double range = c.centroid.head<2>().norm();
      const int k = c.size < 10 ? 1 : std::min(o.k, static_cast<int>(c.size / 10));
      return {o.voting_step * std::max(1.0, range / 10.0), k};
    }
  };
  const auto s = scenes::random_scene(15, 4, 40, 30, 0.2);
  const auto r = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, rvloss::Options{}, RangeStepSizeK{});
  const auto d = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1);
  CHECK(std::isfinite(r.loss));
  CHECK(r.rigid0 != d.rigid0);  // coarser bins far away change the rigid flow
  // The rigid flow of a cluster is a multiple of that cluster's step.
  const auto ci = rvloss::make_clusters(s.c0);
  for (std::size_t c = 0; c < ci.size(); ++c) {
    Eigen::Vector3d sum = Eigen::Vector3d::Zero();
    for (auto pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos)
      sum += s.P0.row(ci.order[pos]).transpose();
    const double step = 0.01 * std::max(1.0, (sum / ci.cluster_size(c)).head<2>().norm() / 10.0);
    const double bins = r.rigid0(ci.order[ci.offsets[c]], 0) / step;
    REQUIRE(std::abs(bins - std::round(bins)) < 1e-6);
  }
  const auto paper = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, rvloss::Options{},
                                     rvloss::PaperMaxPoolPolicy{});
  CHECK(std::isfinite(paper.loss));
}

TEST_CASE("compute: every error of SEMANTICS.md names its argument") {
  const auto s = scenes::random_scene(3, 2, 20, 10, 0.1);
  auto arg_of = [&](auto&& call) -> std::string {
    try {
      call();
    } catch (const rvloss::invalid_argument& e) {
      return e.argument();
    }
    return "(no error)";
  };
  const Eigen::MatrixX3d empty(0, 3);
  const Eigen::VectorXi none(0);
  rvloss::Options opt;
  CHECK(arg_of([&] { rvloss::compute(empty, s.P1, empty, none, s.c1); }) == "P0");
  CHECK(arg_of([&] { rvloss::compute(s.P0, empty, s.F0, s.c0, none); }) == "P1");
  CHECK(arg_of([&] {
          rvloss::compute(s.P0, s.P1, Eigen::MatrixX3d(s.F0.topRows(5)), s.c0, s.c1);
        }) == "F0");
  CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, Eigen::VectorXi(s.c0.head(3)), s.c1); }) ==
        "c0");
  CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, s.c0, Eigen::VectorXi(s.c1.head(3))); }) ==
        "c1");
  CHECK(arg_of([&] {
          rvloss::compute(Eigen::MatrixXd::Zero(4, 2), s.P1, Eigen::MatrixXd::Zero(4, 2),
                          Eigen::VectorXi::Zero(4), s.c1);
        }) == "P0");
  for (double bad :
       {std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
        -std::numeric_limits<double>::infinity()}) {
    Eigen::MatrixX3d P0 = s.P0, P1 = s.P1, F0 = s.F0;
    P0(7, 1) = bad;
    CHECK(arg_of([&] { rvloss::compute(P0, s.P1, s.F0, s.c0, s.c1); }) == "P0");
    P1(3, 2) = bad;
    CHECK(arg_of([&] { rvloss::compute(s.P0, P1, s.F0, s.c0, s.c1); }) == "P1");
    F0(0, 0) = bad;
    CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, F0, s.c0, s.c1); }) == "F0");
  }
  for (double step : {0.0, -0.01, std::numeric_limits<double>::quiet_NaN(),
                      std::numeric_limits<double>::infinity()}) {
    opt = {};
    opt.voting_step = step;
    CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt); }) == "voting_step");
  }
  opt = {};
  opt.voting_step = 1e-9;  // 50 m motions do not fit 32-bit bin indices
  CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt); }) == "voting_step");
  for (int k : {0, -3}) {
    opt = {};
    opt.k = k;
    CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt); }) == "k");
  }
  opt = {};
  opt.rigid_weight = -1;
  CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt); }) == "rigid_weight");
  opt = {};
  opt.free_weight = std::numeric_limits<double>::quiet_NaN();
  CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt); }) == "free_weight");
  opt = {};
  opt.num_threads = -1;
  CHECK(arg_of([&] { rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt); }) == "num_threads");
  struct BadPolicy : rvloss::DefaultPolicy {
    rvloss::VoteOptions params(const rvloss::ClusterInfo&, const rvloss::Options&) const {
      return {0.01, 0};
    }
  };
  CHECK(arg_of([&] {
          rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, rvloss::Options{}, BadPolicy{});
        }) == "k");
  CHECK_THROWS_AS(rvloss::compute(empty, s.P1, empty, none, s.c1), std::invalid_argument);
}

TEST_CASE("compute: a NaN deep inside a large cloud is reported with its row") {
  scenes::Rng rng(77);
  Eigen::MatrixX3f P(100000, 3);
  for (Eigen::Index i = 0; i < P.rows(); ++i)
    P.row(i) << static_cast<float>(rng.uniform(-50, 50)), static_cast<float>(rng.uniform(-50, 50)),
        1.f;
  Eigen::MatrixX3f F = Eigen::MatrixX3f::Zero(P.rows(), 3);
  F(77777, 2) = std::numeric_limits<float>::quiet_NaN();
  const Eigen::VectorXi c = Eigen::VectorXi::Constant(P.rows(), -1);
  CHECK_THROWS_WITH_AS(rvloss::compute(P, P, F, c, c),
                       doctest::Contains("F0: non-finite value in row 77777"),
                       rvloss::invalid_argument);
}

TEST_CASE("compute: timings count every NN search") {
  // A box translated by a whole number of bins: one candidate, which wins stage 2, so the
  // free-form flow reuses its answers: L0 guided + L0 stage-2 searches.
  const Eigen::RowVector3d t(0.37, -0.52, 0);
  const auto [P, Q] = scenes::translated_box(200, 3, t);
  const Eigen::MatrixX3d F = Eigen::MatrixX3d::Zero(200, 3).rowwise() + t;
  rvloss::Options opt;
  opt.bidirectional = false;
  const Eigen::VectorXi one = Eigen::VectorXi::Zero(200);
  CHECK(rvloss::compute(P, Q, F, one, one, opt).timings.nn_queries == 400);

  // In general: guided, stage-2 and backward searches, plus at most one free-form search per
  // point.
  const auto s = scenes::random_scene(7, 6, 40, 50, 0.2);
  const auto r = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1);
  const auto stage2 = [](const auto& grf) {
    std::size_t n = 0;
    for (std::size_t c = 0; c < grf.first.clusters.size(); ++c)
      n += grf.first.clusters.cluster_size(c) * (grf.second.offsets[c + 1] - grf.second.offsets[c]);
    return n;
  };
  const auto L0 = static_cast<std::size_t>(s.P0.rows()), L1 = static_cast<std::size_t>(s.P1.rows());
  const std::size_t fixed = L0 + L1 + L1 + stage2(rvloss::grf(s.P0, s.P1, s.F0, s.c0)) +
                            stage2(rvloss::grf(s.P1, s.P0, r.flow1, s.c1));
  CHECK(r.timings.nn_queries >= fixed);
  CHECK(r.timings.nn_queries <= fixed + L0 + L1);
}

TEST_CASE("compute: stage times are non-negative and add up to at most the whole call") {
  // With two threads the tree over P0 is built beside the backward NN, and that step's time is
  // shared between the two stages.
  const auto s = scenes::random_scene(11, 8, 300, 400, 0.2);
  for (const int threads : {1, 2}) {
    rvloss::Options opt;
    opt.num_threads = threads;
    const rvloss::Timings t = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt).timings;
    for (const double stage : {t.trees, t.stage1, t.vote1, t.stage2, t.free, t.backward_nn, t.loss})
      CHECK(stage >= 0);
    CHECK(t.trees > 0);
    CHECK(t.backward_nn > 0);
    CHECK(t.trees + t.stage1 + t.vote1 + t.stage2 + t.free + t.backward_nn + t.loss <= t.total);
  }
  // The forward loss term is timed too: one direction alone spends time in `loss`.
  rvloss::Options one_way;
  one_way.bidirectional = false;
  const rvloss::Timings t = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, one_way).timings;
  CHECK(t.loss > 0);
  CHECK(t.backward_nn == 0);
  CHECK(t.trees + t.stage1 + t.vote1 + t.stage2 + t.free + t.loss <= t.total);
}
