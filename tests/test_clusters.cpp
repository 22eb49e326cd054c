#include <doctest/doctest.h>

#include <limits>
#include <rvloss/clusters.hpp>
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
