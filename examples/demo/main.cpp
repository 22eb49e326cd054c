// rvloss_demo: RVLoss on a LiDAR pair, with the end-point error of the guidance and of the
// refined rigid and free-form flows. `rvloss_demo --help` lists the options.
//
//   rvloss_demo                 synthetic scene generated in code (ground removed, moving
//                               cars and trucks, static structures), guidance = a half-trained
//                               predictor: 0.7 x ground truth + 0.08 m noise
//   rvloss_demo --data DIR      a real pair laid out like shared/data/av2-demo; ground points
//                               are dropped and estimate0 is the guidance (the flow refined)

#include <algorithm>
#include <cstdio>
#include <exception>
#include <rvloss/synthetic/scene.hpp>
#include <rvloss/viz/bev.hpp>

#include "../common/example.hpp"

using examples::Cloud;

int main(int argc, char** argv) {
  CLI::App app{
      "RVLoss on a LiDAR pair; prints the end-point error of the guidance flow and of "
      "the refined rigid and free-form flows against the ground truth.",
      "rvloss_demo"};
  examples::Common c;
  double resolution = 0.1;
  examples::add_common(app, c);
  app.add_flag_callback(
      "--forward-only", [&c] { c.opt.bidirectional = false; },
      "the forward term only (default: bidirectional)");
  app.add_option("--png-resolution", resolution, "metres per pixel of --png")
      ->check(CLI::PositiveNumber);
  if (const int rc = examples::parse(app, argc, argv); rc >= 0) return rc;
  try {
    Cloud P0, P1, F0, gt0;
    std::string guidance;
    if (c.data.empty()) {
      rvloss::SceneOptions scene;
      scene.seed = c.seed;
      const rvloss::ScenePair s = rvloss::make_scene(scene);
      P0 = s.P0.cast<float>(), P1 = s.P1.cast<float>(), gt0 = s.flow0.cast<float>();
      rvloss::SplitMix64 rng(c.seed + 1000);
      F0 = 0.7f * gt0;
      for (Eigen::Index i = 0; i < F0.rows(); ++i)
        for (int a = 0; a < 3; ++a) F0(i, a) += static_cast<float>(0.08 * rng.gaussian());
      guidance =
          "a half-trained predictor made from the ground truth:\n"
          "        0.7 x ground truth + Gaussian noise of 0.08 m per axis";
      std::printf("rvloss demo: synthetic scene (seed %llu)\n",
                  static_cast<unsigned long long>(c.seed));
    } else {
      examples::RealPair p = examples::load_pair(c.data);
      P0 = std::move(p.P0), P1 = std::move(p.P1), F0 = std::move(p.estimate0);
      gt0 = std::move(p.gt0);
      guidance =
          "estimate0.npy of the pair (on av2-demo the flow that ICP-Flow predicted,\n"
          "        a realistic network output)";
      std::printf("rvloss demo: %s (ground removed, estimate0 as guidance)\n", c.data.c_str());
    }
    const Eigen::VectorXi c0 = examples::cluster_labels(P0, c),
                          c1 = examples::cluster_labels(P1, c);
    std::printf("%td + %td points, %d + %d clusters (%s)\n", P0.rows(), P1.rows(),
                c0.maxCoeff() + 1, c1.maxCoeff() + 1, c.cluster.c_str());

    const rvloss::Result<float> r = rvloss::compute(P0, P1, F0, c0, c1, c.opt);
    std::printf("compute(): loss %.6f (%s, k %d, step %.3f m) in %.1f ms\n",
                static_cast<double>(r.loss), c.opt.bidirectional ? "bidirectional" : "forward",
                c.opt.k, c.opt.voting_step, 1e3 * r.timings.total);

    const auto e_guide = examples::epe(F0, gt0), e_rigid = examples::epe(r.rigid0, gt0),
               e_free = examples::epe(r.free0, gt0);
    Eigen::Index dynamic = 0;
    for (Eigen::Index i = 0; i < gt0.rows(); ++i)
      dynamic += gt0.row(i).norm() >= examples::kDynamic;
    std::printf(
        "end-point error of P0's flow against the ground truth: mean |flow - gt| in "
        "metres, lower is better\n  %-22s %10s %10s\n",
        "flow", "dynamic", "static");
    for (const auto& [name, e] :
         {std::pair{"guidance F0", e_guide}, std::pair{"rigid T0''", e_rigid},
          std::pair{"free-form F0''", e_free}})
      std::printf("  %-22s %10.4f %10.4f\n", name, e[0], e[1]);
    std::printf(
        "  dynamic: the %td points whose ground-truth motion is >= %.2f m/frame; static: the "
        "other %td\n"
        "  F0:   the guidance, the predicted flow that the vote refines; here\n"
        "        %s\n"
        "  T0'': the rigid pseudo label: one translation (x, y) per cluster (an unclustered\n"
        "        point is a cluster of its own), the winner of the runoff vote\n"
        "  F0'': the free-form pseudo label: each point moved by its T0'' and snapped to its\n"
        "        nearest neighbour in P1\n",
        dynamic, static_cast<double>(examples::kDynamic), gt0.rows() - dynamic, guidance.c_str());
    if (!c.data.empty() && std::max(e_rigid[1], e_free[1]) > e_guide[1])
      std::printf(
          "note: the static error of the refined flows is above the guidance's; why: see\n"
          "      docs/results.md, section \"Why the static error rises on av2-demo\"\n");
    if (!c.png.empty()) {
      rvloss::bev::Options bev;
      bev.resolution = resolution;
      rvloss::bev::write_figure(c.png, P0, {F0, r.rigid0, r.free0, gt0},
                                {c.data.empty() ? "guidance" : "predicted", "refined rigid",
                                 "refined free-form", "ground truth"},
                                bev);
      std::printf("wrote %s (bird's-eye view of P0: guidance, rigid, free-form, ground truth)\n",
                  c.png.c_str());
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rvloss_demo: %s\n", e.what());
    return 1;
  }
}
