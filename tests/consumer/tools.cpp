// The installed tools component (rvloss::tools): a synthetic scene written and read back as .npy
// and drawn as a PNG file.
#include <cstdio>
#include <rvloss/io/npy.hpp>
#include <rvloss/io/png.hpp>
#include <rvloss/synthetic/scene.hpp>
#include <rvloss/viz/bev.hpp>
#include <string>

int main(int argc, char** argv) {
  if (argc != 2) return 2;
  const std::string dir = argv[1];
  rvloss::SceneOptions o;
  o.azimuth_steps = 200;
  const rvloss::ScenePair s = rvloss::make_scene(o);
  rvloss::npy::save_matrix(dir + "_P0.npy", s.P0);
  const Eigen::MatrixXd back = rvloss::npy::load_matrix<double>(dir + "_P0.npy", 3);
  rvloss::bev::write_figure(dir + "_flow.png", s.P0.cast<float>(), {s.flow0.cast<float>()},
                            {"ground truth"});
  std::FILE* f = std::fopen((dir + "_flow.png").c_str(), "rb");
  unsigned char sig[8] = {};
  const bool png = f && std::fread(sig, 1, 8, f) == 8 && sig[0] == 0x89 && sig[1] == 'P';
  if (f) std::fclose(f);
  std::printf("tools: %td points, .npy round trip %s, PNG %s\n", s.P0.rows(),
              back == s.P0 ? "identical" : "DIFFERENT", png ? "written" : "MISSING");
  return back == s.P0 && png ? 0 : 1;
}
