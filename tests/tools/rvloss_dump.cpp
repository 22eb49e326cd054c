// rvloss_dump: writes inputs and outputs of rvloss as .npy for the Python parity checks.
//
//   rvloss_dump scene N SEED OUTDIR          synthetic pair (bench/bench_scene.hpp): P0 P1 F0 c0 c1
//   rvloss_dump dbscan IN.npy OUT.npy EPS MIN_POINTS
//   rvloss_dump compute INDIR OUTDIR [--step S] [--k K] [--no-bidirectional] [--float]
//                                    [--threads T] [--selection votes|consistency]
//                                    [--rigid-model translation|se2]
//   rvloss_dump refine INDIR OUTDIR [the options of compute] [--single-stage]
// compute reads P0 P1 F0 c0 c1 from INDIR and writes loss grad rigid0 free0 flow1 rigid1 free1
// nn (float64, int32 for nn) to OUTDIR and prints the loss, the time and the peak memory;
// refine reads P0 P1 F0 c0, writes rigid free (float64) and prints the time of refine() and of
// its se2 fits; --single-stage takes each cluster's top stage-1 candidate instead (the paper's
// ablation; experiments/results.py).

#include <sys/resource.h>

#include <chrono>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <rvloss/io/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <string>

#include "../../bench/bench_scene.hpp"

