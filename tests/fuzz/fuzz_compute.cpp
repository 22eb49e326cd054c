// Fuzz target: compute(), refine() and a kept Workspace on small clouds decoded from the input
// (grid values with duplicates and ties, special floats, offsets far from the origin, any
// labels, options and policies from the input). Checks: only rvloss::invalid_argument escapes,
// outputs are finite, results are identical for 1 thread and for more, a Workspace kept over
// several problems equals fresh calls, refine() equals compute()'s forward pseudo labels, and
// tiny double problems equal the brute-force oracle (tests/oracle.hpp).

#include <Eigen/Core>
#include <algorithm>
#include <cstdint>
#include <exception>
#include <limits>
#include <rvloss/compute.hpp>
#include <rvloss/refine.hpp>
#include <rvloss/workspace.hpp>
#include <string>
#include <vector>

#include "../oracle.hpp"
#include "fuzz.hpp"

namespace rvloss_fuzz {
namespace {

const std::vector<double>& steps() {
  static const std::vector<double> v = {0.25,
                                        0.5,
                                        1.0,
                                        0.01,
                                        3.0,
                                        0.1,
                                        1e-3,
                                        1e-9,
                                        0.0,
                                        -1.0,
                                        std::numeric_limits<double>::quiet_NaN(),
                                        std::numeric_limits<double>::infinity(),
                                        1e30,
                                        1e299,
                                        std::numeric_limits<double>::denorm_min(),
                                        1e12};
  return v;
}
const std::vector<int>& ks() {
  static const std::vector<int> v = {
      1, 2, 3, 10, 1000, 1000000, 0, -1, std::numeric_limits<int>::max(), 5};
  return v;
}
const std::vector<double>& weights() {
  static const std::vector<double> v = {
      1.0, 0.25, 0.0, 2.0, -1.0, std::numeric_limits<double>::quiet_NaN(), 1e300, 1e30};
  return v;
}
const std::vector<std::size_t>& max_votes() {
  const std::size_t d = rvloss::Options{}.max_votes;
  static const std::vector<std::size_t> v = {d, d, d, 0, 1, 10, 100, 1000};
  return v;
}
const std::vector<int>& threads() {
  static const std::vector<int> v = {2, 3, 0, 4};
  return v;
}

/// Step and k per cluster from its label, so that a policy's values go through the checks.
struct LabelPolicy : rvloss::DefaultPolicy {
  rvloss::VoteOptions params(const rvloss::ClusterInfo& c, const rvloss::Options& o) const {
    const int m = c.label < 0 ? 1 : 1 + c.label % 3;
    const int k = o.k > std::numeric_limits<int>::max() - 3 ? o.k : o.k + m - 1;
    return {o.voting_step * m, k};
  }
};

template <class Scalar>
using Cloud = Eigen::Matrix<Scalar, Eigen::Dynamic, 3>;

template <class Scalar>
struct Problem {
  Cloud<Scalar> P0, P1, F0;
  Eigen::VectorXi c0, c1;
  rvloss::Options opt;
  int policy = 0;   ///< 0 DefaultPolicy, 1 PaperMaxPoolPolicy, 2 LabelPolicy
  int threads = 2;  ///< the thread count compared with 1
};

template <class Scalar>
Problem<Scalar> decode(Reader& r) {
  Problem<Scalar> p;
  const auto n0 = static_cast<Eigen::Index>(1 + r.below(12));
  auto n1 = static_cast<Eigen::Index>(1 + r.below(12));
  const std::uint8_t shape = r.byte();  // 0..249 consistent; 250.. one mismatch
  if (shape == 250) n1 = 0;
  // An offset of both clouds (UTM-like coordinates, or the extremes).
  const std::uint8_t o = r.byte();
  const Scalar offset = o < 200 ? Scalar(0) : coordinate<Scalar>(r);
  p.P0.resize(n0, 3);
  p.P1.resize(n1, 3);
  p.F0.resize(n0 + (shape == 251), 3);
  for (Eigen::Index i = 0; i < n0; ++i)
    for (int a = 0; a < 3; ++a) p.P0(i, a) = coordinate<Scalar>(r) + offset;
  for (Eigen::Index i = 0; i < n1; ++i)
    for (int a = 0; a < 3; ++a) p.P1(i, a) = coordinate<Scalar>(r) + offset;
  for (Eigen::Index i = 0; i < p.F0.rows(); ++i)
    for (int a = 0; a < 3; ++a) p.F0(i, a) = coordinate<Scalar>(r);
  p.c0.resize(n0 - (shape == 252));
  p.c1.resize(n1 + (shape == 253));
  for (Eigen::Index i = 0; i < p.c0.size(); ++i) p.c0[i] = pick(r, label_values());
  for (Eigen::Index i = 0; i < p.c1.size(); ++i) p.c1[i] = pick(r, label_values());
  p.opt.voting_step = pick(r, steps());
  p.opt.k = pick(r, ks());
  p.opt.bidirectional = !r.flag();
  p.opt.rigid_weight = pick(r, weights());
  p.opt.free_weight = pick(r, weights());
  p.opt.max_votes = pick(r, max_votes());
  if (r.byte() == 255) p.opt.num_threads = -1;
  p.policy = static_cast<int>(r.below(3));
  p.threads = pick(r, threads());
  return p;
}

/// The outcome of a call: its result, or the argument and message of its error.
template <class R>
struct Outcome {
  bool ok = false;
  std::string error;
  R r;
};

template <class Fn, class R>
void run(Outcome<R>& out, Fn&& fn) {
  try {
    out.r = fn();
    out.ok = true;
  } catch (const rvloss::invalid_argument& e) {
    const std::string what = e.what();
    expect(what.rfind(e.argument() + ": ", 0) == 0, "error message starts with the argument", what);
    out.error = what;
  } catch (const std::exception& e) {
    fail("unexpected exception", e.what());
  }
}

template <class Scalar>
bool same(const rvloss::Result<Scalar>& a, const rvloss::Result<Scalar>& b) {
  return a.loss == b.loss && a.grad == b.grad && a.rigid0 == b.rigid0 && a.free0 == b.free0 &&
         a.flow1 == b.flow1 && a.rigid1 == b.rigid1 && a.free1 == b.free1 && a.nn == b.nn;
}

template <class Scalar>
bool same(const rvloss::RefineResult<Scalar>& a, const rvloss::RefineResult<Scalar>& b) {
  return a.rigid == b.rigid && a.free == b.free;
}

template <class R>
void expect_same(const Outcome<R>& a, const Outcome<R>& b, const char* what) {
  expect(a.ok == b.ok, what, a.error + " | " + b.error);
  if (a.ok)
    expect(same(a.r, b.r), what);
  else
    expect(a.error == b.error, what, a.error + " | " + b.error);
}

template <class Scalar>
void expect_finite(const rvloss::Result<Scalar>& r) {
  expect(std::isfinite(r.loss) && r.loss >= 0, "loss is finite and >= 0");
  for (const auto* m : {&r.grad, &r.rigid0, &r.free0, &r.flow1, &r.rigid1, &r.free1})
    expect(m->allFinite(), "outputs are finite");
}

/// Tiny double problems: the result equals the brute-force oracle.
void expect_oracle(const Problem<double>& p, const rvloss::Result<double>& r) {
  const oracle::Compute o =
      oracle::compute(p.P0, p.P1, p.F0, p.c0, p.c1, p.opt.voting_step, p.opt.k, p.opt.bidirectional,
                      p.opt.rigid_weight, p.opt.free_weight);
  expect(r.rigid0 == o.rigid0 && r.free0 == o.free0, "forward labels equal the oracle");
  const double w = p.opt.rigid_weight + p.opt.free_weight;
  expect(std::abs(r.loss - o.loss) <= 1e-12 * std::max(1.0, std::abs(o.loss)), "loss = oracle",
         std::to_string(r.loss) + " vs " + std::to_string(o.loss));
  expect((r.grad - o.grad).cwiseAbs().maxCoeff() <= 1e-10 * std::max(w, 1e-300), "grad = oracle");
  if (!p.opt.bidirectional) return;
  expect(r.flow1 == o.flow1 && r.rigid1 == o.rigid1 && r.free1 == o.free1, "backward = oracle");
  for (Eigen::Index j = 0; j < r.nn.size(); ++j)
    expect(r.nn[j] == o.nn[static_cast<std::size_t>(j)], "nn = oracle");
}

template <class Scalar, class Policy>
void check(const Problem<Scalar>& p, const Policy& policy, rvloss::Workspace<Scalar>& ws) {
  using R = rvloss::Result<Scalar>;
  using F = rvloss::RefineResult<Scalar>;
  rvloss::Options one = p.opt, more = p.opt;
  if (one.num_threads >= 0) one.num_threads = 1;
  if (more.num_threads >= 0) more.num_threads = p.threads;

  Outcome<R> a, b, w;
  run(a, [&] { return rvloss::compute(p.P0, p.P1, p.F0, p.c0, p.c1, one, policy); });
  if (std::getenv("RVLOSS_FUZZ_TRACE"))  // what each problem of an input does
    std::fprintf(stderr, "compute %s %td x %td, policy %d: %s\n",
                 sizeof(Scalar) == 4 ? "float" : "double", p.P0.rows(), p.P1.rows(), p.policy,
                 a.ok ? "ok" : a.error.c_str());
  run(b, [&] { return rvloss::compute(p.P0, p.P1, p.F0, p.c0, p.c1, more, policy); });
  expect_same(a, b, "compute() is the same for 1 and more threads");
  run(w, [&] { return ws.compute(p.P0, p.P1, p.F0, p.c0, p.c1, more, policy); });
  expect_same(a, w, "a kept Workspace's compute() equals compute()");
  if (a.ok) expect_finite(a.r);

  Outcome<F> f, g, v;
  run(f, [&] { return rvloss::refine(p.P0, p.P1, p.F0, p.c0, one, policy); });
  run(g, [&] { return rvloss::refine(p.P0, p.P1, p.F0, p.c0, more, policy); });
  expect_same(f, g, "refine() is the same for 1 and more threads");
  run(v, [&] { return ws.refine(p.P0, p.P1, p.F0, p.c0, one, policy); });
  expect_same(f, v, "a kept Workspace's refine() equals refine()");
  if (a.ok) {
    expect(f.ok, "refine() accepts what compute() accepts", f.error);
    expect(f.r.rigid == a.r.rigid0 && f.r.free == a.r.free0,
           "refine() equals compute()'s forward pseudo labels");
  }
  if constexpr (std::is_same<Scalar, double>::value &&
                std::is_same<Policy, rvloss::DefaultPolicy>::value) {
    if (a.ok) expect_oracle(p, a.r);
  }
}

template <class Scalar>
void check_all(Reader& r) {
  rvloss::Workspace<Scalar> ws;  // kept over the problems of this input
  for (int round = 0; round < 3 && !r.empty(); ++round) {
    const Problem<Scalar> p = decode<Scalar>(r);
    if (p.policy == 1)
      check(p, rvloss::PaperMaxPoolPolicy{}, ws);
    else if (p.policy == 2 && std::is_same<Scalar, double>::value)
      check(p, LabelPolicy{}, ws);
    else
      check(p, rvloss::DefaultPolicy{}, ws);
  }
}

}  // namespace

int compute_one(const std::uint8_t* data, std::size_t size) {
  Reader r(data, size);
  if (r.flag())
    check_all<float>(r);
  else
    check_all<double>(r);
  return 0;
}

}  // namespace rvloss_fuzz

#ifdef RVLOSS_LIBFUZZER
extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return rvloss_fuzz::compute_one(data, size);
}
#endif
