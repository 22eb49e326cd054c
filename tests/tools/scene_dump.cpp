// scene_dump: writes a synthetic scene of rvloss::make_scene (ground removed) laid out like
// shared/data/av2-demo: pc0.npy, pc1.npy, flow0.npy (float32) and class0.npy (int32 AV2
// category: cars REGULAR_VEHICLE 18, trucks TRUCK 24, walls, poles and buildings -1), and
// turning0.npy (uint8, 1 on points of vehicles with a non-zero yaw rate). With MAX_YAW_RATE
// (rad/s) every moving vehicle turns, at a yaw rate uniform in +-MAX_YAW_RATE (default: a third
// of them, up to 0.3 rad/s).
//
//   scene_dump OUT_DIR SEED [MAX_YAW_RATE]

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <string>

#include "rvloss/io/npy.hpp"
#include "rvloss/synthetic/scene.hpp"

int main(int argc, char** argv) {
  if (argc != 3 && argc != 4) {
    std::fprintf(stderr, "usage: scene_dump OUT_DIR SEED [MAX_YAW_RATE]\n");
    return 2;
  }
  try {
    const std::string dir = argv[1];
    std::filesystem::create_directories(dir);
    rvloss::SceneOptions p;
    p.seed = std::strtoull(argv[2], nullptr, 10);
    if (argc == 4) {
      p.turning_fraction = 1.0;
      p.max_yaw_rate = std::strtod(argv[3], nullptr);
    }
    const rvloss::ScenePair s = rvloss::make_scene(p);
    Eigen::VectorXi cls(s.P0.rows());
    Eigen::Matrix<std::uint8_t, Eigen::Dynamic, 1> turning(s.P0.rows());
    for (Eigen::Index i = 0; i < cls.size(); ++i) {
      const int id = s.object0[i];
      const auto kind =
          id < 0 ? rvloss::ObjectKind::kWall : s.objects[static_cast<std::size_t>(id)].kind;
      cls[i] = kind == rvloss::ObjectKind::kCar ? 18 : kind == rvloss::ObjectKind::kTruck ? 24 : -1;
      turning[i] = id >= 0 && s.objects[static_cast<std::size_t>(id)].yaw_rate != 0.0;
    }
    namespace npy = rvloss::npy;
    npy::save_matrix(dir + "/pc0.npy", s.P0.cast<float>());
    npy::save_matrix(dir + "/pc1.npy", s.P1.cast<float>());
    npy::save_matrix(dir + "/flow0.npy", s.flow0.cast<float>());
    npy::save_matrix(dir + "/class0.npy", cls);
    npy::save_matrix(dir + "/turning0.npy", turning);
    std::printf("%td %td\n", s.P0.rows(), s.P1.rows());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "scene_dump: %s\n", e.what());
    return 1;
  }
  return 0;
}