namespace {

/// Peak resident set size of this process so far, MiB.
double peak_rss_mib() {
  rusage u{};
  getrusage(RUSAGE_SELF, &u);
  return static_cast<double>(u.ru_maxrss) / 1024.0;
}

[[noreturn]] void usage() {
  std::fprintf(
      stderr,
      "usage: rvloss_dump scene N SEED OUTDIR\n"
      "       rvloss_dump dbscan IN.npy OUT.npy EPS MIN_POINTS\n"
      "       rvloss_dump compute INDIR OUTDIR [--step S] [--k K] [--no-bidirectional] "
      "[--float] [--threads T]\n"
      "                   [--selection votes|consistency] [--rigid-model translation|se2]\n"
      "       rvloss_dump refine INDIR OUTDIR [the options of compute] [--single-stage]\n");
  std::exit(2);
}

template <class Scalar>
int run_compute(const std::string& in, const std::string& out, const rvloss::Options& opt) {
  namespace npy = rvloss::npy;
  const auto P0 = npy::load_matrix<Scalar>(in + "/P0.npy", 3);
  const auto P1 = npy::load_matrix<Scalar>(in + "/P1.npy", 3);
  const auto F0 = npy::load_matrix<Scalar>(in + "/F0.npy", 3);
  const Eigen::VectorXi c0 = npy::load_labels(in + "/c0.npy"),
                        c1 = npy::load_labels(in + "/c1.npy");
  const double rss_inputs = peak_rss_mib();
  const auto r = rvloss::compute(P0, P1, F0, c0, c1, opt);
  const double rss_compute = peak_rss_mib();
  npy::save_matrix(out + "/loss.npy", Eigen::VectorXd::Constant(1, static_cast<double>(r.loss)));
  npy::save_matrix(out + "/grad.npy", r.grad.template cast<double>());
  npy::save_matrix(out + "/rigid0.npy", r.rigid0.template cast<double>());
  npy::save_matrix(out + "/free0.npy", r.free0.template cast<double>());
  npy::save_matrix(out + "/flow1.npy", r.flow1.template cast<double>());
  npy::save_matrix(out + "/rigid1.npy", r.rigid1.template cast<double>());
  npy::save_matrix(out + "/free1.npy", r.free1.template cast<double>());
  npy::save_matrix(out + "/nn.npy", r.nn);
  std::printf(
      "rvloss_dump: L0=%td L1=%td loss=%.9g total_s=%.4f peak_rss_mib: inputs=%.1f "
      "after_compute=%.1f\n",
      P0.rows(), P1.rows(), static_cast<double>(r.loss), r.timings.total, rss_inputs, rss_compute);
  return 0;
}

/// The paper's single-stage ablation: each cluster's rigid flow is its top stage-1 candidate
/// (no stage-2 vote), the free-form flow NN(P0 + rigid, P1) - P0.
template <class Scalar, class Cloud>
rvloss::RefineResult<Scalar> single_stage(const Cloud& P0, const Cloud& P1, const Cloud& F0,
                                          const Eigen::VectorXi& c0, const rvloss::Options& opt) {
  const auto start = std::chrono::steady_clock::now();
  const auto [plan, cand] = rvloss::grf(P0, P1, F0, c0, opt);
  rvloss::RefineResult<Scalar> r;
  r.rigid.setZero(P0.rows(), 3);
  for (std::size_t c = 0; c < plan.clusters.size(); ++c) {
    const Eigen::Matrix<Scalar, 3, 1> t = cand.flow(plan, c, 0).template cast<Scalar>();
    for (std::uint32_t k = plan.clusters.offsets[c]; k < plan.clusters.offsets[c + 1]; ++k)
      r.rigid.row(plan.clusters.order[k]) = t.transpose();
  }
  const rvloss::KdTree<Scalar> tree(P1);
  r.free.resize(P0.rows(), 3);
  for (Eigen::Index i = 0; i < P0.rows(); ++i) {
    const Eigen::Matrix<Scalar, 3, 1> q = (P0.row(i) + r.rigid.row(i)).transpose();
    r.free.row(i) = P1.row(static_cast<Eigen::Index>(tree.nearest(q))) - P0.row(i);
  }
  r.timings.total = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  return r;
}

template <class Scalar>
int run_refine(const std::string& in, const std::string& out, const rvloss::Options& opt,
               bool one_stage) {
  namespace npy = rvloss::npy;
  const auto P0 = npy::load_matrix<Scalar>(in + "/P0.npy", 3);
  const auto P1 = npy::load_matrix<Scalar>(in + "/P1.npy", 3);
  const auto F0 = npy::load_matrix<Scalar>(in + "/F0.npy", 3);
  const Eigen::VectorXi c0 = npy::load_labels(in + "/c0.npy");
  const auto r =
      one_stage ? single_stage<Scalar>(P0, P1, F0, c0, opt) : rvloss::refine(P0, P1, F0, c0, opt);
  npy::save_matrix(out + "/rigid.npy", r.rigid.template cast<double>());
  npy::save_matrix(out + "/free.npy", r.free.template cast<double>());
  std::printf("rvloss_dump: L0=%td L1=%td refine_s=%.6f se2_s=%.6f\n", P0.rows(), P1.rows(),
              r.timings.total, r.timings.se2);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    if (argc < 2) usage();
    const std::string mode = argv[1];
    if (mode == "scene" && argc == 5) {
      const auto p = bench::make_pair(std::stol(argv[2]), std::stoull(argv[3]));
      const std::string out = argv[4];
      rvloss::npy::save_matrix(out + "/P0.npy", p.P0);
      rvloss::npy::save_matrix(out + "/P1.npy", p.P1);
      rvloss::npy::save_matrix(out + "/F0.npy", p.F0);
      rvloss::npy::save_matrix(out + "/c0.npy", p.c0);
      rvloss::npy::save_matrix(out + "/c1.npy", p.c1);
      return 0;
    }
    if (mode == "dbscan" && argc == 6) {
      const auto P = rvloss::npy::load_matrix<double>(argv[2], 3);
      rvloss::npy::save_matrix(argv[3], rvloss::dbscan(P, std::stod(argv[4]), std::stoi(argv[5])));
      return 0;
    }
    if ((mode == "compute" || mode == "refine") && argc >= 4) {
      rvloss::Options opt;
      bool use_float = false, one_stage = false;
      for (int a = 4; a < argc; ++a) {
        const std::string f = argv[a];
        if (f == "--step" && a + 1 < argc)
          opt.voting_step = std::stod(argv[++a]);
        else if (f == "--k" && a + 1 < argc)
          opt.k = std::stoi(argv[++a]);
        else if (f == "--threads" && a + 1 < argc)
          opt.num_threads = std::stoi(argv[++a]);
        else if (f == "--selection" && a + 1 < argc)
          opt.selection = rvloss::selection_from_string(argv[++a]);
        else if (f == "--rigid-model" && a + 1 < argc)
          opt.rigid_model = rvloss::rigid_model_from_string(argv[++a]);
        else if (f == "--no-bidirectional")
          opt.bidirectional = false;
        else if (f == "--float")
          use_float = true;
        else if (f == "--single-stage" && mode == "refine")
          one_stage = true;
        else
          usage();
      }
      if (mode == "refine")
        return use_float ? run_refine<float>(argv[2], argv[3], opt, one_stage)
                         : run_refine<double>(argv[2], argv[3], opt, one_stage);
      return use_float ? run_compute<float>(argv[2], argv[3], opt)
                       : run_compute<double>(argv[2], argv[3], opt);
    }
    usage();
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rvloss_dump: %s\n", e.what());
    return 1;
  }
}
