// hdbscan_dump: runs rvloss::hdbscan on an (N, 3) .npy cloud and writes the labels as an int32
// (N,) .npy; prints "clusters=C noise=Z seconds=S" (S: fastest of --repeat runs, I/O excluded).
//
//   hdbscan_dump IN.npy OUT.npy [--min-cluster-size N] [--min-samples N] [--epsilon E]
//                [--alpha A] [--method eom|leaf] [--allow-single-cluster]
//                [--preset default|opensceneflow|opensceneflow_cluster] [--threads T]
//                [--repeat R] [--probabilities PROB.npy] [--all PREFIX]
//
// --all PREFIX also writes every other output: PREFIX_probabilities.npy (float64),
// PREFIX_persistence.npy (float64), PREFIX_ct_parent.npy, PREFIX_ct_child.npy,
// PREFIX_ct_lambda.npy (float64) and PREFIX_ct_size.npy (the condensed tree), so that two
// builds can be compared byte for byte.

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <limits>
#include <string>

#include "rvloss/cluster/hdbscan.hpp"
#include "rvloss/io/npy.hpp"

namespace {

[[noreturn]] void usage(const char* why) {
  std::fprintf(stderr,
               "hdbscan_dump: %s\nusage: hdbscan_dump IN.npy OUT.npy [--min-cluster-size N] "
               "[--min-samples N] [--epsilon E] [--alpha A] [--method eom|leaf] "
               "[--allow-single-cluster] [--preset default|opensceneflow|opensceneflow_cluster] "
               "[--threads T] [--repeat R] [--probabilities PROB.npy] [--all PREFIX]\n",
               why);
  std::exit(2);
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 3) usage("need IN.npy and OUT.npy");
  const std::string in = argv[1], out = argv[2];
  rvloss::HdbscanOptions params;
  int repeat = 1;
  std::string prob_path, all_prefix;
  for (int i = 3; i < argc; ++i) {
    const std::string a = argv[i];
    auto value = [&]() -> std::string {
      if (i + 1 >= argc) usage(("missing value for " + a).c_str());
      return argv[++i];
    };
    if (a == "--min-cluster-size") {
      params.min_cluster_size = std::stoi(value());
    } else if (a == "--min-samples") {
      params.min_samples = std::stoi(value());
    } else if (a == "--epsilon") {
      params.cluster_selection_epsilon = std::stod(value());
    } else if (a == "--alpha") {
      params.alpha = std::stod(value());
    } else if (a == "--method") {
      const std::string m = value();
      if (m == "eom")
        params.cluster_selection_method = rvloss::ClusterSelection::eom;
      else if (m == "leaf")
        params.cluster_selection_method = rvloss::ClusterSelection::leaf;
      else
        usage("--method must be eom or leaf");
    } else if (a == "--allow-single-cluster") {
      params.allow_single_cluster = true;
    } else if (a == "--preset") {
      const std::string p = value();
      const int threads = params.num_threads;
      if (p == "default")
        params = rvloss::HdbscanOptions{};
      else if (p == "opensceneflow")
        params = rvloss::HdbscanOptions::opensceneflow();
      else if (p == "opensceneflow_cluster")
        params = rvloss::HdbscanOptions::opensceneflow_cluster();
      else
        usage("unknown --preset");
      params.num_threads = threads;
    } else if (a == "--threads") {
      params.num_threads = std::stoi(value());
    } else if (a == "--repeat") {
      repeat = std::max(1, std::stoi(value()));
    } else if (a == "--probabilities") {
      prob_path = value();
    } else if (a == "--all") {
      all_prefix = value();
    } else {
      usage(("unknown option " + a).c_str());
    }
  }
  try {
    const auto points = rvloss::npy::load_matrix<double>(in, 3);
    rvloss::HdbscanResult result;
    double best = std::numeric_limits<double>::infinity();
    for (int r = 0; r < repeat; ++r) {
      const auto t0 = std::chrono::steady_clock::now();
      result = rvloss::hdbscan_full(points, params);
      const auto t1 = std::chrono::steady_clock::now();
      best = std::min(best, std::chrono::duration<double>(t1 - t0).count());
    }
    rvloss::npy::save_matrix(out, result.labels);
    if (!prob_path.empty()) rvloss::npy::save_matrix(prob_path, result.probabilities);
    if (!all_prefix.empty()) {
      const rvloss::HdbscanCondensedTree& ct = result.condensed_tree;
      rvloss::npy::save_matrix(all_prefix + "_probabilities.npy", result.probabilities);
      rvloss::npy::save_matrix(all_prefix + "_persistence.npy", result.cluster_persistence);
      rvloss::npy::save_matrix(all_prefix + "_ct_parent.npy", ct.parent);
      rvloss::npy::save_matrix(all_prefix + "_ct_child.npy", ct.child);
      rvloss::npy::save_matrix(all_prefix + "_ct_lambda.npy", ct.lambda);
      rvloss::npy::save_matrix(all_prefix + "_ct_size.npy", ct.child_size);
    }
    std::printf("clusters=%d noise=%ld seconds=%.6f\n", result.num_clusters,
                static_cast<long>((result.labels.array() < 0).count()), best);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "hdbscan_dump: %s\n", e.what());
    return 1;
  }
  return 0;
}
