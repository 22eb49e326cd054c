#include <doctest/doctest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <random>
#include <rvloss/cluster/hdbscan.hpp>
#include <set>
#include <string>
#include <utility>
#include <vector>

namespace {

using rvloss::ClusterSelection;
using rvloss::HdbscanOptions;

// Points on the x axis.
Eigen::MatrixX3d on_line(const std::vector<double>& xs) {
  Eigen::MatrixX3d P = Eigen::MatrixX3d::Zero(static_cast<Eigen::Index>(xs.size()), 3);
  for (std::size_t i = 0; i < xs.size(); ++i) P(static_cast<Eigen::Index>(i), 0) = xs[i];
  return P;
}

std::vector<double> run(double start, int count, double step = 1.0) {
  std::vector<double> v;
  for (int i = 0; i < count; ++i) v.push_back(start + step * i);
  return v;
}

std::vector<double> concat(std::vector<std::vector<double>> parts) {
  std::vector<double> v;
  for (const auto& p : parts) v.insert(v.end(), p.begin(), p.end());
  return v;
}

// 3 x 3 x 3 grid with spacing `h` at `origin`.
Eigen::MatrixX3d grid27(const Eigen::RowVector3d& origin, double h) {
  Eigen::MatrixX3d G(27, 3);
  int r = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) G.row(r++) = origin + h * Eigen::RowVector3d(i, j, k);
  return G;
}

Eigen::MatrixX3d stack(const std::vector<Eigen::MatrixX3d>& parts) {
  Eigen::Index n = 0;
  for (const auto& p : parts) n += p.rows();
  Eigen::MatrixX3d P(n, 3);
  Eigen::Index r = 0;
  for (const auto& p : parts) {
    P.middleRows(r, p.rows()) = p;
    r += p.rows();
  }
  return P;
}

// True when labels[b, e) all equal one value >= 0.
bool one_cluster(const Eigen::VectorXi& labels, Eigen::Index b, Eigen::Index e) {
  for (Eigen::Index i = b; i < e; ++i)
    if (labels[i] < 0 || labels[i] != labels[b]) return false;
  return true;
}

// Gaussian blobs of different spreads plus uniform noise, fixed seed.
Eigen::MatrixX3d clustered_cloud(unsigned seed, int blobs, int per_blob, int noise) {
  std::mt19937 gen(seed);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uni(-30.0, 30.0);
  std::uniform_real_distribution<double> spread(0.3, 1.5);
  Eigen::MatrixX3d P(blobs * per_blob + noise, 3);
  Eigen::Index r = 0;
  for (int b = 0; b < blobs; ++b) {
    const Eigen::RowVector3d c(uni(gen), uni(gen), uni(gen) * 0.1);
    const double s = spread(gen);
    for (int i = 0; i < per_blob; ++i)
      P.row(r++) = c + s * Eigen::RowVector3d(normal(gen), normal(gen), normal(gen));
  }
  for (int i = 0; i < noise; ++i) P.row(r++) << uni(gen), uni(gen), uni(gen) * 0.1;
  return P;
}

double distance(const Eigen::MatrixX3d& P, Eigen::Index i, Eigen::Index j) {
  const double dx = P(i, 0) - P(j, 0), dy = P(i, 1) - P(j, 1), dz = P(i, 2) - P(j, 2);
  return std::sqrt(dx * dx + dy * dy + dz * dz);
}

// Brute-force mutual reachability (#P x #P) with the package's core distance: the
// (min_samples + 1)-th smallest distance, the point itself included.
Eigen::MatrixXd brute_mutual_reachability(const Eigen::MatrixX3d& P, int min_samples,
                                          double alpha) {
  const Eigen::Index n = P.rows();
  const int ms = std::max(1, std::min(static_cast<int>(n) - 1, min_samples));
  Eigen::MatrixXd D(n, n);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j) D(i, j) = distance(P, i, j);
  Eigen::VectorXd core(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    std::vector<double> row;
    for (Eigen::Index j = 0; j < n; ++j) row.push_back(D(i, j));
    std::sort(row.begin(), row.end());
    core[i] = row[static_cast<std::size_t>(ms)];
  }
  Eigen::MatrixXd M(n, n);
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index j = 0; j < n; ++j) {
      const double d = alpha != 1.0 ? D(i, j) / alpha : D(i, j);
      M(i, j) = std::max({core[i], core[j], d});
    }
  return M;
}

