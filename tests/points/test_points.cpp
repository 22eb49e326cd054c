#include <doctest/doctest.h>

#include <limits>
#include <rvloss/points/checks.hpp>
#include <rvloss/points/traits.hpp>
#include <vector>

TEST_CASE("points: traits read Eigen matrices of every layout without copies") {
  Eigen::MatrixX3d cm(3, 3);
  cm << 1, 2, 3, 4, 5, 6, 7, 8, 9;
  const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> rm = cm;
  const Eigen::MatrixXf dyn = cm.cast<float>();
  const Eigen::Map<const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor>> map(rm.data(),
                                                                                        3, 3);
  const Eigen::Ref<const Eigen::MatrixX3d> ref(cm);
  const auto block = cm.bottomRows(2);

  CHECK(rvloss::traits::size(cm) == 3);
  CHECK(rvloss::traits::point(cm, 1) == Eigen::Vector3d(4, 5, 6));
  CHECK(rvloss::traits::point(rm, 2) == Eigen::Vector3d(7, 8, 9));
  CHECK(rvloss::traits::point(dyn, 0) == Eigen::Vector3f(1, 2, 3));
  CHECK(rvloss::traits::point(map, 1) == Eigen::Vector3d(4, 5, 6));
  CHECK(rvloss::traits::point(ref, 2) == Eigen::Vector3d(7, 8, 9));
  CHECK(rvloss::traits::size(block) == 2);
  CHECK(rvloss::traits::point(block, 0) == Eigen::Vector3d(4, 5, 6));
  static_assert(std::is_same<rvloss::traits::scalar_t<Eigen::MatrixXf>, float>::value, "");
}

TEST_CASE("points: traits read std::vector of Eigen 3-vectors") {
  const std::vector<Eigen::Vector3f> v{{1, 2, 3}, {4, 5, 6}};
  CHECK(rvloss::traits::size(v) == 2);
  CHECK(rvloss::traits::point(v, 1) == Eigen::Vector3f(4, 5, 6));
  CHECK(rvloss::traits::dims(v) == 3);
}

TEST_CASE("points: check_cloud names the argument for bad shapes and non-finite values") {
  Eigen::MatrixXd four = Eigen::MatrixXd::Zero(5, 4);
  CHECK_THROWS_WITH_AS(rvloss::detail::check_cloud(four, "P0"), doctest::Contains("P0"),
                       rvloss::invalid_argument);
  Eigen::MatrixX3d p = Eigen::MatrixX3d::Zero(5, 3);
  CHECK_NOTHROW(rvloss::detail::check_cloud(p, "P0"));
  CHECK_THROWS_AS(rvloss::detail::check_cloud(p, "F0", 4, "P0"), rvloss::invalid_argument);
  p(3, 1) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH(rvloss::detail::check_cloud(p, "P1"), doctest::Contains("row 3"));
  p(3, 1) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_AS(rvloss::detail::check_cloud(p, "P1"), std::invalid_argument);
}
