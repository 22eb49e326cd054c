// rvloss_train: self-supervised optimisation of a scene flow with RVLoss alone. The flow of P0
// starts at zero and Adam follows the gradient of rvloss::compute(); the pseudo labels are
// recomputed from the current flow at every iteration (one rvloss::Workspace keeps the trees and
// buffers). Prints the loss and the end-point error (EPE) of the flow and of the rigid pseudo
// label on dynamic (|gt| >= 0.05 m) and static points. `rvloss_train --help` lists the options.
//
// Model: --model cluster (default): one translation per cluster (unclustered points have their
//        own), the motion model of the paper's pseudo labels; --model point: one per point.
// Checks: --check-decrease F and --check-epe F exit 3 unless the last loss (dynamic EPE) is at
//         most (1 - F) x the first.

#include <chrono>
#include <cmath>
#include <cstdio>
#include <exception>
#include <rvloss/synthetic/scene.hpp>
#include <rvloss/viz/bev.hpp>

#include "../common/example.hpp"

namespace {

/// Adam (Kingma and Ba) on a flat parameter vector.
struct Adam {
  double lr, beta1 = 0.9, beta2 = 0.999, eps = 1e-8;
  Eigen::VectorXd m, v;
  int t = 0;
  Adam(Eigen::Index n, double step) : lr(step), m(Eigen::VectorXd::Zero(n)), v(m) {}
  void update(Eigen::VectorXd& x, const Eigen::VectorXd& g) {
    ++t;
    m = beta1 * m + (1 - beta1) * g;
    v = beta2 * v + (1 - beta2) * g.cwiseProduct(g);
    const double c1 = 1 - std::pow(beta1, t), c2 = 1 - std::pow(beta2, t);
    x.array() -= lr * (m.array() / c1) / ((v.array() / c2).sqrt() + eps);
  }
};

}  // namespace

