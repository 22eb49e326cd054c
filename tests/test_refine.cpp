#include <doctest/doctest.h>

#include <rvloss/ann/spatial_order.hpp>
#include <rvloss/refine.hpp>
#include <rvloss/vote/grf.hpp>
#include <vector>

#include "oracle.hpp"
#include "scenes.hpp"

TEST_CASE("refine: a rigid box translated by a known vector is recovered exactly") {
  scenes::Rng rng(4);
  const int n = 400;
  Eigen::MatrixX3d P(n, 3), G(n, 3);
  for (int i = 0; i < n; ++i) {
    P.row(i) << rng.uniform(10, 14.5), rng.uniform(-3, -1), rng.uniform(0.2, 1.8);
    G.row(i) << 0.81 + rng.uniform(-0.1, 0.1), 0.33 + rng.uniform(-0.1, 0.1),
        rng.uniform(-0.1, 0.1);
  }
  const Eigen::RowVector3d t(0.83, 0.31, 0.0);
  const Eigen::MatrixX3d Q = P.rowwise() + t;
  const auto r = rvloss::refine(P, Q, G, Eigen::VectorXi::Zero(n));
  for (int i = 0; i < n; ++i) {
    REQUIRE(r.rigid.row(i).isApprox(t, 1e-12));
    REQUIRE((r.free.row(i) - t).norm() < 1e-12);
  }
}

TEST_CASE("refine: a static scene gives zero rigid flow") {
  const auto s = scenes::random_scene(8, 5, 40, 50, 0.03);
  Eigen::MatrixX3d G = s.F0 - s.gt0;  // noise only: the scene does not move
  const auto r = rvloss::refine(s.P0, s.P0, G, s.c0);
  CHECK(r.rigid.isZero(0));
  CHECK(r.free.isZero(0));
}

TEST_CASE("refine: stage 2 fixes a wrong stage-1 top candidate") {
  // A 6 x 6 lattice (1 m spacing) moves by (3, 0, 0); guidance says (1, 0, 0).
  // Stage 1 votes (1,0): 24, (2,0): 6, (3,0): 6, so its top-1 is wrong. Stage 2 votes
  // (1,0): 24, (2,0): 6 + 30, (3,0): 6 + 6 + 36, so the runoff picks the true motion.
  Eigen::MatrixX3d P(36, 3);
  for (int i = 0; i < 36; ++i) P.row(i) << i % 6, i / 6, 0;
  const Eigen::MatrixX3d Q = P.rowwise() + Eigen::RowVector3d(3, 0, 0);
  const Eigen::MatrixX3d G = Eigen::MatrixX3d::Zero(36, 3).rowwise() + Eigen::RowVector3d(1, 0, 0);
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(36);
  const auto [plan, cand] = rvloss::grf(P, Q, G, c);
  REQUIRE(cand.bins.size() == 3);
  CHECK(cand.bins[0].key == rvloss::make_key(100, 0));
  CHECK(cand.bins[0].count == 24);
  const auto r = rvloss::refine(P, Q, G, c);
  for (int i = 0; i < 36; ++i) REQUIRE(r.rigid.row(i) == Eigen::RowVector3d(3, 0, 0));
  CHECK(r.free.isApprox(Eigen::MatrixX3d::Zero(36, 3).rowwise() + Eigen::RowVector3d(3, 0, 0)));
}

TEST_CASE("refine: equals the brute-force oracle on random scenes") {
  for (std::uint64_t seed = 1; seed <= 15; ++seed) {
    const auto s = scenes::random_scene(seed, 1 + static_cast<int>(seed % 5), 35, 25, 0.15);
    rvloss::Options opt;
    opt.k = 1 + static_cast<int>(seed % 4) * 3;
    opt.voting_step = seed % 3 ? 0.01 : 0.1;
    const auto r = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
    const auto ref = oracle::runoff(s.P0, s.P1, s.F0, s.c0, opt.voting_step, opt.k);
    REQUIRE(r.rigid == ref.rigid);
    REQUIRE(r.free == ref.free);
  }
}

