#include <doctest/doctest.h>

#include <algorithm>
#include <cmath>
#include <rvloss/ann/kdtree.hpp>
#include <rvloss/util/parallel.hpp>
#include <type_traits>
#include <vector>

#include "scenes.hpp"

namespace {

template <class Mat, class Vec>
std::uint32_t brute_nearest(const Mat& Q, const Vec& q) {
  using S = typename Mat::Scalar;
  std::uint32_t best = 0;
  S bd = std::numeric_limits<S>::max();
  for (Eigen::Index j = 0; j < Q.rows(); ++j) {
    S d = 0;
    for (int a = 0; a < 3; ++a) d += (q[a] - Q(j, a)) * (q[a] - Q(j, a));
    if (d < bd) bd = d, best = static_cast<std::uint32_t>(j);
  }
  return best;
}

template <class S>
Eigen::Matrix<S, Eigen::Dynamic, 3> random_cloud(int n, double scale, double offset,
                                                 std::uint64_t seed) {
  scenes::Rng rng(seed);
  Eigen::Matrix<S, Eigen::Dynamic, 3> m(n, 3);
  for (int i = 0; i < n; ++i)
    for (int a = 0; a < 3; ++a) m(i, a) = static_cast<S>(offset + rng.uniform(-scale, scale));
  return m;
}

template <class S>
void check_against_brute(const Eigen::Matrix<S, Eigen::Dynamic, 3>& Q,
                         const Eigen::Matrix<S, Eigen::Dynamic, 3>& queries) {
  const rvloss::KdTree<S> tree(Q);
  scenes::Rng rng(99);
  for (Eigen::Index i = 0; i < queries.rows(); ++i) {
    const Eigen::Matrix<S, 3, 1> q = queries.row(i).transpose();
    const auto expect = brute_nearest(Q, q);
    REQUIRE(tree.nearest(q) == expect);
    const auto hint = static_cast<std::uint32_t>(rng.below(static_cast<int>(Q.rows())));
    REQUIRE(tree.nearest(q, hint) == expect);
    // The position API gives the same answers.
    const auto at = tree.position_of(expect);
    REQUIRE(tree.index_at(at) == expect);
    REQUIRE(tree.point_at(at) == tree.point(expect));
    REQUIRE(tree.squared_distance_at(q.data(), at) == tree.squared_distance(q.data(), expect));
    REQUIRE(tree.nearest_position(q) == at);
    REQUIRE(tree.nearest_position(q, tree.position_of(hint)) == at);
    REQUIRE(tree.nearest_position(q, at) == at);
  }
}

// Tree positions and point indices do not convert into each other: each accessor takes only its
// own kind.
template <class Arg, class = void>
struct takes_position : std::false_type {};
template <class Arg>
struct takes_position<Arg, std::void_t<decltype(std::declval<const rvloss::KdTree<float>&>()
                                                    .point_at(std::declval<Arg>()))>>
    : std::true_type {};
template <class Arg, class = void>
struct takes_index : std::false_type {};
template <class Arg>
struct takes_index<Arg, std::void_t<decltype(std::declval<const rvloss::KdTree<float>&>().point(
                            std::declval<Arg>()))>> : std::true_type {};
static_assert(takes_position<rvloss::TreePos>::value && !takes_position<std::uint32_t>::value &&
              !takes_position<int>::value);
static_assert(takes_index<std::uint32_t>::value && !takes_index<rvloss::TreePos>::value);
static_assert(!std::is_convertible_v<std::uint32_t, rvloss::TreePos> &&
              !std::is_convertible_v<rvloss::TreePos, std::uint32_t>);
static_assert(std::is_same_v<decltype(std::declval<const rvloss::KdTree<double>&>()
                                          .nearest_position(std::declval<Eigen::Vector3d>())),
                             rvloss::TreePos>);

}  // namespace

TEST_CASE("kdtree: nearest equals brute force on random clouds (float and double)") {
  check_against_brute<double>(random_cloud<double>(3000, 10, 0, 1),
                              random_cloud<double>(500, 12, 0, 2));
  check_against_brute<float>(random_cloud<float>(3000, 10, 0, 3),
                             random_cloud<float>(500, 12, 0, 4));
}

