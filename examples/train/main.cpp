// rvloss_train: self-supervised optimisation of a scene flow with RVLoss alone. The flow of P0
// starts at zero and Adam follows the gradient of rvloss::compute(); the pseudo labels are
// recomputed from the current flow at every iteration. Prints the loss and the end-point error
// (EPE) of the flow and of the rigid pseudo label on dynamic (|gt| >= 0.05 m) and static points.
//
//   rvloss_train                 synthetic scene (rvloss::make_scene, ground removed)
//   rvloss_train --data DIR      a pair laid out like shared/data/av2-demo (ground removed)
// Model: --model cluster (default): one translation per cluster (unclustered points have
//        their own), the motion model of the paper's pseudo labels; --model point: a free
//        flow vector per point.
// Clusters: --cluster hdbscan (default, OpenSceneFlow preset) or dbscan (--eps, --min-points)
// Checks: --check-decrease F and --check-epe F exit 3 unless the last loss (dynamic EPE) is at
//         most (1 - F) x the first. `rvloss_train --help` lists every option with its default.

#include <chrono>
#include <cmath>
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

struct Args {
  std::string data, png, model = "cluster";
  rvloss::Options opt;
  examples::Clustering clustering;
  int iterations = 40;
  double lr = 0.05;
  std::uint64_t seed = 1;
  int azimuth_steps = 1800;
  double check_decrease = -1;  ///< off when < 0
  double check_epe = -1;       ///< off when < 0
  bool help = false;
};

/// The options of rvloss_train, setting the fields of `a`.
cli::Parser parser(Args& a) {
  cli::Parser p("rvloss_train",
                "Optimises the flow of P0 from zero with RVLoss and Adam; prints the loss and the "
                "end-point error (m, lower is better) on dynamic (>= 0.05 m/frame) and static "
                "points.");
  p.text("--data", "DIR", a.data, "real pair laid out like ../shared/data/av2-demo")
      .default_text("none: a synthetic scene made in code");
  p.choice("--model", a.model, {"cluster", "point"},
           "one translation per cluster, or a free flow vector per point");
  a.clustering.declare(p, "HDBSCAN (OpenSceneFlow preset) or DBSCAN");
  p.integer("--iterations", "N", a.iterations, "Adam steps", 1);
  p.number("--lr", "LR", a.lr, "Adam step in metres, > 0");
  examples::declare_vote_options(p, a.opt);
  p.integer("--seed", "N", a.seed, "seed of the synthetic scene");
  p.integer("--azimuth-steps", "A", a.azimuth_steps, "azimuth resolution of the synthetic scene",
            1);
  p.text("--png", "FILE", a.png, "flow, pseudo labels and ground truth at the end");
  p.number("--check-decrease", "F", a.check_decrease,
           "exit 3 unless the last loss <= (1 - F) x the first")
      .default_text("off");
  p.number("--check-epe", "F", a.check_epe,
           "exit 3 unless the last dynamic EPE <= (1 - F) x the first")
      .default_text("off");
  return p;
}

using examples::select_rows;

/// Parses the arguments after the program name; throws cli::usage_error.
Args parse(const std::vector<std::string>& argv) {
  const Args a = cli::parse_args<Args>(argv, parser);
  if (!a.help && !(a.lr > 0)) cli::usage("--lr must be > 0");
  return a;
}

struct Pair {
  Cloud P0, P1, gt0;
  std::string name;
};

Pair load(const Args& a) {
  if (a.data.empty()) {
    rvloss::SceneOptions params;
    params.seed = a.seed;
    params.azimuth_steps = a.azimuth_steps;
    const rvloss::ScenePair s = rvloss::make_scene(params);
    return {s.P0.cast<float>(), s.P1.cast<float>(), s.flow0.cast<float>(),
            "synthetic scene (seed " + std::to_string(a.seed) + ", " +
                std::to_string(a.azimuth_steps) + " azimuth steps)"};
  }
  namespace npy = rvloss::npy;
  const Eigen::VectorXi keep0 = 1 - npy::load_labels(a.data + "/ground0.npy").array();
  const Eigen::VectorXi keep1 = 1 - npy::load_labels(a.data + "/ground1.npy").array();
  return {select_rows(npy::load_matrix<float>(a.data + "/pc0.npy", 3), keep0),
          select_rows(npy::load_matrix<float>(a.data + "/pc1.npy", 3), keep1),
          select_rows(npy::load_matrix<float>(a.data + "/flow0.npy", 3), keep0),
          a.data + " (ground removed)"};
}

/// Mean EPE (m) of `flow` on dynamic (|gt| >= 0.05 m) and static points.
std::pair<double, double> epe(const Cloud& flow, const Cloud& gt) {
  double sum[2] = {0, 0};
  long n[2] = {0, 0};
  for (Eigen::Index i = 0; i < gt.rows(); ++i) {
    const int dynamic = gt.row(i).norm() >= 0.05f;
    sum[dynamic] += static_cast<double>((flow.row(i) - gt.row(i)).norm());
    ++n[dynamic];
  }
  auto mean = [&](int d) { return n[d] ? sum[d] / static_cast<double>(n[d]) : 0.0; };
  return {mean(1), mean(0)};
}

