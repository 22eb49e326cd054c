// metrics_dump: rvloss::metrics over one or more frames, written as the JSON of
// rvloss::metrics::to_json. Each FRAME_DIR holds pc.npy (N, 3), pred.npy (N, 3), gt.npy (N, 3)
// float32 or float64 and classes.npy (N,) int32, and optionally valid.npy (N,) bool/uint8.
//
//   metrics_dump OUT.json FRAME_DIR... [--preset official|opensceneflow]

#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "rvloss/eval/metrics.hpp"
#include "rvloss/io/npy.hpp"

int main(int argc, char** argv) {
  namespace npy = rvloss::npy;
  namespace m = rvloss::metrics;
  std::string out;
  std::vector<std::string> frames;
  m::Options opt;
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    if (a == "--preset" && i + 1 < argc) {
      const std::string p = argv[++i];
      if (p == "opensceneflow") {
        opt = m::Options::opensceneflow();
      } else if (p != "official") {
        std::fprintf(stderr, "metrics_dump: unknown preset %s\n", p.c_str());
        return 2;
      }
    } else if (out.empty()) {
      out = a;
    } else {
      frames.push_back(a);
    }
  }
  if (out.empty() || frames.empty()) {
    std::fprintf(stderr,
                 "usage: metrics_dump OUT.json FRAME_DIR... [--preset official|opensceneflow]\n");
    return 2;
  }
  try {
    m::Accumulator acc(opt);
    for (const std::string& d : frames) {
      // float32 inputs stay float32, so speeds and errors round as the official float32 numpy.
      const auto P = npy::load_matrix<float>(d + "/pc.npy", 3);
      const auto pred = npy::load_matrix<float>(d + "/pred.npy", 3);
      const auto gt = npy::load_matrix<float>(d + "/gt.npy", 3);
      const Eigen::VectorXi classes = npy::load_labels(d + "/classes.npy");
      Eigen::VectorXi valid;
      if (std::filesystem::exists(d + "/valid.npy")) valid = npy::load_labels(d + "/valid.npy");
      acc.add(P, pred, gt, classes, valid);
    }
    std::ofstream f(out);
    f << m::to_json(acc.report()) << "\n";
    if (!f) throw std::runtime_error("cannot write " + out);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "metrics_dump: %s\n", e.what());
    return 1;
  }
  return 0;
}