TEST_CASE("kdtree: a rebuilt or cleared tree answers like a new one") {
  // Larger, smaller, empty and again larger clouds through one tree, keeping its build buffers
  // or not, and after clear().
  rvloss::KdTree<double> tree;
  CHECK(tree.empty());
  const auto queries = random_cloud<double>(300, 12, 0, 21);
  const auto check = [&](const Eigen::MatrixX3d& Q) {
    REQUIRE(tree.size() == Q.rows());
    const rvloss::KdTree<double> fresh(Q);
    CHECK(tree.leaf_order() == fresh.leaf_order());
    scenes::Rng rng(7);
    for (Eigen::Index i = 0; i < queries.rows(); ++i) {
      const Eigen::Vector3d q = queries.row(i).transpose();
      const auto expect = brute_nearest(Q, q);
      REQUIRE(tree.nearest(q) == expect);
      REQUIRE(tree.nearest(q, static_cast<std::uint32_t>(rng.below(static_cast<int>(Q.rows())))) ==
              expect);
      REQUIRE(tree.point(expect) == Eigen::Vector3d(Q.row(expect).transpose()));
      std::uint32_t idx[5];
      double dist[5];
      const std::size_t k = tree.knn(q, 5, idx, dist);
      REQUIRE(k == std::min<std::size_t>(5, static_cast<std::size_t>(Q.rows())));
      CHECK(dist[0] == doctest::Approx((Q.row(expect).transpose() - q).squaredNorm()));
    }
  };
  int seed = 30;
  for (const int n : {3000, 500, 1, 4000, 20}) {
    const Eigen::MatrixX3d Q = random_cloud<double>(n, 10, 0, static_cast<std::uint64_t>(++seed));
    tree.rebuild(Q, n % 2 == 0);
    check(Q);
  }
  tree.rebuild(Eigen::MatrixX3d(0, 3));
  CHECK(tree.empty());
  CHECK(tree.leaf_order().empty());
  const Eigen::MatrixX3d A = random_cloud<double>(800, 10, 0, 40);
  tree.rebuild(
      A.rows(), [&](Eigen::Index i) { return Eigen::Vector3d(A.row(i).transpose()); }, false);
  check(A);
  tree.clear();
  CHECK(tree.empty());
  std::uint32_t idx[2];
  double dist[2];
  CHECK(tree.knn(Eigen::Vector3d::Zero(), 2, idx, dist) == 0);
  int visited = 0;
  tree.radius_visit(Eigen::Vector3d::Zero(), 1e6, [&](std::uint32_t) { ++visited; });
  CHECK(visited == 0);
  tree.rebuild(A);
  check(A);
}

TEST_CASE("kdtree: 1e5-metre coordinates") {
  check_against_brute<double>(random_cloud<double>(2000, 30, 1e5, 5),
                              random_cloud<double>(300, 30, 1e5, 6));
  check_against_brute<float>(random_cloud<float>(2000, 30, -1e5, 7),
                             random_cloud<float>(300, 30, -1e5, 8));
}

TEST_CASE("kdtree: duplicates and grid ties go to the smallest index whatever the hint") {
  // A 10 x 10 x 10 integer grid, every point twice; queries at cell centres and midpoints are
  // equidistant to 2, 4 or 8 points.
  Eigen::MatrixX3d Q(2000, 3);
  for (int i = 0; i < 1000; ++i) {
    Q.row(i) << i % 10, (i / 10) % 10, i / 100;
    Q.row(i + 1000) = Q.row(i);
  }
  const rvloss::KdTree<double> tree(Q);
  for (int i = 0; i < 200; ++i) {
    const Eigen::Vector3d q(0.5 + i % 9, (i / 9) % 9 + (i % 2 ? 0.5 : 0.0), (i % 4) * 1.0);
    const auto expect = brute_nearest(Q, q);
    CHECK(expect < 1000);
    REQUIRE(tree.nearest(q) == expect);
    for (std::uint32_t hint : {0u, 999u, 1500u, 1999u}) REQUIRE(tree.nearest(q, hint) == expect);
  }
}

TEST_CASE("kdtree: knn, radius search and batched queries against brute force") {
  const auto Q = random_cloud<double>(1500, 5, 0, 11);
  const auto queries = random_cloud<double>(200, 5, 0, 12);
  const rvloss::KdTree<double> tree(Q);
  for (Eigen::Index i = 0; i < queries.rows(); ++i) {
    const Eigen::Vector3d q = queries.row(i).transpose();
    std::vector<double> d(static_cast<std::size_t>(Q.rows()));
    for (Eigen::Index j = 0; j < Q.rows(); ++j)
      d[static_cast<std::size_t>(j)] = (Q.row(j).transpose() - q).squaredNorm();
    std::vector<double> sorted = d;
    std::sort(sorted.begin(), sorted.end());
    std::uint32_t idx[7];
    double dist[7];
    REQUIRE(tree.knn(q, 7, idx, dist) == 7);
    for (int a = 0; a < 7; ++a)
      CHECK(dist[a] == doctest::Approx(sorted[static_cast<std::size_t>(a)]));
    const double r2 = 0.8;
    std::vector<std::uint32_t> found;
    tree.radius_visit(q, r2, [&](std::uint32_t j) { found.push_back(j); });
    std::sort(found.begin(), found.end());
    std::vector<std::uint32_t> expect;
    for (std::size_t j = 0; j < d.size(); ++j)
      if (d[j] <= r2) expect.push_back(static_cast<std::uint32_t>(j));
    REQUIRE(found == expect);
  }
  std::vector<std::uint32_t> one(200), two(200);
  auto query = [&](std::size_t i) {
    return Eigen::Vector3d(queries.row(static_cast<Eigen::Index>(i)).transpose());
  };
  tree.nearest_batch(200, query, one.data(), 1);
  tree.nearest_batch(200, query, two.data(), 2);
  CHECK(one == two);
  // Any visiting order gives the same answers.
  std::vector<std::uint32_t> order(200), three(200);
  for (std::uint32_t i = 0; i < 200; ++i) order[i] = (i * 37u) % 200u;
  tree.nearest_batch(200, query, three.data(), 2, order.data());
  CHECK(one == three);
  for (std::size_t i = 0; i < one.size(); ++i) REQUIRE(one[i] == brute_nearest(Q, query(i)));
}

