#include <doctest/doctest.h>

#include <rvloss/workspace.hpp>
#include <string>

#include "results.hpp"
#include "scenes.hpp"

namespace {

struct HashPolicy : rvloss::DefaultPolicy {
  using votes_type = rvloss::HashVotes;
};

}  // namespace

using results::check_identical;

TEST_CASE("workspace: compute() through a kept Workspace equals compute(), call after call") {
  // Pairs of growing and shrinking sizes, both directions or one, several k, threads and
  // policies through one workspace; a rejected call in between leaves it usable.
  rvloss::Workspace<double> ws;
  int call = 0;
  for (const int objects : {6, 2, 12, 1, 8}) {
    const auto s = scenes::random_scene(static_cast<std::uint64_t>(50 + objects), objects,
                                        20 + 15 * objects, 10 + 40 * (objects % 3), 0.2);
    for (const bool bidi : {true, false, true}) {
      rvloss::Options opt;
      opt.bidirectional = bidi;
      opt.k = 1 + 4 * (call % 3);
      opt.num_threads = 1 + call % 2;
      const bool hashed = call % 4 == 3, paper = call % 5 == 4;
      ++call;
      if (hashed) {
        const auto& r = ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt, HashPolicy{});
        check_identical(r, rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt, HashPolicy{}));
        continue;
      }
      if (paper) {
        const auto& r = ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt, rvloss::PaperMaxPoolPolicy{});
        check_identical(
            r, rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt, rvloss::PaperMaxPoolPolicy{}));
        continue;
      }
      const auto& r = ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      const auto expect = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      check_identical(r, expect);
      CHECK(r.timings.nn_queries == expect.timings.nn_queries);
      if (!bidi) CHECK((r.rigid1.rows() == 0 && r.free1.rows() == 0 && r.nn.size() == 0));
    }
    const Eigen::MatrixX3d short_flow = s.F0.topRows(s.F0.rows() - 1);
    bool named = false;
    try {
      ws.compute(s.P0, s.P1, short_flow, s.c0, s.c1);
    } catch (const rvloss::invalid_argument& e) {
      named = std::string(e.argument()) == "F0";
    }
    CHECK(named);
  }
  const auto s = scenes::random_scene(3, 3, 30, 20, 0.1);
  const Eigen::MatrixX3f P0 = s.P0.cast<float>(), P1 = s.P1.cast<float>(), F0 = s.F0.cast<float>();
  rvloss::Workspace<float> wf;
  check_identical(wf.compute(P0, P1, F0, s.c0, s.c1), rvloss::compute(P0, P1, F0, s.c0, s.c1));
}

TEST_CASE("workspace: refine() through a kept Workspace equals refine(), between compute() calls") {
  rvloss::Workspace<double> ws;
  for (const int objects : {3, 9, 1, 5}) {
    const auto s = scenes::random_scene(static_cast<std::uint64_t>(70 + objects), objects,
                                        25 + 10 * objects, 20, 0.2);
    rvloss::Options opt;
    opt.num_threads = objects % 2 + 1;
    opt.k = objects;
    const auto& f = ws.refine(s.P0, s.P1, s.F0, s.c0, opt);
    const auto expect = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
    CHECK(f.rigid == expect.rigid);
    CHECK(f.free == expect.free);
    CHECK(f.timings.nn_queries == expect.timings.nn_queries);
    // compute() on the same workspace reuses the same tree and buffers.
    check_identical(ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt),
                    rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
  }
}