// Total weight of a minimum spanning tree of the complete graph `M` (Prim, O(n^2)).
double prim_mst_weight(const Eigen::MatrixXd& M) {
  const Eigen::Index n = M.rows();
  std::vector<char> in(static_cast<std::size_t>(n), 0);
  Eigen::VectorXd best = Eigen::VectorXd::Constant(n, std::numeric_limits<double>::infinity());
  best[0] = 0.0;
  double total = 0.0;
  for (Eigen::Index step = 0; step < n; ++step) {
    Eigen::Index u = -1;
    for (Eigen::Index i = 0; i < n; ++i)
      if (!in[static_cast<std::size_t>(i)] && (u < 0 || best[i] < best[u])) u = i;
    in[static_cast<std::size_t>(u)] = 1;
    total += best[u];
    for (Eigen::Index i = 0; i < n; ++i)
      if (!in[static_cast<std::size_t>(i)]) best[i] = std::min(best[i], M(u, i));
  }
  return total;
}

// The unique MST of `M` under the order (weight, smaller index, larger index), as sorted
// (smaller, larger) pairs (Kruskal over all pairs).
std::vector<std::pair<int, int>> kruskal_mst_pairs(const Eigen::MatrixXd& M) {
  const auto n = static_cast<int>(M.rows());
  std::vector<std::pair<int, int>> pairs;
  for (int i = 0; i < n; ++i)
    for (int j = i + 1; j < n; ++j) pairs.emplace_back(i, j);
  std::sort(pairs.begin(), pairs.end(), [&](const auto& a, const auto& b) {
    const double wa = M(a.first, a.second), wb = M(b.first, b.second);
    return wa != wb ? wa < wb : a < b;
  });
  rvloss::detail::hdb::DisjointSets sets(static_cast<std::uint32_t>(n));
  std::vector<std::pair<int, int>> tree;
  for (const auto& e : pairs)
    if (sets.unite(static_cast<std::uint32_t>(e.first), static_cast<std::uint32_t>(e.second)))
      tree.push_back(e);
  std::sort(tree.begin(), tree.end());
  return tree;
}

std::string argument_of_error(const Eigen::MatrixX3d& P, const HdbscanOptions& params) {
  try {
    (void)rvloss::hdbscan(P, params);
  } catch (const rvloss::invalid_argument& e) {
    return e.argument();
  }
  return "";
}

// Nested line cloud: A = 8 points at 0..7, B = 8 points at 8.5..15.5 (gap 1.5), C = 8 points
// at 100..107. With min_samples = 1 every core distance is 1, so mutual reachability equals
// distance: A and B split off A+B at lambda 1/1.5, A+B and C off the root at lambda 1/84.5,
// and all points of A, B and C fall out at lambda 1.
// Stabilities: A = B = 8 * (1 - 1/1.5) = 2.67; A+B = 16 * (1/1.5 - 1/84.5) = 10.5; so excess of
// mass keeps A+B, while leaf selection returns A, B and C.
Eigen::MatrixX3d nested_line() {
  return on_line(concat({run(0.0, 8), run(8.5, 8), run(100.0, 8)}));
}

HdbscanOptions nested_params() {
  HdbscanOptions p;
  p.min_cluster_size = 5;
  p.min_samples = 1;
  return p;
}

}  // namespace