int main(int argc, char** argv) {
  using examples::Cloud;
  CLI::App app{
      "Optimises the flow of P0 from zero with RVLoss and Adam; prints the loss and the "
      "end-point error (m, lower is better) on dynamic (>= 0.05 m/frame) and static "
      "points.",
      "rvloss_train"};
  examples::Common c;
  std::string model = "cluster";
  int iterations = 40, azimuth_steps = 1800;
  double lr = 0.05, check_decrease = -1, check_epe = -1;
  examples::add_common(app, c);
  app.add_option("--model", model, "one translation per cluster, or one per point")
      ->check(CLI::IsMember({"cluster", "point"}));
  app.add_option("--iterations", iterations, "Adam steps")->check(CLI::PositiveNumber);
  app.add_option("--lr", lr, "Adam step in metres")->check(CLI::PositiveNumber);
  app.add_option("--azimuth-steps", azimuth_steps, "azimuth resolution of the synthetic scene")
      ->check(CLI::PositiveNumber);
  app.add_option("--check-decrease", check_decrease,
                 "exit 3 unless the last loss <= (1 - F) x the first (< 0: off)");
  app.add_option("--check-epe", check_epe,
                 "exit 3 unless the last dynamic EPE <= (1 - F) x the first (< 0: off)");
  if (const int rc = examples::parse(app, argc, argv); rc >= 0) return rc;
  try {
    const auto start = std::chrono::steady_clock::now();
    Cloud P0, P1, gt0;
    if (c.data.empty()) {
      rvloss::SceneOptions scene;
      scene.seed = c.seed;
      scene.azimuth_steps = azimuth_steps;
      const rvloss::ScenePair s = rvloss::make_scene(scene);
      P0 = s.P0.cast<float>(), P1 = s.P1.cast<float>(), gt0 = s.flow0.cast<float>();
    } else {
      examples::RealPair p = examples::load_pair(c.data);
      P0 = std::move(p.P0), P1 = std::move(p.P1), gt0 = std::move(p.gt0);
    }
    const Eigen::VectorXi c0 = examples::cluster_labels(P0, c),
                          c1 = examples::cluster_labels(P1, c);
    const Eigen::Index L0 = P0.rows();
    // Parameter group of each point: its cluster, or a group of its own.
    Eigen::VectorXi group(L0);
    int groups = model == "point" ? 0 : c0.maxCoeff() + 1;
    for (Eigen::Index i = 0; i < L0; ++i)
      group[i] = model == "point" || c0[i] < 0 ? groups++ : c0[i];
    const std::string name = c.data.empty()
                                 ? "synthetic scene (seed " + std::to_string(c.seed) + ", " +
                                       std::to_string(azimuth_steps) + " azimuth steps)"
                                 : c.data + " (ground removed)";
    std::printf("rvloss train: %s, %td + %td points, %d + %d clusters\n", name.c_str(), L0,
                P1.rows(), c0.maxCoeff() + 1, c1.maxCoeff() + 1);
    std::printf("model %s (%d translations), Adam lr %.3f m, %d iterations, k %d, step %.3f m\n",
                model.c_str(), groups, lr, iterations, c.opt.k, c.opt.voting_step);
    std::printf("%5s %10s %12s %12s %12s %12s\n", "iter", "loss", "EPE dyn", "EPE static",
                "rigid dyn", "rigid static");

    Eigen::VectorXd x = Eigen::VectorXd::Zero(3 * groups);
    Adam adam(x.size(), lr);
    Cloud F(L0, 3);
    double first = 0, last = 0, first_epe = 0, last_epe = 0;
    rvloss::Workspace<float> ws;
    const rvloss::Result<float>* r = nullptr;
    for (int it = 0; it <= iterations; ++it) {
      for (Eigen::Index i = 0; i < L0; ++i)
        for (int a = 0; a < 3; ++a) F(i, a) = static_cast<float>(x[3 * group[i] + a]);
      r = &ws.compute(P0, P1, F, c0, c1, c.opt);
      const double loss = static_cast<double>(r->loss);
      const auto e = examples::epe(F, gt0), er = examples::epe(r->rigid0, gt0);
      (it == 0 ? first : last) = loss;
      (it == 0 ? first_epe : last_epe) = e[0];
      std::printf("%5d %10.5f %12.4f %12.4f %12.4f %12.4f\n", it, loss, e[0], e[1], er[0], er[1]);
      if (it == iterations) break;
      // dloss/dx: the per-point gradient (of the mean loss, times L0) summed over each group
      Eigen::VectorXd g = Eigen::VectorXd::Zero(x.size());
      for (Eigen::Index i = 0; i < L0; ++i)
        for (int a = 0; a < 3; ++a)
          g[3 * group[i] + a] += static_cast<double>(L0) * static_cast<double>(r->grad(i, a));
      adam.update(x, g);
    }
    const double drop = first > 0 ? (first - last) / first : 0.0;
    std::printf("loss %.5f -> %.5f (%.1f%% lower) in %.1f s\n", first, last, 100.0 * drop,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    if (!c.png.empty()) {
      rvloss::bev::write_figure(c.png, P0, {F, r->rigid0, r->free0, gt0},
                                {"trained flow", "rigid label", "free-form label", "ground truth"});
      std::printf("wrote %s\n", c.png.c_str());
    }
    if (check_decrease >= 0 && !(last <= (1 - check_decrease) * first)) {
      std::fprintf(stderr, "rvloss_train: loss fell by %.1f%%, less than the required %.1f%%\n",
                   100.0 * drop, 100.0 * check_decrease);
      return 3;
    }
    if (check_epe >= 0 && !(last_epe <= (1 - check_epe) * first_epe)) {
      std::fprintf(stderr, "rvloss_train: dynamic EPE %.4f -> %.4f, not %.1f%% lower\n", first_epe,
                   last_epe, 100.0 * check_epe);
      return 3;
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "rvloss_train: %s\n", e.what());
    return 1;
  }
}
