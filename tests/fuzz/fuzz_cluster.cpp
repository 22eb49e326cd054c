// Fuzz target: hdbscan() and dbscan() on small clouds decoded from the input, parameters from
// the input. Checks: only rvloss::invalid_argument escapes; dbscan equals a brute-force DBSCAN in
// the same arithmetic, for 1 and more threads, and float equals double where both are exact;
// hdbscan's full result is the same for 1 and 2 threads and for a float cloud and the same
// values in double, with labels, probabilities and persistence in range.

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <exception>
#include <limits>
#include <rvloss/cluster/dbscan.hpp>
#include <rvloss/cluster/hdbscan.hpp>
#include <string>
#include <vector>

#include "fuzz.hpp"

namespace rvloss_fuzz {
namespace {

template <class Scalar>
using Cloud = Eigen::Matrix<Scalar, Eigen::Dynamic, 3>;

/// DBSCAN by definition, in the library's arithmetic: squared distances in Scalar against
/// eps^2 in Scalar (clamped to its range), points visited in index order.
template <class Scalar>
Eigen::VectorXi brute_dbscan(const Cloud<Scalar>& P, double eps, int min_points) {
  const Eigen::Index n = P.rows();
  const double e2 = eps * eps;
  const Scalar r2 = e2 < static_cast<double>(std::numeric_limits<Scalar>::max())
                        ? static_cast<Scalar>(e2)
                        : std::numeric_limits<Scalar>::max();
  auto near = [&](Eigen::Index i, Eigen::Index j) {
    Scalar d = 0;
    for (int a = 0; a < 3; ++a) {
      const Scalar t = P(i, a) - P(j, a);
      d += t * t;
    }
    return d <= r2;
  };
  std::vector<char> core(static_cast<std::size_t>(n));
  for (Eigen::Index i = 0; i < n; ++i) {
    int count = 0;
    for (Eigen::Index j = 0; j < n; ++j) count += near(i, j);
    core[static_cast<std::size_t>(i)] = count >= min_points;
  }
  Eigen::VectorXi labels = Eigen::VectorXi::Constant(n, -1);
  int next = 0;
  for (Eigen::Index s = 0; s < n; ++s) {
    if (!core[static_cast<std::size_t>(s)] || labels[s] >= 0) continue;
    const int id = next++;
    labels[s] = id;
    std::vector<Eigen::Index> frontier{s};
    for (std::size_t f = 0; f < frontier.size(); ++f)
      for (Eigen::Index j = 0; j < n; ++j)
        if (labels[j] < 0 && near(frontier[f], j)) {
          labels[j] = id;
          if (core[static_cast<std::size_t>(j)]) frontier.push_back(j);
        }
  }
  return labels;
}

template <class Fn>
bool refused(Fn&& fn, std::string& error) {
  try {
    fn();
    return false;
  } catch (const rvloss::invalid_argument& e) {
    error = e.what();
    return true;
  } catch (const std::exception& e) {
    fail("unexpected exception", e.what());
  }
}

const std::vector<double>& eps_values() {
  static const std::vector<double> v = {0.25,
                                        0.5,
                                        1.0,
                                        0.75,
                                        2.0,
                                        1e30,
                                        1e200,
                                        0.0,
                                        -1.0,
                                        std::numeric_limits<double>::quiet_NaN(),
                                        std::numeric_limits<double>::infinity(),
                                        std::numeric_limits<double>::denorm_min(),
                                        1.5,
                                        0.3};
  return v;
}
const std::vector<int>& small_ints() {
  static const std::vector<int> v = {1, 2, 3,  4, 5, 0, -1, std::numeric_limits<int>::max(),
                                     2, 3, 10, 64};
  return v;
}
const std::vector<double>& selection_eps() {
  static const std::vector<double> v = {0.0,
                                        0.5,
                                        1.0,
                                        0.0,
                                        2.5,
                                        -1.0,
                                        std::numeric_limits<double>::quiet_NaN(),
                                        std::numeric_limits<double>::infinity()};
  return v;
}
const std::vector<double>& alphas() {
  static const std::vector<double> v = {1.0,
                                        1.1,
                                        0.5,
                                        1.0,
                                        2.0,
                                        0.0,
                                        -1.0,
                                        std::numeric_limits<double>::quiet_NaN(),
                                        std::numeric_limits<double>::infinity(),
                                        1e-300};
  return v;
}

template <class Scalar>
void check_dbscan(const Cloud<Scalar>& P, bool exact, Reader& r) {
  const double eps = pick(r, eps_values());
  const int min_points = pick(r, small_ints());
  std::string e1, e2;
  Eigen::VectorXi one, two;
  const bool r1 = refused([&] { one = rvloss::dbscan(P, eps, min_points, 1); }, e1);
  const bool r2 = refused([&] { two = rvloss::dbscan(P, eps, min_points, 3); }, e2);
  expect(r1 == r2 && e1 == e2, "dbscan refuses the same for 1 and 3 threads", e1 + " | " + e2);
  if (r1) return;
  expect(one == two, "dbscan is the same for 1 and 3 threads");
  expect(one == brute_dbscan(P, eps, min_points), "dbscan equals brute force");
  // Grid coordinates (multiples of 1/4 in [-3, 3]) and eps from the first entries are exact in
  // float and double alike, so both give the same clusters.
  if (exact && eps > 0 && eps <= 2.0 && eps * 4 == std::round(eps * 4) &&
      std::is_same<Scalar, float>::value) {
    const Eigen::MatrixX3d D = P.template cast<double>();
    expect(rvloss::dbscan(D, eps, min_points, 1) == one, "dbscan float = double on exact values");
  }
}

template <class Scalar>
void check_hdbscan(const Cloud<Scalar>& P, Reader& r) {
  rvloss::HdbscanOptions h;
  h.min_cluster_size = pick(r, small_ints());
  h.min_samples = pick(r, small_ints()) - 1;
  h.cluster_selection_epsilon = pick(r, selection_eps());
  h.alpha = pick(r, alphas());
  const std::uint8_t m = r.byte();
  h.cluster_selection_method =
      m < 250 ? (m & 1 ? rvloss::ClusterSelection::leaf : rvloss::ClusterSelection::eom)
              : static_cast<rvloss::ClusterSelection>(m);
  h.allow_single_cluster = r.flag();
  rvloss::HdbscanOptions h2 = h;
  h.num_threads = 1;
  h2.num_threads = 2;
  std::string e1, e2, e3;
  rvloss::HdbscanResult a, b, c;
  const bool r1 = refused([&] { a = rvloss::hdbscan_full(P, h); }, e1);
  const bool r2 = refused([&] { b = rvloss::hdbscan_full(P, h2); }, e2);
  expect(r1 == r2 && e1 == e2, "hdbscan refuses the same for 1 and 2 threads", e1 + " | " + e2);
  // The same values in double (hdbscan works in double).
  const Eigen::MatrixX3d D = P.template cast<double>();
  const bool r3 = refused([&] { c = rvloss::hdbscan_full(D, h); }, e3);
  expect(r1 == r3 && e1 == e3, "hdbscan refuses float and double alike", e1 + " | " + e3);
  if (r1) return;
  for (const rvloss::HdbscanResult* o : {&b, &c}) {
    expect(o->labels == a.labels && o->num_clusters == a.num_clusters,
           "hdbscan labels do not depend on threads or on float / double");
    expect(o->probabilities == a.probabilities && o->cluster_persistence == a.cluster_persistence,
           "hdbscan probabilities do not depend on threads or on float / double");
    expect(o->condensed_tree.parent == a.condensed_tree.parent &&
               o->condensed_tree.child == a.condensed_tree.child &&
               o->condensed_tree.lambda == a.condensed_tree.lambda &&
               o->condensed_tree.child_size == a.condensed_tree.child_size,
           "hdbscan condensed tree does not depend on threads or on float / double");
  }
  expect(a.labels.size() == P.rows() && a.probabilities.size() == P.rows(), "hdbscan sizes");
  expect(a.cluster_persistence.size() == a.num_clusters, "one persistence per cluster");
  std::vector<int> members(static_cast<std::size_t>(std::max(a.num_clusters, 0)), 0);
  for (Eigen::Index i = 0; i < P.rows(); ++i) {
    const int l = a.labels[i];
    expect(l >= -1 && l < a.num_clusters, "hdbscan label in range", std::to_string(l));
    const double pr = a.probabilities[i];
    expect(pr >= 0 && pr <= 1 && (l >= 0 || pr == 0), "hdbscan probability in [0, 1]",
           std::to_string(pr));
    if (l >= 0) ++members[static_cast<std::size_t>(l)];
  }
  // Only the root, selected with allow_single_cluster, may keep no point (as in the package,
  // when cluster_selection_epsilon leaves every point below it).
  if (!h.allow_single_cluster)
    for (const int count : members) expect(count > 0, "every hdbscan cluster has points");
  for (Eigen::Index c2 = 0; c2 < a.cluster_persistence.size(); ++c2)
    expect(std::isfinite(a.cluster_persistence[c2]) && a.cluster_persistence[c2] >= 0,
           "hdbscan persistence is finite and >= 0");
  expect(rvloss::from_opensceneflow_labels(rvloss::to_opensceneflow_labels(a.labels)) == a.labels,
         "OpenSceneFlow labels round trip");
}

template <class Scalar>
void check_cloud(Reader& r) {
  const auto n = static_cast<Eigen::Index>(r.below(40));
  Cloud<Scalar> P(n, 3);
  bool exact = true;
  for (Eigen::Index i = 0; i < n; ++i)
    for (int a = 0; a < 3; ++a) {
      P(i, a) = coordinate<Scalar>(r);
      exact = exact && std::isfinite(P(i, a)) && std::abs(P(i, a)) <= 3 &&
              P(i, a) * 4 == std::round(P(i, a) * 4);
    }
  check_dbscan(P, exact, r);
  check_hdbscan(P, r);
}

}  // namespace

int cluster_one(const std::uint8_t* data, std::size_t size) {
  Reader r(data, size);
  if (r.flag())
    check_cloud<float>(r);
  else
    check_cloud<double>(r);
  return 0;
}

}  // namespace rvloss_fuzz

#ifdef RVLOSS_LIBFUZZER
extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return rvloss_fuzz::cluster_one(data, size);
}
#endif