TEST_CASE("hdbscan: two blobs are two clusters without noise") {
  const Eigen::MatrixX3d P =
      stack({grid27(Eigen::RowVector3d(0, 0, 0), 0.1), grid27(Eigen::RowVector3d(10, 0, 0), 0.1)});
  const rvloss::HdbscanResult r = rvloss::hdbscan_full(P);
  CHECK(r.num_clusters == 2);
  CHECK(one_cluster(r.labels, 0, 27));
  CHECK(one_cluster(r.labels, 27, 54));
  CHECK(r.labels[0] != r.labels[27]);
  CHECK(std::set<int>(r.labels.data(), r.labels.data() + r.labels.size()) == std::set<int>{0, 1});
  CHECK(r.probabilities.minCoeff() > 0.0);
  CHECK(r.probabilities.maxCoeff() == 1.0);
  CHECK(r.cluster_persistence.size() == 2);
  CHECK((rvloss::hdbscan(P).array() == r.labels.array()).all());
}

TEST_CASE("hdbscan: far isolated points are noise with probability 0") {
  Eigen::MatrixX3d noise(3, 3);
  noise << 5, 40, 5, -30, -30, 30, 40, -40, -40;
  const Eigen::MatrixX3d P = stack(
      {grid27(Eigen::RowVector3d(0, 0, 0), 0.1), grid27(Eigen::RowVector3d(10, 0, 0), 0.1), noise});
  const rvloss::HdbscanResult r = rvloss::hdbscan_full(P);
  CHECK(r.num_clusters == 2);
  CHECK(one_cluster(r.labels, 0, 27));
  CHECK(one_cluster(r.labels, 27, 54));
  for (Eigen::Index i = 54; i < 57; ++i) {
    CHECK(r.labels[i] == -1);
    CHECK(r.probabilities[i] == 0.0);
  }
}

TEST_CASE("hdbscan: nested densities, excess of mass keeps the parent, leaf the children") {
  const Eigen::MatrixX3d P = nested_line();
  HdbscanOptions p = nested_params();
  const rvloss::HdbscanResult eom = rvloss::hdbscan_full(P, p);
  CHECK(eom.num_clusters == 2);
  CHECK(one_cluster(eom.labels, 0, 16));
  CHECK(one_cluster(eom.labels, 16, 24));
  CHECK(eom.labels[0] != eom.labels[16]);

  p.cluster_selection_method = ClusterSelection::leaf;
  const rvloss::HdbscanResult leaf = rvloss::hdbscan_full(P, p);
  CHECK(leaf.num_clusters == 3);
  CHECK(one_cluster(leaf.labels, 0, 8));
  CHECK(one_cluster(leaf.labels, 8, 16));
  CHECK(one_cluster(leaf.labels, 16, 24));
  CHECK(std::set<int>{leaf.labels[0], leaf.labels[8], leaf.labels[16]}.size() == 3);

  // Condensed tree: root #P; A+B and C leave it, then A and B leave A+B at lambda 1/1.5.
  const rvloss::HdbscanCondensedTree& t = leaf.condensed_tree;
  int splits = 0;
  for (Eigen::Index i = 0; i < t.parent.size(); ++i) {
    if (t.child[i] < 24) continue;
    ++splits;
    if (t.parent[i] == 24) {
      CHECK(t.lambda[i] == doctest::Approx(1.0 / 84.5));
      CHECK((t.child_size[i] == 16 || t.child_size[i] == 8));
    } else {
      CHECK(t.lambda[i] == doctest::Approx(1.0 / 1.5));
      CHECK(t.child_size[i] == 8);
    }
  }
  CHECK(splits == 4);
  CHECK(t.parent.minCoeff() == 24);
}

