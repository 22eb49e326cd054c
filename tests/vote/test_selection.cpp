// Options::selection: Selection::consistency against the brute-force oracle, on hand-made
// clusters where it and the paper's vote differ, ties, k = 1, threads, Workspace.
#include <doctest/doctest.h>

#include <cmath>
#include <rvloss/compute.hpp>
#include <rvloss/refine.hpp>
#include <rvloss/workspace.hpp>
#include <string>
#include <vector>

#include "oracle.hpp"
#include "results.hpp"
#include "scenes.hpp"

namespace {

rvloss::Options consistency_options() {
  rvloss::Options opt;
  opt.selection = rvloss::Selection::consistency;
  return opt;
}

oracle::Rule consistency_rule() {
  oracle::Rule r;
  r.consistency = true;
  return r;
}

/// A static line of 100 points 1 cm apart along x, the target the same line plus decoys 5 m
/// above it. The guidance sends 40 points nowhere (stage-1 bin (0, 0)), and 20 each onto decoys
/// at (+10, -2) cm and (+10, +3) cm and onto the line at +9 cm: four stage-1 candidates that
/// survive the suppression. In stage 2 the line is ambiguous along itself, so both +10 cm
/// candidates land in bin (10, 0): 180 votes there against 100 for (0, 0).
struct CrowdedLine {
  Eigen::MatrixX3d P, Q, G;
  Eigen::VectorXi c;
};

CrowdedLine crowded_line() {
  CrowdedLine s;
  const int n = 100;
  s.P.setZero(n, 3);
  for (int i = 0; i < n; ++i) s.P(i, 0) = 0.01 * i;
  s.G.setZero(n, 3);
  std::vector<Eigen::RowVector3d> decoys;
  for (int i = 0; i < n; ++i) {
    const int group = i % 5;  // 0, 1: nowhere; 2: (10, -2) decoy; 3: (10, 3) decoy; 4: +9 cm
    if (i >= 80 || group < 2) continue;
    if (group == 4) {
      s.G(i, 0) = 0.09;
      continue;
    }
    const Eigen::RowVector3d g(0.10, group == 2 ? -0.02 : 0.03, 5.0);
    s.G.row(i) = g;
    decoys.push_back(s.P.row(i) + g);
  }
  s.Q.resize(n + static_cast<Eigen::Index>(decoys.size()), 3);
  s.Q.topRows(n) = s.P;
  for (std::size_t d = 0; d < decoys.size(); ++d)
    s.Q.row(n + static_cast<Eigen::Index>(d)) = decoys[d];
  s.c.setZero(n);
  return s;
}

}  // namespace

TEST_CASE("selection: names and bad values") {
  CHECK(std::string(rvloss::to_string(rvloss::Selection::votes)) == "votes");
  CHECK(std::string(rvloss::to_string(rvloss::Selection::consistency)) == "consistency");
  CHECK(rvloss::selection_from_string("consistency") == rvloss::Selection::consistency);
  CHECK(rvloss::selection_from_string("votes") == rvloss::Selection::votes);
  try {
    rvloss::selection_from_string("vote");
    FAIL("no exception");
  } catch (const rvloss::invalid_argument& e) {
    CHECK(e.argument() == "selection");
  }
  const auto s = scenes::random_scene(3, 2, 20, 5, 0.05);
  rvloss::Options opt;
  opt.selection = static_cast<rvloss::Selection>(7);
  try {
    rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
    FAIL("no exception");
  } catch (const rvloss::invalid_argument& e) {
    CHECK(e.argument() == "selection");
  }
}

TEST_CASE("selection: consistency equals the brute-force oracle (compute, both directions)") {
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    const auto s = scenes::random_scene(seed, 1 + static_cast<int>(seed % 4), 30, 25, 0.2);
    for (bool bidi : {true, false}) {
      rvloss::Options opt = consistency_options();
      opt.bidirectional = bidi;
      opt.k = seed % 2 ? 10 : 3;
      const auto r = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      const auto o = oracle::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt.voting_step, opt.k, bidi, 1,
                                     1, consistency_rule());
      REQUIRE(r.rigid0 == o.rigid0);
      REQUIRE(r.free0 == o.free0);
      CHECK(r.loss == doctest::Approx(o.loss).epsilon(1e-12));
      CHECK((r.grad - o.grad).cwiseAbs().maxCoeff() < 1e-12);
      if (bidi) {
        REQUIRE(r.rigid1 == o.rigid1);
        REQUIRE(r.free1 == o.free1);
      }
    }
  }
}

TEST_CASE("selection: on noisy guidance consistency and votes differ, and both equal the oracle") {
  // Diffuse clusters (guidance noise 0.4 m) have many stage-1 peaks, where the two rules part.
  int differ = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const auto s = scenes::random_scene(40 + seed, 3, 80, 20, 0.4);
    const auto votes = rvloss::refine(s.P0, s.P1, s.F0, s.c0);
    const auto cons = rvloss::refine(s.P0, s.P1, s.F0, s.c0, consistency_options());
    const auto ov = oracle::runoff(s.P0, s.P1, s.F0, s.c0, 0.01, 10);
    const auto oc = oracle::runoff(s.P0, s.P1, s.F0, s.c0, 0.01, 10, consistency_rule());
    REQUIRE(votes.rigid == ov.rigid);
    REQUIRE(cons.rigid == oc.rigid);
    REQUIRE(cons.free == oc.free);
    differ += cons.rigid != votes.rigid;
  }
  CHECK(differ > 0);
}

