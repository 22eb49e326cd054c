#include <doctest/doctest.h>

#include <atomic>
#include <limits>
#include <map>
#include <rvloss/vote/clusters.hpp>
#include <thread>
#include <vector>

TEST_CASE("clusters: labels >= 0 group by label, every negative label is a singleton") {
  Eigen::VectorXi c(8);
  c << 7, -1, 3, 7, -1, std::numeric_limits<int>::max(), std::numeric_limits<int>::min(), 3;
  const auto ci = rvloss::make_clusters(c);
  REQUIRE(ci.size() == 6);
  CHECK(ci.labels == std::vector<int>{3, 7, std::numeric_limits<int>::max(), -1, -1,
                                      std::numeric_limits<int>::min()});
  CHECK(ci.offsets == std::vector<std::uint32_t>{0, 2, 4, 5, 6, 7, 8});
  CHECK(ci.order == std::vector<std::uint32_t>{2, 7, 0, 3, 5, 1, 4, 6});
  CHECK(ci.cluster_size(0) == 2);
}

TEST_CASE("clusters: empty, one cluster, all noise") {
  CHECK(rvloss::make_clusters(Eigen::VectorXi(0)).size() == 0);
  const auto one = rvloss::make_clusters(Eigen::VectorXi::Constant(5, 42));
  CHECK(one.size() == 1);
  CHECK(one.cluster_size(0) == 5);
  const auto noise = rvloss::make_clusters(Eigen::VectorXi::Constant(4, -3));
  CHECK(noise.size() == 4);
  CHECK(noise.order == std::vector<std::uint32_t>{0, 1, 2, 3});
}

TEST_CASE("clusters: counting (narrow label range) and sorting (wide range) agree with a map") {
  std::uint64_t state = 99;
  const auto next = [&] {
    state = state * 6364136223846793005ull + 1442695040888963407ull;
    return static_cast<int>(state >> 33);
  };
  for (const int spread : {1, 10, 5000, 2000000000}) {
    Eigen::VectorXi c(3000);
    for (Eigen::Index i = 0; i < c.size(); ++i)
      c[i] = next() % 5 == 0 ? -1 - next() % 3 : 7 + next() % spread;
    std::map<int, std::vector<std::uint32_t>> groups;
    std::vector<std::uint32_t> singles;
    for (Eigen::Index i = 0; i < c.size(); ++i)
      (c[i] >= 0 ? groups[c[i]] : singles).push_back(static_cast<std::uint32_t>(i));
    const auto ci = rvloss::make_clusters(c);
    REQUIRE(ci.size() == groups.size() + singles.size());
    std::size_t k = 0;
    for (const auto& [label, members] : groups) {
      CHECK(ci.labels[k] == label);
      CHECK(std::vector<std::uint32_t>(ci.order.begin() + ci.offsets[k],
                                       ci.order.begin() + ci.offsets[k + 1]) == members);
      ++k;
    }
    for (const std::uint32_t i : singles) {
      CHECK(ci.labels[k] == c[i]);
      CHECK(ci.cluster_size(k) == 1);
      CHECK(ci.order[ci.offsets[k]] == i);
      ++k;
    }
  }
}

TEST_CASE("clusters: labels changed by another thread during the call give a valid index") {
  // The Python bindings read labels in place with the GIL released: another thread may change
  // them mid-call. Whatever was read, the index must be a grouping of all points.
  Eigen::VectorXi c(4000);
  for (Eigen::Index i = 0; i < c.size(); ++i) c[i] = static_cast<int>(i % 7);
  std::atomic<bool> stop{false};
  std::thread writer([&] {
    volatile int* p = c.data();
    for (unsigned k = 0; !stop.load(std::memory_order_relaxed); ++k)
      for (Eigen::Index i = 0; i < c.size(); i += 3)
        p[i] = (k & 1) ? 5000 + static_cast<int>(i) : -1;
  });
  bool valid = true;
  for (int round = 0; round < 300 && valid; ++round) {
    const auto ci = rvloss::make_clusters(c);
    std::vector<int> seen(static_cast<std::size_t>(c.size()), 0);
    valid = ci.offsets.size() == ci.size() + 1 && ci.offsets.front() == 0 &&
            ci.offsets.back() == static_cast<std::uint32_t>(c.size()) &&
            ci.order.size() == static_cast<std::size_t>(c.size());
    for (std::size_t k = 0; valid && k < ci.size(); ++k)
      valid = ci.offsets[k] < ci.offsets[k + 1] && (ci.labels[k] >= 0 || ci.cluster_size(k) == 1);
    for (std::size_t i = 0; valid && i < ci.order.size(); ++i)
      valid = ci.order[i] < seen.size() && ++seen[ci.order[i]] == 1;
  }
  stop = true;
  writer.join();
  CHECK(valid);
}