TEST_CASE("kdtree: single point and derived clouds") {
  Eigen::MatrixX3d one(1, 3);
  one << 1, 2, 3;
  const rvloss::KdTree<double> tree(one);
  CHECK(tree.size() == 1);
  CHECK(tree.nearest(Eigen::Vector3d(100, -4, 0)) == 0);
  const rvloss::KdTree<float> sum(
      2, [](Eigen::Index i) { return Eigen::Vector3f(static_cast<float>(i), 0, 0); });
  CHECK(sum.point(1) == Eigen::Vector3f(1, 0, 0));
  CHECK(sum.nearest(Eigen::Vector3f(0.9f, 0, 0)) == 1);
}

TEST_CASE("kdtree: degenerate clouds: one repeated point, a line, walls of equal coordinates") {
  // 600 copies of one point: every query's nearest is index 0, knn and radius see them all.
  const Eigen::MatrixX3d same = Eigen::RowVector3d(1.5, -2, 0.25).replicate(600, 1);
  check_against_brute<double>(same, random_cloud<double>(50, 5, 0, 51));
  const rvloss::KdTree<double> tree(same);
  std::vector<std::uint32_t> order = tree.leaf_order();
  std::sort(order.begin(), order.end());
  for (std::uint32_t i = 0; i < order.size(); ++i) REQUIRE(order[i] == i);
  std::uint32_t idx[4];
  double dist[4];
  REQUIRE(tree.knn(Eigen::Vector3d(0, 0, 0), 4, idx, dist) == 4);
  for (const double d : dist) CHECK(d == doctest::Approx(1.5 * 1.5 + 4 + 0.25 * 0.25));
  int visited = 0;
  tree.radius_visit(Eigen::Vector3d(1.5, -2, 0.25), 0, [&](std::uint32_t) { ++visited; });
  CHECK(visited == 600);
  // Points on a line (two axes without extent), and on a few walls x = const (a split plane
  // holds many points; float too).
  Eigen::MatrixX3d line(1000, 3), walls(2000, 3);
  scenes::Rng rng(53);
  for (int i = 0; i < 1000; ++i) line.row(i) << 0.01 * (i % 500), 0, 0;
  for (int i = 0; i < 2000; ++i)
    walls.row(i) << i % 8, std::floor(rng.uniform(0, 40)) * 0.25, std::floor(rng.uniform(0, 8));
  check_against_brute<double>(line, random_cloud<double>(200, 6, 0, 54));
  check_against_brute<double>(walls, random_cloud<double>(300, 10, 4, 55));
  check_against_brute<float>(walls.cast<float>(), random_cloud<float>(300, 10, 4, 56));
}

TEST_CASE("kdtree: knn and radius search from several threads at once on a new tree") {
  const auto Q = random_cloud<double>(5000, 5, 0, 61);
  const auto queries = random_cloud<double>(400, 5, 0, 62);
  const rvloss::KdTree<double> tree(Q);
  std::vector<std::size_t> counts(400), firsts(400);
  rvloss::parallel_for(400, 4, 1, [&](std::size_t b, std::size_t e, int) {
    for (std::size_t i = b; i < e; ++i) {
      const Eigen::Vector3d q = queries.row(static_cast<Eigen::Index>(i)).transpose();
      tree.radius_visit(q, 0.25, [&](std::uint32_t) { ++counts[i]; });
      std::uint32_t idx[1];
      double dist[1];
      tree.knn(q, 1, idx, dist);
      firsts[i] = idx[0];
    }
  });
  for (std::size_t i = 0; i < 400; ++i) {
    const Eigen::Vector3d q = queries.row(static_cast<Eigen::Index>(i)).transpose();
    std::size_t expect = 0;
    for (Eigen::Index j = 0; j < Q.rows(); ++j)
      expect += (Q.row(j).transpose() - q).squaredNorm() <= 0.25;
    REQUIRE(counts[i] == expect);
    REQUIRE(firsts[i] == brute_nearest(Q, q));
  }
}