TEST_CASE("selection: crowded candidates on an ambiguous line: votes shift it, consistency not") {
  const CrowdedLine s = crowded_line();
  const auto g = rvloss::grf(s.P, s.Q, s.G, s.c);
  REQUIRE(g.second.bins.size() == 4);  // (0, 0), then the three 20-vote peaks
  CHECK(g.second.bins[0].key == rvloss::make_key(0, 0));

  const auto votes = rvloss::refine(s.P, s.Q, s.G, s.c);
  const auto cons = rvloss::refine(s.P, s.Q, s.G, s.c, consistency_options());
  // The paper's vote: bin (10, 0), which no candidate is, collects 180 of the 400 votes.
  CHECK(votes.rigid.row(0).isApprox(Eigen::RowVector3d(0.10, 0, 0)));
  CHECK(votes.rigid.rowwise().norm().minCoeff() > 0.09);
  // Consistency: (0, 0) keeps its 100 votes in its block; (+10, -2) and (+10, +3) keep none, +9
  // cm keeps 92 (its points near the line's end run out of line).
  CHECK(cons.rigid.cwiseAbs().maxCoeff() == 0.0);
  CHECK(cons.free.cwiseAbs().maxCoeff() == 0.0);
  CHECK(cons.rigid == oracle::runoff(s.P, s.Q, s.G, s.c, 0.01, 10, consistency_rule()).rigid);
  CHECK(votes.rigid == oracle::runoff(s.P, s.Q, s.G, s.c, 0.01, 10).rigid);
}

TEST_CASE(
    "selection: equal consistency scores go to the better stage-1 rank, not the smaller key") {
  // Five points 1 m apart; the target holds each point and a copy 20 cm along x, so shifts of
  // (0, 0) and (20, 0) both put every point on a target: both candidates score 5. Stage 1 ranks
  // (20, 0) first (three of five guided motions), so consistency takes (20, 0), while the vote
  // ties 5 : 5 and takes the smaller key (0, 0).
  Eigen::MatrixX3d P(5, 3), Q(10, 3), G = Eigen::MatrixX3d::Zero(5, 3);
  for (int i = 0; i < 5; ++i) {
    P.row(i) << i, 0.5 * i, 0;
    Q.row(i) = P.row(i);
    Q.row(5 + i) = P.row(i) + Eigen::RowVector3d(0.2, 0, 0);
    if (i < 3) G(i, 0) = 0.2;
  }
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(5);
  const auto g = rvloss::grf(P, Q, G, c);
  REQUIRE(g.second.bins.size() == 2);
  REQUIRE(g.second.bins[0].key == rvloss::make_key(20, 0));
  const auto cons = rvloss::refine(P, Q, G, c, consistency_options());
  const auto votes = rvloss::refine(P, Q, G, c);
  CHECK(cons.rigid.row(0).isApprox(Eigen::RowVector3d(0.2, 0, 0)));
  CHECK(votes.rigid.row(0) == Eigen::RowVector3d(0, 0, 0));
  CHECK(cons.rigid == oracle::runoff(P, Q, G, c, 0.01, 10, consistency_rule()).rigid);
}

TEST_CASE("selection: with k = 1 consistency is the stage-1 winner, and agrees with votes there") {
  int agree = 0, clusters = 0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const auto s = scenes::random_scene(seed, 3, 40, 10, 0.05);
    rvloss::Options opt = consistency_options();
    opt.k = 1;
    rvloss::Options vopt;
    vopt.k = 1;
    const auto cons = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
    const auto votes = rvloss::refine(s.P0, s.P1, s.F0, s.c0, vopt);
    const auto g = rvloss::grf(s.P0, s.P1, s.F0, s.c0, vopt);
    const rvloss::ClusterIndex& ci = g.first.clusters;
    for (std::size_t c = 0; c < ci.size(); ++c) {
      const Eigen::RowVector3d t = g.second.flow(g.first, c, 0).transpose();
      const auto first = static_cast<Eigen::Index>(ci.order[ci.offsets[c]]);
      bool same = true;
      for (std::uint32_t pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos) {
        const auto i = static_cast<Eigen::Index>(ci.order[pos]);
        REQUIRE(cons.rigid.row(i) == t);
        same = same && votes.rigid.row(i) == cons.rigid.row(i) &&
               votes.free.row(i) == cons.free.row(i);
      }
      ++clusters;
      // Whenever the vote's winner is the one candidate, the two rules give the same flows.
      if (votes.rigid.row(first) == t) CHECK(same);
      agree += same;
    }
  }
  // With one candidate the vote can still move off it (its shifted points may pile up in another
  // bin), so the two rules agree on most clusters of these scenes, not all.
  CHECK(agree > clusters / 2);
}

TEST_CASE("selection: consistency is identical for any thread count, in a Workspace and refine") {
  const auto s = scenes::random_scene(77, 5, 120, 200, 0.3);
  rvloss::Options opt = consistency_options();
  opt.num_threads = 1;
  const auto one = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  rvloss::Workspace<double> ws;
  for (const int threads : {2, 3, 4}) {
    opt.num_threads = threads;
    results::check_identical(one, rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
    results::check_identical(one, ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
    const auto r = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
    const auto& w = ws.refine(s.P0, s.P1, s.F0, s.c0, opt);
    CHECK(r.rigid == one.rigid0);
    CHECK(r.free == one.free0);
    CHECK(w.rigid == one.rigid0);
    CHECK(w.free == one.free0);
  }
  // A Workspace switching between the rules gives each rule's result.
  const auto votes = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1);
  results::check_identical(votes, ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1));
  results::check_identical(one, ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
}
