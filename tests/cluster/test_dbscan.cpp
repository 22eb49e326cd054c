#include <doctest/doctest.h>

#include <rvloss/cluster/dbscan.hpp>
#include <vector>

#include "scenes.hpp"

namespace {

// O(n^2) DBSCAN with the same visiting order.
Eigen::VectorXi brute_dbscan(const Eigen::MatrixX3d& P, double eps, int min_points) {
  const Eigen::Index n = P.rows();
  std::vector<std::vector<Eigen::Index>> nb(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j)
      if ((P.row(i) - P.row(j)).squaredNorm() <= eps * eps)
        nb[static_cast<std::size_t>(i)].push_back(j);
  auto core = [&](Eigen::Index i) {
    return static_cast<int>(nb[static_cast<std::size_t>(i)].size()) >= min_points;
  };
  Eigen::VectorXi l = Eigen::VectorXi::Constant(n, -1);
  int next = 0;
  for (Eigen::Index s = 0; s < n; ++s) {
    if (!core(s) || l[s] >= 0) continue;
    const int id = next++;
    l[s] = id;
    std::vector<Eigen::Index> q{s};
    for (std::size_t f = 0; f < q.size(); ++f)
      for (auto j : nb[static_cast<std::size_t>(q[f])])
        if (l[j] < 0) {
          l[j] = id;
          if (core(j)) q.push_back(j);
        }
  }
  return l;
}

}  // namespace

TEST_CASE("dbscan: two blobs and noise, equal to brute force") {
  scenes::Rng rng(1);
  Eigen::MatrixX3d P(230, 3);
  for (int i = 0; i < 100; ++i) P.row(i) << rng.uniform(0, 1), rng.uniform(0, 1), rng.uniform(0, 1);
  for (int i = 100; i < 200; ++i)
    P.row(i) << rng.uniform(5, 6), rng.uniform(0, 1), rng.uniform(0, 1);
  for (int i = 200; i < 230; ++i)
    P.row(i) << rng.uniform(-50, 50), rng.uniform(20, 80), rng.uniform(0, 9);
  const Eigen::VectorXi l = rvloss::dbscan(P, 0.5, 5);
  CHECK(l.maxCoeff() == 1);
  CHECK(l[0] == 0);
  CHECK(l[150] == 1);
  CHECK((l.tail(30).array() == -1).all());
  CHECK(l == brute_dbscan(P, 0.5, 5));
  CHECK(l == rvloss::dbscan(P, 0.5, 5, 1));
}

TEST_CASE("dbscan: random clouds equal brute force for several eps and min_points") {
  for (std::uint64_t seed = 2; seed < 8; ++seed) {
    const auto s = scenes::random_scene(seed, 5, 40, 60, 0.0);
    for (double eps : {0.3, 0.7, 2.0})
      for (int m : {1, 3, 8})
        REQUIRE(rvloss::dbscan(s.P0, eps, m, 2) == brute_dbscan(s.P0, eps, m));
  }
}

TEST_CASE("dbscan: edge cases and errors") {
  CHECK(rvloss::dbscan(Eigen::MatrixX3d(0, 3), 1.0, 3).size() == 0);
  const Eigen::MatrixX3d same = Eigen::MatrixX3d::Constant(10, 3, 2.5);
  CHECK((rvloss::dbscan(same, 0.1, 10).array() == 0).all());
  CHECK((rvloss::dbscan(same, 0.1, 11).array() == -1).all());
  CHECK_THROWS_WITH_AS(rvloss::dbscan(same, 0.0, 3), doctest::Contains("eps"),
                       rvloss::invalid_argument);
  CHECK_THROWS_WITH_AS(rvloss::dbscan(same, 1.0, 0), doctest::Contains("min_points"),
                       rvloss::invalid_argument);
  Eigen::MatrixX3d bad = same;
  bad(4, 2) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH_AS(rvloss::dbscan(bad, 1.0, 3), doctest::Contains("points"),
                       rvloss::invalid_argument);
}
