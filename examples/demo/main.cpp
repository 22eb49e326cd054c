// rvloss_demo: RVLoss on a LiDAR pair, with the end-point error of the guidance and of the
// refined rigid and free-form flows.
//
//   rvloss_demo                 synthetic scene generated in code (ground removed, moving
//                               cars and trucks, static structures), guidance = a half-trained
//                               predictor: 0.7 x ground truth + 0.08 m noise
//   rvloss_demo --data DIR      a real pair laid out like shared/data/av2-demo: pc0 pc1 ground0
//                               ground1 flow0 estimate0 (.npy); ground points are dropped and
//                               estimate0 is the guidance (the flow refined)
// Clusters: --cluster hdbscan (default: OpenSceneFlow's HDBSCAN, min_cluster_size 20,
//           cluster_selection_epsilon 0.7 m) or --cluster dbscan (--eps, --min-points)
// Options: `rvloss_demo --help` lists them with their defaults (parser() below).

#include <algorithm>
#include <array>
#include <chrono>
#include <cstdio>
#include <exception>
#include <rvloss/io/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <rvloss/synthetic/scene.hpp>
#include <rvloss/viz/bev.hpp>
#include <string>
#include <vector>

#include "../common/cli.hpp"
#include "../common/clustering.hpp"

namespace {

using Cloud = Eigen::Matrix<float, Eigen::Dynamic, 3>;

struct Pair {
  Cloud P0, P1, F0, gt0;
  std::string name;
  std::string guidance;  ///< what F0 is
};

struct Args {
  std::string data;
  rvloss::Options opt;
  examples::Clustering clustering;
  std::uint64_t seed = 1;
  std::string png;
  rvloss::bev::Options bev;
  bool help = false;
};

/// The options of rvloss_demo, setting the fields of `a`.
cli::Parser parser(Args& a) {
  cli::Parser p("rvloss_demo",
                "RVLoss on a LiDAR pair; prints the end-point error of the guidance flow and of "
                "the refined rigid and free-form flows against ground truth.");
  p.text("--data", "DIR", a.data,
         "real pair laid out like ../shared/data/av2-demo (pc0 pc1 ground0 ground1 flow0 "
         "estimate0 .npy)")
      .default_text("none: a synthetic scene made in code, seed --seed");
  a.clustering.declare(p, "HDBSCAN (OpenSceneFlow preset) or DBSCAN");
  examples::declare_vote_options(p, a.opt);
  p.integer("--seed", "N", a.seed, "seed of the synthetic scene");
  p.flag("--forward-only", "the forward term only", [&a] {
     a.opt.bidirectional = false;
   }).default_text("off: bidirectional");
  p.text("--png", "FILE", a.png,
         "bird's-eye view of guidance, refined rigid, refined free-form and ground-truth flows "
         "side by side");
  p.number("--png-resolution", "R", a.bev.resolution, "metres per pixel of --png");
  return p;
}

using examples::select_rows;

Pair synthetic(std::uint64_t seed) {
  rvloss::SceneOptions params;
  params.seed = seed;
  const rvloss::ScenePair s = rvloss::make_scene(params);
  Pair p{s.P0.cast<float>(),
         s.P1.cast<float>(),
         Cloud(),
         s.flow0.cast<float>(),
         "synthetic scene (seed " + std::to_string(seed) + ")",
         "a half-trained predictor made from the ground truth:\n"
         "        0.7 x ground truth + Gaussian noise of 0.08 m per axis"};
  rvloss::SplitMix64 rng(seed + 1000);
  p.F0 = 0.7f * p.gt0;
  for (Eigen::Index i = 0; i < p.F0.rows(); ++i)
    for (int a = 0; a < 3; ++a) p.F0(i, a) += static_cast<float>(0.08 * rng.gaussian());
  return p;
}

Pair real(const std::string& dir) {
  namespace npy = rvloss::npy;
  const Eigen::VectorXi keep0 = 1 - npy::load_labels(dir + "/ground0.npy").array();
  const Eigen::VectorXi keep1 = 1 - npy::load_labels(dir + "/ground1.npy").array();
  Pair p;
  p.P0 = select_rows(npy::load_matrix<float>(dir + "/pc0.npy", 3), keep0);
  p.P1 = select_rows(npy::load_matrix<float>(dir + "/pc1.npy", 3), keep1);
  p.F0 = select_rows(npy::load_matrix<float>(dir + "/estimate0.npy", 3), keep0);
  p.gt0 = select_rows(npy::load_matrix<float>(dir + "/flow0.npy", 3), keep0);
  p.name = dir + " (ground removed, estimate0 as guidance)";
  p.guidance =
      "estimate0.npy of the pair (on av2-demo the flow that ICP-Flow predicted,\n"
      "        a realistic network output)";
  return p;
}

/// Dynamic points: ground-truth motion of at least this many metres per frame.
constexpr float kDynamic = 0.05f;

/// Mean end-point error |flow - gt| (m) on dynamic and static points: {dynamic, static}.
std::array<double, 2> epe(const Cloud& flow, const Cloud& gt) {
  double sum[2] = {0, 0};
  long count[2] = {0, 0};
  for (Eigen::Index i = 0; i < gt.rows(); ++i) {
    const int dynamic = gt.row(i).norm() >= kDynamic;
    sum[dynamic] += static_cast<double>((flow.row(i) - gt.row(i)).norm());
    ++count[dynamic];
  }
  auto mean = [&](int d) { return count[d] ? sum[d] / static_cast<double>(count[d]) : 0.0; };
  return {mean(1), mean(0)};
}

double ms_since(std::chrono::steady_clock::time_point t0) {
  return 1e3 * std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

}  // namespace

int main(int argc, char** argv) {
  constexpr const char* tool = "rvloss_demo";
  try {
    const Args args = cli::parse_args<Args>(cli::arguments(argc, argv), parser);
    if (args.help) {
      std::fputs(cli::usage_of<Args>(parser).c_str(), stdout);
      return 0;
    }
    auto t0 = std::chrono::steady_clock::now();
    const Pair p = args.data.empty() ? synthetic(args.seed) : real(args.data);
    std::printf("rvloss demo: %s\n", p.name.c_str());
    std::printf("[1/3] loaded %td + %td points in %.1f ms\n", p.P0.rows(), p.P1.rows(),
                ms_since(t0));

    t0 = std::chrono::steady_clock::now();
    const Eigen::VectorXi c0 =
                              examples::cluster_labels(p.P0, args.clustering, args.opt.num_threads),
                          c1 =
                              examples::cluster_labels(p.P1, args.clustering, args.opt.num_threads);
    std::printf("[2/3] %s: %d + %d clusters, %td + %td unclustered points in %.1f ms\n",
                args.clustering.name().c_str(), c0.maxCoeff() + 1, c1.maxCoeff() + 1,
                (c0.array() < 0).count(), (c1.array() < 0).count(), ms_since(t0));

    const auto r = rvloss::compute(p.P0, p.P1, p.F0, c0, c1, args.opt);
    const rvloss::Timings& t = r.timings;
    std::printf("[3/3] compute(): loss %.6f (%s, k %d, step %.3f m, threads %d) in %.1f ms\n",
                static_cast<double>(r.loss), args.opt.bidirectional ? "bidirectional" : "forward",
                args.opt.k, args.opt.voting_step, rvloss::resolve_threads(args.opt.num_threads),
                1e3 * t.total);
    std::printf(
        "      stages (ms): trees %.1f, stage-1 NN %.1f, stage-1 votes %.1f, stage-2 %.1f, "
        "free-form %.1f, backward NN %.1f, loss %.1f\n",
        1e3 * t.trees, 1e3 * t.stage1, 1e3 * t.vote1, 1e3 * t.stage2, 1e3 * t.free,
        1e3 * t.backward_nn, 1e3 * t.loss);
    Eigen::Index dynamic = 0;
    for (Eigen::Index i = 0; i < p.gt0.rows(); ++i) dynamic += p.gt0.row(i).norm() >= kDynamic;
    const std::array<double, 2> e_guide = epe(p.F0, p.gt0), e_rigid = epe(r.rigid0, p.gt0),
                                e_free = epe(r.free0, p.gt0);
    std::printf(
        "end-point error of P0's flow against the ground truth: mean |flow - gt| in metres, "
        "lower is better\n"
        "  %-22s %10s %10s\n"
        "  %-22s %10.4f %10.4f\n"
        "  %-22s %10.4f %10.4f\n"
        "  %-22s %10.4f %10.4f\n",
        "flow", "dynamic", "static", "guidance F0", e_guide[0], e_guide[1], "rigid T0''",
        e_rigid[0], e_rigid[1], "free-form F0''", e_free[0], e_free[1]);
    std::printf(
        "  dynamic: the %td points whose ground-truth motion is >= %.2f m/frame; static: the "
        "other %td\n"
        "  F0:   the guidance, the predicted flow that the vote refines; here\n"
        "        %s\n"
        "  T0'': the rigid pseudo label: one translation (x, y) per cluster (an unclustered\n"
        "        point is a cluster of its own), the winner of the runoff vote\n"
        "  F0'': the free-form pseudo label: each point moved by its T0'' and snapped to its\n"
        "        nearest neighbour in P1\n",
        dynamic, static_cast<double>(kDynamic), p.gt0.rows() - dynamic, p.guidance.c_str());
    if (!args.data.empty() && std::max(e_rigid[1], e_free[1]) > e_guide[1])
      std::printf(
          "note: the static error of the refined flows is above the guidance's; why: see\n"
          "      docs/results.md, section \"Why the static error rises on av2-demo\"\n");
    if (!args.png.empty()) {
      rvloss::bev::write_figure(args.png, p.P0, {p.F0, r.rigid0, r.free0, p.gt0},
                                {args.data.empty() ? "guidance" : "predicted", "refined rigid",
                                 "refined free-form", "ground truth"},
                                args.bev);
      std::printf("wrote %s (bird's-eye view of P0: guidance, rigid, free-form, ground truth)\n",
                  args.png.c_str());
    }
    return 0;
  } catch (const cli::usage_error& e) {
    return cli::usage_failure(tool, e);
  } catch (const std::exception& e) {
    return cli::failure(tool, e);
  }
}
