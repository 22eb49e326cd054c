#include <doctest/doctest.h>

#include <rvloss/vote/grf.hpp>

#include "oracle.hpp"
#include "scenes.hpp"

namespace {

std::vector<oracle::BinIx> keys_of(const rvloss::Candidates& cand, std::size_t c) {
  std::vector<oracle::BinIx> r;
  for (auto j = cand.offsets[c]; j < cand.offsets[c + 1]; ++j)
    r.emplace_back(rvloss::key_x(cand.bins[j].key), rvloss::key_y(cand.bins[j].key));
  return r;
}

}  // namespace

TEST_CASE("grf: a translated box votes its translation as top candidate") {
  const Eigen::RowVector3d t(0.37, -0.52, 0);
  const auto [P, Q] = scenes::translated_box(300, 1, t);
  const Eigen::MatrixX3d G =
      Eigen::MatrixX3d::Zero(300, 3).rowwise() + Eigen::RowVector3d(0.3, -0.5, 0.1);
  const auto [plan, cand] = rvloss::grf(P, Q, G, Eigen::VectorXi::Zero(300));
  REQUIRE(plan.clusters.size() == 1);
  REQUIRE(cand.offsets[1] >= 1);
  CHECK(keys_of(cand, 0).front() == oracle::BinIx{37, -52});
  CHECK(cand.flow(plan, 0, 0).isApprox(Eigen::Vector3d(0.37, -0.52, 0)));
  CHECK(cand.offsets[1] <= 10);
}

TEST_CASE("grf: a static scene with zero guidance gives the zero bin") {
  scenes::Rng rng(2);
  Eigen::MatrixX3d P(100, 3);
  for (int i = 0; i < 100; ++i)
    P.row(i) << rng.uniform(-5, 5), rng.uniform(-5, 5), rng.uniform(0, 2);
  const auto [plan, cand] =
      rvloss::grf(P, P, Eigen::MatrixX3d::Zero(100, 3), Eigen::VectorXi::Zero(100));
  REQUIRE(cand.bins.size() == 1);
  CHECK(keys_of(cand, 0).front() == oracle::BinIx{0, 0});
  CHECK(cand.bins[0].count == 100);
}

TEST_CASE("grf: candidates equal the brute-force oracle on random scenes (k_eff, ties)") {
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    const auto s = scenes::random_scene(seed, 4, 30, 20, 0.2);
    for (int k : {1, 3, 10}) {
      rvloss::Options opt;
      opt.k = k;
      opt.voting_step = seed % 2 ? 0.01 : 0.05;
      const auto [plan, cand] = rvloss::grf(s.P0, s.P1, s.F0, s.c0, opt);
      const auto ref = oracle::runoff(s.P0, s.P1, s.F0, s.c0, opt.voting_step, k);
      REQUIRE(plan.clusters.size() == ref.candidates.size());
      for (std::size_t c = 0; c < plan.clusters.size(); ++c)
        REQUIRE(keys_of(cand, c) == ref.candidates[c]);
    }
  }
}

TEST_CASE("grf: a custom policy sets step and k per cluster") {
  struct SizeK : rvloss::DefaultPolicy {
    rvloss::VoteOptions params(const rvloss::ClusterInfo& c, const rvloss::Options& o) const {
      return {o.voting_step * (c.label == 13 ? 5.0 : 1.0), c.size >= 30 ? 2 : 1};
    }
  };
  const auto s = scenes::random_scene(3, 3, 30, 10, 0.3);
  const auto [plan, cand] = rvloss::grf(s.P0, s.P1, s.F0, s.c0, rvloss::Options{}, SizeK{});
  for (std::size_t c = 0; c < plan.clusters.size(); ++c) {
    const auto kc = cand.offsets[c + 1] - cand.offsets[c];
    CHECK(kc <= (plan.clusters.cluster_size(c) >= 30 ? 2u : 1u));
    CHECK(plan.params[c].step == doctest::Approx(plan.clusters.labels[c] == 13 ? 0.05 : 0.01));
  }
}