TEST_CASE("hdbscan: cluster_selection_epsilon merges clusters born closer than epsilon") {
  const Eigen::MatrixX3d P = nested_line();
  HdbscanOptions p = nested_params();
  p.cluster_selection_method = ClusterSelection::leaf;
  p.cluster_selection_epsilon = 1.0;  // A and B are born at distance 1.5 > 1: kept apart
  CHECK(rvloss::hdbscan_full(P, p).num_clusters == 3);
  p.cluster_selection_epsilon = 2.0;  // 1.5 < 2: both replaced by A+B (born at 84.5 > 2)
  const rvloss::HdbscanResult merged = rvloss::hdbscan_full(P, p);
  CHECK(merged.num_clusters == 2);
  CHECK(one_cluster(merged.labels, 0, 16));

  // Excess of mass splits A and B when they are 5 apart (A+B: 16 * (1/5 - 1/88) = 3.0 against
  // 2 * 8 * (1 - 1/5) = 12.8); epsilon 6 merges them again, epsilon 4 does not.
  const Eigen::MatrixX3d Q = on_line(concat({run(0.0, 8), run(12.0, 8), run(100.0, 8)}));
  HdbscanOptions q = nested_params();
  CHECK(rvloss::hdbscan_full(Q, q).num_clusters == 3);
  q.cluster_selection_epsilon = 4.0;
  CHECK(rvloss::hdbscan_full(Q, q).num_clusters == 3);
  q.cluster_selection_epsilon = 6.0;
  const rvloss::HdbscanResult m = rvloss::hdbscan_full(Q, q);
  CHECK(m.num_clusters == 2);
  CHECK(one_cluster(m.labels, 0, 16));
  CHECK(one_cluster(m.labels, 16, 24));
}

TEST_CASE("hdbscan: identical points are noise, or one cluster with allow_single_cluster") {
  const Eigen::MatrixX3d P = Eigen::MatrixX3d::Constant(30, 3, 1.25);
  const rvloss::HdbscanResult r = rvloss::hdbscan_full(P);
  CHECK(r.num_clusters == 0);
  CHECK((r.labels.array() == -1).all());
  CHECK((r.probabilities.array() == 0.0).all());
  // All distances are 0: every point leaves the root at lambda = inf.
  CHECK(std::isinf(r.condensed_tree.lambda.minCoeff()));

  HdbscanOptions p;
  p.allow_single_cluster = true;
  const rvloss::HdbscanResult s = rvloss::hdbscan_full(P, p);
  CHECK(s.num_clusters == 1);
  CHECK((s.labels.array() == 0).all());
  CHECK((s.probabilities.array() == 1.0).all());
}

TEST_CASE("hdbscan: fewer points than min_samples clamps min_samples to #P - 1") {
  // 4 points, min_cluster_size 5: no cluster can exist; no error.
  Eigen::MatrixX3d P4(4, 3);
  P4 << 0, 0, 0, 1, 0, 0, 0, 1, 0, 0, 0, 1;
  CHECK((rvloss::hdbscan(P4).array() == -1).all());
  // Two points: the smallest accepted cloud.
  CHECK((rvloss::hdbscan(P4.topRows(2)).array() == -1).all());

  // min_samples 50 on 24 points behaves like min_samples 23.
  const Eigen::MatrixX3d P = nested_line();
  HdbscanOptions big;
  big.min_cluster_size = 3;
  big.min_samples = 50;
  HdbscanOptions clamped = big;
  clamped.min_samples = 23;
  const rvloss::HdbscanResult a = rvloss::hdbscan_full(P, big);
  const rvloss::HdbscanResult b = rvloss::hdbscan_full(P, clamped);
  CHECK((a.labels.array() == b.labels.array()).all());
  CHECK((a.probabilities.array() == b.probabilities.array()).all());
  // min_samples 0 means min_cluster_size.
  HdbscanOptions zero;
  zero.min_cluster_size = 4;
  HdbscanOptions four = zero;
  four.min_samples = 4;
  CHECK((rvloss::hdbscan(P, zero).array() == rvloss::hdbscan(P, four).array()).all());
}

