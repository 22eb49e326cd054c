// scene_dump: writes a synthetic scene of rvloss::make_scene (ground removed) laid out like
// shared/data/av2-demo: pc0.npy, pc1.npy, flow0.npy (float32) and class0.npy (int32 AV2
// category: cars REGULAR_VEHICLE 18, trucks TRUCK 24, walls, poles and buildings -1).
//
//   scene_dump OUT_DIR SEED

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <string>

#include "rvloss/npy.hpp"
#include "rvloss/synthetic_scene.hpp"

int main(int argc, char** argv) {
  if (argc != 3) {
    std::fprintf(stderr, "usage: scene_dump OUT_DIR SEED\n");
    return 2;
  }
  try {
    const std::string dir = argv[1];
    std::filesystem::create_directories(dir);
    rvloss::SceneParams p;
    p.seed = std::strtoull(argv[2], nullptr, 10);
    const rvloss::ScenePair s = rvloss::make_scene(p);
    Eigen::VectorXi cls(s.P0.rows());
    for (Eigen::Index i = 0; i < cls.size(); ++i) {
      const int id = s.object0[i];
      const auto kind =
          id < 0 ? rvloss::ObjectKind::kWall : s.objects[static_cast<std::size_t>(id)].kind;
      cls[i] = kind == rvloss::ObjectKind::kCar ? 18 : kind == rvloss::ObjectKind::kTruck ? 24 : -1;
    }
    namespace npy = rvloss::npy;
    npy::save_matrix(dir + "/pc0.npy", s.P0.cast<float>());
    npy::save_matrix(dir + "/pc1.npy", s.P1.cast<float>());
    npy::save_matrix(dir + "/flow0.npy", s.flow0.cast<float>());
    npy::save_matrix(dir + "/class0.npy", cls);
    std::printf("%td %td\n", s.P0.rows(), s.P1.rows());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "scene_dump: %s\n", e.what());
    return 1;
  }
  return 0;
}
