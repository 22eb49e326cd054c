// png_frame: the bird's-eye view of a refined frame (experiments/results.py): the non-ground
// points of DIR/pc0.npy coloured by the predicted flow DIR/FLOW.npy, the refined rigid and
// free-form flows and the ground truth DIR/flow0.npy, side by side.
//
//   png_frame OUT.png RESOLUTION DIR FLOW RIGID.npy FREE.npy

#include <cstdio>
#include <exception>
#include <filesystem>
#include <rvloss/io/npy.hpp>
#include <rvloss/viz/bev.hpp>
#include <string>
#include <vector>

int main(int argc, char** argv) {
  if (argc != 7) {
    std::fprintf(stderr, "usage: png_frame OUT.png RESOLUTION DIR FLOW RIGID.npy FREE.npy\n");
    return 2;
  }
  try {
    namespace npy = rvloss::npy;
    const std::string dir = argv[3];
    const auto P = npy::load_matrix<float>(dir + "/pc0.npy", 3);
    Eigen::VectorXi keep = Eigen::VectorXi::Ones(P.rows());
    if (std::filesystem::exists(dir + "/ground0.npy"))
      keep = 1 - npy::load_labels(dir + "/ground0.npy").array();
    const auto rows = [&](const std::string& path) {
      const auto m = npy::load_matrix<float>(path, 3);
      rvloss::Points<float> out((keep.array() != 0).count(), 3);
      for (Eigen::Index i = 0, r = 0; i < m.rows(); ++i)
        if (keep[i]) out.row(r++) = m.row(i);
      return out;
    };
    rvloss::bev::Options opt;
    opt.resolution = std::stod(argv[2]);
    rvloss::bev::write_figure(argv[1], rows(dir + "/pc0.npy"),
                              {rows(dir + "/" + argv[4] + ".npy"), rows(argv[5]), rows(argv[6]),
                               rows(dir + "/flow0.npy")},
                              {"predicted", "refined rigid", "refined free-form", "ground truth"},
                              opt);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "png_frame: %s\n", e.what());
    return 1;
  }
}