TEST_CASE("hdbscan: bad input raises invalid_argument naming the argument") {
  Eigen::MatrixX3d P = nested_line();
  const HdbscanOptions ok;
  P(3, 1) = std::numeric_limits<double>::quiet_NaN();
  CHECK(argument_of_error(P, ok) == "points");
  P(3, 1) = std::numeric_limits<double>::infinity();
  CHECK(argument_of_error(P, ok) == "points");
  CHECK(argument_of_error(Eigen::MatrixX3d(0, 3), ok) == "points");
  CHECK(argument_of_error(Eigen::MatrixX3d::Zero(1, 3), ok) == "points");
  CHECK_THROWS_AS(rvloss::hdbscan(Eigen::MatrixXd::Zero(5, 2)), rvloss::invalid_argument);

  const Eigen::MatrixX3d Q = nested_line();
  HdbscanOptions p;
  p.min_cluster_size = 1;
  CHECK(argument_of_error(Q, p) == "min_cluster_size");
  p = HdbscanOptions{};
  p.min_samples = -1;
  CHECK(argument_of_error(Q, p) == "min_samples");
  p = HdbscanOptions{};
  p.alpha = 0.0;
  CHECK(argument_of_error(Q, p) == "alpha");
  p.alpha = std::numeric_limits<double>::quiet_NaN();
  CHECK(argument_of_error(Q, p) == "alpha");
  p = HdbscanOptions{};
  p.cluster_selection_epsilon = -0.1;
  CHECK(argument_of_error(Q, p) == "cluster_selection_epsilon");
  p = HdbscanOptions{};
  p.num_threads = -2;
  CHECK(argument_of_error(Q, p) == "num_threads");
}

TEST_CASE("hdbscan: OpenSceneFlow presets and label conversion round trip") {
  const HdbscanOptions osf = HdbscanOptions::opensceneflow();
  CHECK(osf.min_cluster_size == 20);
  CHECK(osf.cluster_selection_epsilon == 0.7);
  CHECK(osf.alpha == 1.0);
  CHECK(osf.min_samples == 0);
  CHECK(osf.cluster_selection_method == ClusterSelection::eom);
  CHECK(HdbscanOptions::opensceneflow_cluster().alpha == 1.1);
  CHECK(HdbscanOptions::opensceneflow_cluster().min_cluster_size == 20);

  Eigen::VectorXi labels(6);
  labels << -1, 0, 3, -1, 1, 2;
  const Eigen::VectorXi osf_labels = rvloss::to_opensceneflow_labels(labels);
  Eigen::VectorXi expected(6);
  expected << 0, 1, 4, 0, 2, 3;
  CHECK((osf_labels.array() == expected.array()).all());
  CHECK((rvloss::from_opensceneflow_labels(osf_labels).array() == labels.array()).all());
  CHECK(rvloss::to_opensceneflow_labels(Eigen::VectorXi()).size() == 0);
  Eigen::VectorXi bad(2);
  bad << 0, -2;
  CHECK_THROWS_AS(rvloss::to_opensceneflow_labels(bad), rvloss::invalid_argument);
  bad << 0, -1;
  CHECK_THROWS_AS(rvloss::from_opensceneflow_labels(bad), rvloss::invalid_argument);
}

TEST_CASE("hdbscan: results do not depend on the thread count") {
  const Eigen::MatrixX3d smooth = clustered_cloud(11, 8, 300, 400);
  // Integer coordinates: many equal distances, so the tie-breaking order decides.
  std::mt19937 gen(5);
  std::uniform_int_distribution<int> cell(0, 15);
  Eigen::MatrixX3d ties_cloud(2500, 3);
  for (Eigen::Index i = 0; i < ties_cloud.rows(); ++i)
    ties_cloud.row(i) << cell(gen), cell(gen), cell(gen) / 4;
  const Eigen::MatrixX3d& ties = ties_cloud;
  for (const Eigen::MatrixX3d* P : {&smooth, &ties}) {
    for (ClusterSelection method : {ClusterSelection::eom, ClusterSelection::leaf}) {
      HdbscanOptions p;
      p.cluster_selection_method = method;
      p.num_threads = 1;
      const rvloss::HdbscanResult one = rvloss::hdbscan_full(*P, p);
      CHECK(one.num_clusters > 1);
      for (int threads : {2, 3, 8}) {
        p.num_threads = threads;
        const rvloss::HdbscanResult many = rvloss::hdbscan_full(*P, p);
        CHECK(many.num_clusters == one.num_clusters);
        CHECK((many.labels.array() == one.labels.array()).all());
        CHECK((many.probabilities.array() == one.probabilities.array()).all());
        CHECK((many.condensed_tree.child.array() == one.condensed_tree.child.array()).all());
      }
    }
  }
}