TEST_CASE("refine: hash-map votes and sorted votes agree") {
  struct Hashed : rvloss::DefaultPolicy {
    using votes_type = rvloss::HashVotes;
  };
  static_assert(std::is_same<Hashed::votes_type, rvloss::HashVotes>::value, "");
  const auto s = scenes::random_scene(21, 6, 50, 40, 0.2);
  const auto a = rvloss::refine(s.P0, s.P1, s.F0, s.c0);
  const auto b = rvloss::refine(s.P0, s.P1, s.F0, s.c0, rvloss::Options{}, Hashed{});
  CHECK(a.rigid == b.rigid);
  CHECK(a.free == b.free);
}

TEST_CASE(
    "refine: the runoff vote gives the same result whatever order it visits the points in and "
    "whatever stage-1 hints it gets") {
  const auto s = scenes::random_scene(31, 6, 60, 120, 0.05);
  const rvloss::VotePlan plan = rvloss::make_plan(s.P0, s.c0, {}, rvloss::DefaultPolicy{},
                                                  rvloss::detail::motion_bound(s.P0, s.P1));
  const rvloss::KdTree<double> tree(s.P1);
  const rvloss::KdTree<double> own(s.P0);
  std::vector<std::uint32_t> reversed(static_cast<std::size_t>(s.P0.rows()));
  for (std::size_t i = 0; i < reversed.size(); ++i)
    reversed[i] = static_cast<std::uint32_t>(reversed.size() - 1 - i);
  const std::vector<std::vector<std::uint32_t>> orders{
      {}, own.leaf_order(), rvloss::spatial_order(s.P0), reversed};
  // Stage-1 hints: none, "no hint" everywhere, random points, far points, the exact answers.
  const auto n0 = static_cast<std::size_t>(s.P0.rows());
  const auto n1 = static_cast<std::uint32_t>(s.P1.rows());
  std::vector<std::uint32_t> random(n0), far(n0, 0), exact(n0);
  scenes::Rng rng(5);
  for (std::size_t i = 0; i < n0; ++i) {
    const auto row = static_cast<Eigen::Index>(i);
    random[i] = i % 3 ? static_cast<std::uint32_t>(rng.uniform(0, n1 - 1)) : rvloss::kNoHint;
    exact[i] = tree.nearest(Eigen::Vector3d(s.P0.row(row) + s.F0.row(row)));
  }
  const std::vector<std::vector<std::uint32_t>> hints{
      {}, std::vector<std::uint32_t>(n0, rvloss::kNoHint), random, far, exact};
  rvloss::Points<double> rigid0, free0;
  rvloss::detail::RunoffStorage<double> storage;  // reused by every call
  for (std::size_t k = 0; k < orders.size(); ++k) {
    for (const int threads : {1, 2}) {
      for (std::size_t h = 0; h < hints.size(); ++h) {
        rvloss::Points<double> rigid, free;
        rvloss::Timings t;
        const rvloss::DefaultPolicy policy;
        const rvloss::Options rule;
        rvloss::detail::runoff(s.P0, tree, s.F0,
                               rvloss::detail::RunoffSetup<rvloss::DefaultPolicy>{
                                   plan, policy, threads, orders[k], hints[h], rule},
                               rvloss::detail::RunoffOutput<double>{rigid, free, t, storage});
        if (k == 0 && threads == 1 && h == 0) {
          rigid0 = rigid;
          free0 = free;
          continue;
        }
        REQUIRE(rigid == rigid0);
        REQUIRE(free == free0);
      }
    }
  }
  const auto expect = oracle::runoff(s.P0, s.P1, s.F0, s.c0, 0.01, 10);
  CHECK(rigid0.isApprox(expect.rigid, 1e-12));
  CHECK((free0 - expect.free).cwiseAbs().maxCoeff() < 1e-12);
}

TEST_CASE("refine: more than 256 candidates per cluster (large k) equal the oracle") {
  // One diffuse cluster: its guided motions scatter over many bins, so it keeps hundreds of
  // NMS peaks and k = 400 gives k_eff > 256.
  const auto s = scenes::random_scene(41, 1, 1500, 0, 0.4);
  rvloss::Options opt;
  opt.k = 400;
  const auto g = rvloss::grf(s.P0, s.P1, s.F0, s.c0, opt);
  REQUIRE(g.second.offsets[1] > 256);
  const auto r = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
  const auto expect = oracle::runoff(s.P0, s.P1, s.F0, s.c0, opt.voting_step, opt.k);
  CHECK(r.rigid.isApprox(expect.rigid, 1e-12));
  CHECK((r.free - expect.free).cwiseAbs().maxCoeff() < 1e-12);
}
