#include <doctest/doctest.h>

#include <atomic>
#include <chrono>
#include <rvloss/util/parallel.hpp>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>

TEST_CASE("parallel: every index is visited exactly once for any thread count and grain") {
  for (int threads : {1, 2, 3, 7})
    for (std::size_t grain : {1u, 5u, 1000u}) {
      std::vector<std::atomic<int>> hits(997);
      rvloss::parallel_for(hits.size(), threads, grain, [&](std::size_t b, std::size_t e, int) {
        for (std::size_t i = b; i < e; ++i) ++hits[i];
      });
      for (auto& h : hits) REQUIRE(h.load() == 1);
    }
  int calls = 0;
  rvloss::parallel_for(0, 4, 1, [&](std::size_t, std::size_t, int) { ++calls; });
  CHECK(calls == 0);
  CHECK(rvloss::resolve_threads(0) >= 1);
  CHECK(rvloss::resolve_threads(3) == 3);
}

TEST_CASE("parallel: an exception in a worker reaches the caller") {
  CHECK_THROWS_AS(rvloss::parallel_for(100, 3, 1,
                                       [](std::size_t b, std::size_t, int) {
                                         if (b == 57) throw std::runtime_error("boom");
                                       }),
                  std::runtime_error);
}

TEST_CASE("parallel: the exception rethrown is the lowest chunk's, for any thread count") {
  // Found by fuzzing (tests/fuzz/regressions/compute): compute()'s two vote plans are made
  // side by side, and with two threads the error of either side could reach the caller.
  // Chunk 3 throws late, after chunk 10 (once the exception that reached the caller).
  for (int round = 0; round < 5; ++round)
    for (int threads : {1, 2, 3, 8}) {
      std::string what;
      try {
        rvloss::parallel_for(64, threads, 1, [](std::size_t b, std::size_t, int) {
          if (b == 3) std::this_thread::sleep_for(std::chrono::milliseconds(20));
          if (b % 7 == 3) throw std::runtime_error("chunk " + std::to_string(b));
        });
      } catch (const std::runtime_error& e) {
        what = e.what();
      }
      REQUIRE(what == "chunk 3");
    }
}
