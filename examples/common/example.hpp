#pragma once
// What rvloss_demo and rvloss_train share: their common options (CLI11), the clusters of a
// cloud, a pair read like shared/data/av2-demo with the ground removed, and the end-point error.

#include <CLI/CLI.hpp>
#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <rvloss/io/npy.hpp>
#include <rvloss/options_schema.hpp>
#include <rvloss/rvloss.hpp>
#include <string>

namespace examples {

using Cloud = Eigen::Matrix<float, Eigen::Dynamic, 3>;

/// The options both examples take.
struct Common {
  std::string data;                 ///< --data DIR; empty: a synthetic scene
  std::string cluster = "hdbscan";  ///< "hdbscan" (OpenSceneFlow's preset) or "dbscan"
  double eps = 0.5;                 ///< DBSCAN radius (m)
  int min_points = 5;               ///< DBSCAN core points
  std::uint64_t seed = 1;           ///< seed of the synthetic scene
  std::string png;                  ///< bird's-eye view to write; empty: none
  rvloss::Options opt;
};

/// CLI11's type name of a schema row: INT, FLOAT, BOOL or {a,b}.
template <class S, class T>
std::string type_name(const rvloss::Field<S, T>& f) {
  using Row = rvloss::Field<S, T>;
  if constexpr (Row::kind == rvloss::OptionKind::choice) {
    std::string s = "{";
    for (std::size_t i = 0; i < f.num_choices; ++i)
      s += (i ? "," : "") + std::string(f.choices[i].name);
    return s + "}";
  } else {
    return Row::kind == rvloss::OptionKind::boolean ? "BOOL"
           : Row::kind == rvloss::OptionKind::real  ? "FLOAT"
                                                    : "INT";
  }
}

/// One option per row of rvloss's options schema (rvloss/options_schema.hpp), named after it
/// (--voting-step, --k, ..., --num-threads; --step and --threads are the short names), with the
/// row's default and doc, each value parsed and checked by rvloss::set_option.
inline void add_schema_options(CLI::App& app, rvloss::Options& opt) {
  rvloss::for_each_field<rvloss::Options>([&](const auto& f) {
    const std::string name = f.name;
    std::string flags = "--" + name;
    std::replace(flags.begin(), flags.end(), '_', '-');
    if (name == "voting_step") flags += ",--step";
    if (name == "num_threads") flags += ",--threads";
    app.add_option_function<std::string>(
           flags,
           [&opt, name](const std::string& text) {
             try {
               rvloss::set_option(opt, name, text);
             } catch (const rvloss::invalid_argument& e) {
               throw CLI::ValidationError(e.what());
             }
           },
           f.doc)
        ->default_str(rvloss::value_text(f, opt.*f.member))
        ->type_name(type_name(f));
  });
}

/// Declares the common options on `app`.
inline void add_common(CLI::App& app, Common& c) {
  app.option_defaults()->always_capture_default();
  app.add_option("--data", c.data,
                 "pair laid out like ../shared/data/av2-demo (pc0 pc1 ground0 "
                 "ground1 flow0 estimate0 .npy); none: a synthetic scene")
      ->check(CLI::ExistingDirectory);
  app.add_option("--cluster", c.cluster, "HDBSCAN (OpenSceneFlow preset) or DBSCAN")
      ->check(CLI::IsMember({"hdbscan", "dbscan"}));
  app.add_option("--eps", c.eps, "DBSCAN radius in metres")->check(CLI::PositiveNumber);
  app.add_option("--min-points", c.min_points, "DBSCAN core points")->check(CLI::PositiveNumber);
  add_schema_options(app, c.opt);
  app.add_option("--seed", c.seed, "seed of the synthetic scene");
  app.add_option("--png", c.png, "bird's-eye view of the flows side by side (PNG)");
}

/// Parses the command line: -1 to go on, else the exit status (0 after --help; 2 after a usage
/// error, which CLI11 has printed).
inline int parse(CLI::App& app, int argc, char** argv) {
  try {
    app.parse(argc, argv);
    return -1;
  } catch (const CLI::ParseError& e) {
    return app.exit(e) == 0 ? 0 : 2;
  }
}

/// Cluster labels of the rows of `P` (-1 = unclustered) by the method of `c`.
template <class Mat>
Eigen::VectorXi cluster_labels(const Mat& P, const Common& c) {
  if (c.cluster == "dbscan") return rvloss::dbscan(P, c.eps, c.min_points, c.opt.num_threads);
  rvloss::HdbscanOptions h = rvloss::HdbscanOptions::opensceneflow();
  h.num_threads = c.opt.num_threads;
  return rvloss::hdbscan(P, h);
}

/// Rows of `m` where `keep` is non-zero.
inline Cloud select_rows(const Cloud& m, const Eigen::VectorXi& keep) {
  Cloud out((keep.array() != 0).count(), 3);
  for (Eigen::Index i = 0, r = 0; i < m.rows(); ++i)
    if (keep[i]) out.row(r++) = m.row(i);
  return out;
}

/// A real pair without its ground points: P0, P1, the stored estimate of P0's flow and the
/// ground truth.
struct RealPair {
  Cloud P0, P1, estimate0, gt0;
};

inline RealPair load_pair(const std::string& dir) {
  namespace npy = rvloss::npy;
  const Eigen::VectorXi keep0 = 1 - npy::load_labels(dir + "/ground0.npy").array();
  const Eigen::VectorXi keep1 = 1 - npy::load_labels(dir + "/ground1.npy").array();
  return {select_rows(npy::load_matrix<float>(dir + "/pc0.npy", 3), keep0),
          select_rows(npy::load_matrix<float>(dir + "/pc1.npy", 3), keep1),
          select_rows(npy::load_matrix<float>(dir + "/estimate0.npy", 3), keep0),
          select_rows(npy::load_matrix<float>(dir + "/flow0.npy", 3), keep0)};
}

/// Dynamic points: ground-truth motion of at least this many metres per frame.
constexpr float kDynamic = 0.05f;

/// Mean end-point error |flow - gt| (m) on dynamic and static points: {dynamic, static}.
inline std::array<double, 2> epe(const Cloud& flow, const Cloud& gt) {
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

}  // namespace examples
