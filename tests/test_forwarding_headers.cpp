// Every header at a path of rvloss 0.1's flat layout still compiles (warning-free, as this target
// builds with -Werror) and still gives its API: each is a deprecated forwarding header to its
// new folder (docs/design.md "Layout"). The CUDA backend's are in tests/cuda.
#include <doctest/doctest.h>

#include <type_traits>

#include <rvloss/bev.hpp>
#include <rvloss/clusters.hpp>
#include <rvloss/dbscan.hpp>
#include <rvloss/grf.hpp>
#include <rvloss/hdbscan.hpp>
#include <rvloss/kdtree.hpp>
#include <rvloss/loss.hpp>
#include <rvloss/metrics.hpp>
#include <rvloss/nms.hpp>
#include <rvloss/npy.hpp>
#include <rvloss/parallel.hpp>
#include <rvloss/png.hpp>
#include <rvloss/points.hpp>
#include <rvloss/policy.hpp>
#include <rvloss/runoff.hpp>
#include <rvloss/spatial_order.hpp>
#include <rvloss/synthetic_scene.hpp>
#include <rvloss/votes.hpp>

TEST_CASE("forwarding headers: the old paths give the API of the new ones") {
  const Eigen::MatrixX3d P = Eigen::MatrixX3d::Random(20, 3);
  const rvloss::KdTree<double> tree(P);
  CHECK(tree.size() == 20);
  CHECK(rvloss::spatial_order(P).size() == 20);
  CHECK(rvloss::dbscan(P, 10.0, 1).size() == 20);
  CHECK(rvloss::make_clusters(Eigen::VectorXi::Zero(20)).size() == 1);
  CHECK(rvloss::key_x(rvloss::make_key(-3, 4)) == -3);
  CHECK(rvloss::detail::check_cloud(P, "P") <= 1.0);
  CHECK(rvloss::metrics::bucket_of(-1) == rvloss::metrics::Bucket::background);
  int calls = 0;
  rvloss::parallel_for(3, 1, 1, [&](std::size_t, std::size_t, int) { ++calls; });
  CHECK(calls == 3);
  CHECK(rvloss::npy::dtype_name(rvloss::npy::DType::f32) != nullptr);
  static_assert(sizeof(rvloss::PeakNms) > 0 && sizeof(rvloss::DefaultPolicy) > 0 &&
                    sizeof(rvloss::bev::Options) > 0 && sizeof(rvloss::png::EncodeOptions) > 0 &&
                    sizeof(rvloss::SceneParams) > 0 && sizeof(rvloss::HdbscanParams) > 0 &&
                    sizeof(rvloss::detail::RunoffStorage<float>) > 0 &&
                    sizeof(rvloss::VotePlan) > 0,
                "the forwarding headers declare the types of rvloss 0.1");
  Eigen::MatrixX3d grad;
  CHECK(rvloss::direction_loss(P, rvloss::Points<double>(P), rvloss::Points<double>(P), 1.0, 1.0,
                               &grad) == 0.0);
}

TEST_CASE("deprecated names: the settings structs of rvloss 0.1 are aliases of the *Options") {
  static_assert(std::is_same<rvloss::HdbscanParams, rvloss::HdbscanOptions>::value, "hdbscan");
  static_assert(std::is_same<rvloss::SceneParams, rvloss::SceneOptions>::value, "scene");
  static_assert(std::is_same<rvloss::VoteParams, rvloss::VoteOptions>::value, "policy");
  CHECK(rvloss::HdbscanParams::opensceneflow().min_cluster_size ==
        rvloss::HdbscanOptions::opensceneflow().min_cluster_size);
}