TEST_CASE("hdbscan: Boruvka MST equals brute-force Prim weight and Kruskal edges") {
  std::mt19937 gen(2024);
  std::uniform_int_distribution<int> size(2, 260);
  std::uniform_int_distribution<int> samples(1, 12);
  std::uniform_int_distribution<int> cell(0, 5);
  for (int trial = 0; trial < 40; ++trial) {
    const int n = size(gen);
    Eigen::MatrixX3d P;
    if (trial % 3 == 2) {  // integer grid: heavy ties
      P.resize(n, 3);
      for (Eigen::Index i = 0; i < n; ++i) P.row(i) << cell(gen), cell(gen), cell(gen);
    } else {
      P = clustered_cloud(static_cast<unsigned>(trial), 3, n / 4 + 1, n / 4 + 1);
    }
    HdbscanOptions p;
    p.min_samples = samples(gen);
    p.alpha = trial % 4 == 1 ? 1.3 : (trial % 4 == 3 ? 0.8 : 1.0);
    p.num_threads = 1 + trial % 3;
    const auto mst = rvloss::detail::hdb::hdbscan_mst(P, p);
    REQUIRE(mst.size() == static_cast<std::size_t>(P.rows() - 1));
    double total = 0.0;
    for (std::size_t e = 0; e < mst.size(); ++e) {
      total += mst[e].w;
      if (e > 0) CHECK(mst[e - 1].w <= mst[e].w);
    }
    const Eigen::MatrixXd M = brute_mutual_reachability(P, p.min_samples, p.alpha);
    INFO("trial " << trial << " n " << P.rows() << " min_samples " << p.min_samples);
    CHECK(total == doctest::Approx(prim_mst_weight(M)).epsilon(1e-12));
    // Same edges as the unique tree under (weight, smaller index, larger index).
    std::vector<std::pair<int, int>> pairs;
    for (const auto& e : mst)
      pairs.emplace_back(static_cast<int>(std::min(e.a, e.b)),
                         static_cast<int>(std::max(e.a, e.b)));
    std::sort(pairs.begin(), pairs.end());
    CHECK(pairs == kruskal_mst_pairs(M));
    for (const auto& e : mst) CHECK(e.w == M(e.a, e.b));
  }
}

TEST_CASE("hdbscan: float and double clouds and vector-of-points clouds agree") {
  const Eigen::MatrixX3d P = clustered_cloud(3, 5, 120, 60);
  const Eigen::MatrixX3f Pf = P.cast<float>();
  const Eigen::MatrixX3d Pfd = Pf.cast<double>();
  std::vector<Eigen::Vector3f> V;
  for (Eigen::Index i = 0; i < Pf.rows(); ++i) V.emplace_back(Pf.row(i).transpose());
  const Eigen::VectorXi a = rvloss::hdbscan(Pf);
  CHECK((a.array() == rvloss::hdbscan(Pfd).array()).all());
  CHECK((a.array() == rvloss::hdbscan(V).array()).all());
  const Eigen::Matrix<double, Eigen::Dynamic, 3, Eigen::RowMajor> R = P;
  CHECK((rvloss::hdbscan(R).array() == rvloss::hdbscan(P).array()).all());
  CHECK(rvloss::hdbscan(P).maxCoeff() >= 1);
}