/// Hand-written Adam (Kingma and Ba) on a flat parameter vector.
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
  constexpr const char* tool = "rvloss_train";
  try {
    const Args args = parse(cli::arguments(argc, argv));
    if (args.help) {
      std::fputs(cli::usage_of<Args>(parser).c_str(), stdout);
      return 0;
    }
    const auto start = std::chrono::steady_clock::now();
    const Pair p = load(args);
    const Eigen::VectorXi c0 =
                              examples::cluster_labels(p.P0, args.clustering, args.opt.num_threads),
                          c1 =
                              examples::cluster_labels(p.P1, args.clustering, args.opt.num_threads);
    const Eigen::Index L0 = p.P0.rows();
    // Parameter group of each point: its cluster, or its own group when unclustered / --model
    // point.
    Eigen::VectorXi group(L0);
    int groups = args.model == "point" ? 0 : c0.maxCoeff() + 1;
    for (Eigen::Index i = 0; i < L0; ++i)
      group[i] = args.model == "point" || c0[i] < 0 ? groups++ : c0[i];
    std::printf("rvloss train: %s, %td + %td points, %d + %d clusters\n", p.name.c_str(), L0,
                p.P1.rows(), c0.maxCoeff() + 1, c1.maxCoeff() + 1);
    std::printf("model %s (%d translations), Adam lr %.3f m, %d iterations, k %d, step %.3f m\n",
                args.model.c_str(), groups, args.lr, args.iterations, args.opt.k,
                args.opt.voting_step);
    std::printf("%5s %10s %12s %12s %12s %12s\n", "iter", "loss", "EPE dyn", "EPE static",
                "rigid dyn", "rigid static");

    Eigen::VectorXd x = Eigen::VectorXd::Zero(3 * groups);
    Adam adam(x.size(), args.lr);
    Cloud F(L0, 3);
    double first = 0, last = 0, first_epe = 0, last_epe = 0;
    rvloss::Workspace<float> ws;  // trees and buffers kept from iteration to iteration
    const rvloss::Result<float>* last_result = nullptr;
    for (int it = 0; it <= args.iterations; ++it) {
      for (Eigen::Index i = 0; i < L0; ++i)
        for (int a = 0; a < 3; ++a) F(i, a) = static_cast<float>(x[3 * group[i] + a]);
      const rvloss::Result<float>& r = ws.compute(p.P0, p.P1, F, c0, c1, args.opt);
      last_result = &r;
      const double loss = static_cast<double>(r.loss);
      (it == 0 ? first : last) = loss;
      const auto e = epe(F, p.gt0), er = epe(r.rigid0, p.gt0);
      (it == 0 ? first_epe : last_epe) = e.first;
      std::printf("%5d %10.5f %12.4f %12.4f %12.4f %12.4f\n", it, loss, e.first, e.second, er.first,
                  er.second);
      if (it == args.iterations) break;
      // dloss/dx: the per-point gradient (of the mean loss, times L0) summed over each group
      Eigen::VectorXd g = Eigen::VectorXd::Zero(x.size());
      for (Eigen::Index i = 0; i < L0; ++i)
        for (int a = 0; a < 3; ++a)
          g[3 * group[i] + a] += static_cast<double>(L0) * static_cast<double>(r.grad(i, a));
      adam.update(x, g);
    }
    const double drop = first > 0 ? (first - last) / first : 0.0;
    std::printf("loss %.5f -> %.5f (%.1f%% lower) in %.1f s\n", first, last, 100.0 * drop,
                std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
    if (!args.png.empty()) {
      rvloss::bev::write_figure(args.png, p.P0, {F, last_result->rigid0, last_result->free0, p.gt0},
                                {"trained flow", "rigid label", "free-form label", "ground truth"});
      std::printf("wrote %s\n", args.png.c_str());
    }
    if (args.check_decrease >= 0 && !(last <= (1 - args.check_decrease) * first)) {
      std::fprintf(stderr, "rvloss_train: loss fell by %.1f%%, less than the required %.1f%%\n",
                   100.0 * drop, 100.0 * args.check_decrease);
      return 3;
    }
    if (args.check_epe >= 0 && !(last_epe <= (1 - args.check_epe) * first_epe)) {
      std::fprintf(stderr, "rvloss_train: dynamic EPE %.4f -> %.4f, not %.1f%% lower\n", first_epe,
                   last_epe, 100.0 * args.check_epe);
      return 3;
    }
    return 0;
  } catch (const cli::usage_error& e) {
    return cli::usage_failure(tool, e);
  } catch (const std::exception& e) {
    return cli::failure(tool, e);
  }
}
