// The CUDA backend (rvloss/cuda/rvloss.cuh) against the CPU backend. Built by g++ on the OMP
// device system (rvloss_cuda_omp_tests) and by nvcc for the GPU (bench/cuda/gpu_check.sh).
#include <doctest/doctest.h>

#include <thrust/iterator/counting_iterator.h>
#include <thrust/transform.h>
#include <Eigen/Core>
#include <cmath>
#include <cstdint>
#include <fstream>
#include <limits>
#include <rvloss/cluster/dbscan.hpp>
#include <rvloss/cuda/rvloss.cuh>
#include <rvloss/io/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <rvloss/synthetic/scene.hpp>
#include <string>
#include <vector>

#include "../results.hpp"
#include "../scenes.hpp"

#if defined(_OPENMP)
#include <omp.h>
#endif

namespace {

using results::check_identical;

using RowsF = Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor>;

struct FloatScene {
  Eigen::MatrixX3f P0, P1, F0;
  Eigen::VectorXi c0, c1;
};

FloatScene small_scene(std::uint64_t seed, int objects, int per_object, int clutter, double sigma) {
  const scenes::Scene s = scenes::random_scene(seed, objects, per_object, clutter, sigma);
  return {s.P0.cast<float>(), s.P1.cast<float>(), s.F0.cast<float>(), s.c0, s.c1};
}

/// A synthetic LiDAR pair of about `n` points per sweep, DBSCAN clusters, noisy ground truth
/// as the guidance.
FloatScene lidar_scene(Eigen::Index n, std::uint64_t seed) {
  const rvloss::ScenePair sp = rvloss::make_scene_with_points(n, seed);
  FloatScene s{sp.P0.cast<float>(), sp.P1.cast<float>(), sp.flow0.cast<float>(), {}, {}};
  scenes::Rng rng(seed);
  for (Eigen::Index i = 0; i < s.F0.rows(); ++i)
    for (Eigen::Index a = 0; a < 2; ++a)
      s.F0(i, a) += static_cast<float>(0.1 * (rng.uniform() - 0.5));
  s.c0 = rvloss::dbscan(s.P0, 0.5, 5);
  s.c1 = rvloss::dbscan(s.P1, 0.5, 5);
  return s;
}

std::string av2_dir() {
#ifdef RVLOSS_SHARED_DIR
  const std::string dir = std::string(RVLOSS_SHARED_DIR) + "/data/av2-demo";
#else
  const std::string dir = "../shared/data/av2-demo";
#endif
  return std::ifstream(dir + "/pc0.npy").good() ? dir : "";
}

template <class M>
M keep_rows(const M& m, const Eigen::VectorXi& ground) {
  M out(static_cast<Eigen::Index>((ground.array() == 0).count()), m.cols());
  Eigen::Index r = 0;
  for (Eigen::Index i = 0; i < m.rows(); ++i)
    if (ground[i] == 0) out.row(r++) = m.row(i);
  return out;
}

/// Fraction of rows equal in a and b.
double same_rows(const Eigen::MatrixX3f& a, const Eigen::MatrixX3f& b) {
  REQUIRE(a.rows() == b.rows());
  if (a.rows() == 0) return 1.0;
  Eigen::Index same = 0;
  for (Eigen::Index i = 0; i < a.rows(); ++i) same += a.row(i) == b.row(i);
  return static_cast<double>(same) / static_cast<double>(a.rows());
}

double cosine(const Eigen::MatrixX3f& a, const Eigen::MatrixX3f& b) {
  const double na = a.cast<double>().norm(), nb = b.cast<double>().norm();
  if (na == 0 && nb == 0) return 1.0;
  return (a.cast<double>().array() * b.cast<double>().array()).sum() / (na * nb);
}

/// The parity criteria, and the stronger exact match this backend is built for.
void check_parity(const rvloss::Result<float>& cpu, const rvloss::Result<float>& dev) {
  CHECK(same_rows(cpu.rigid0, dev.rigid0) >= 0.999);
  CHECK(same_rows(cpu.rigid1, dev.rigid1) >= 0.999);
  CHECK(std::abs(double(dev.loss) - double(cpu.loss)) <= 1e-4 * std::abs(double(cpu.loss)));
  CHECK(cosine(cpu.grad, dev.grad) >= 0.999);
  CHECK(results::same_labels(cpu, dev));
  CHECK(cpu.flow1 == dev.flow1);
  CHECK((cpu.grad - dev.grad).cwiseAbs().maxCoeff() <=
        1e-6f * (1 + cpu.grad.cwiseAbs().maxCoeff()));
}

/// The device's unweighted terms against the CPU's and against the loss they make up. The CPU
/// sums each term pairwise in numpy's order (vote/loss.hpp, detail::BlockedSum), the device in
/// fixed blocks in index order (cuda/detail/loss.cuh): the same norms, summed in another order,
/// so the two agree to ~1e-12 relative, not to the bit.
void check_terms(const rvloss::Result<float>& cpu, const rvloss::Result<float>& dev,
                 const rvloss::Options& opt) {
  const double c[4] = {cpu.terms.rigid0, cpu.terms.free0, cpu.terms.rigid1, cpu.terms.free1};
  const double d[4] = {dev.terms.rigid0, dev.terms.free0, dev.terms.rigid1, dev.terms.free1};
  for (int t = 0; t < 4; ++t) {
    CAPTURE(t);
    CHECK(std::isfinite(d[t]));
    CHECK(std::abs(d[t] - c[t]) <= 1e-12 * std::abs(c[t]));
  }
  if (!opt.bidirectional) {
    CHECK(d[2] == 0.0);
    CHECK(d[3] == 0.0);
  }
  // loss = w_r (rigid0 + rigid1) + w_f (free0 + free1), up to the loss's rounding to float.
  const double sum = opt.rigid_weight * (d[0] + d[2]) + opt.free_weight * (d[1] + d[3]);
  CHECK(std::abs(double(dev.loss) - sum) <= 1e-6 * std::abs(sum));
}

/// Original index of the grid's nearest point to query row t.
struct NearestIndex {
  rvloss::cuda::detail::GridView g;
  const float* q;
  RVLOSS_HD std::uint32_t operator()(std::uint64_t t) const {
    return g.index[g.nearest(q[3 * t], q[3 * t + 1], q[3 * t + 2])];
  }
};

template <class Fn>
std::string argument_of(Fn&& fn) {
  try {
    fn();
  } catch (const rvloss::invalid_argument& e) {
    return e.argument();
  }
  return "(no exception)";
}

template <class Fn>
std::string message_of(Fn&& fn) {
  try {
    fn();
  } catch (const std::exception& e) {
    return e.what();
  }
  return "(no exception)";
}

}  // namespace

TEST_CASE(
    "cuda grid: nearest equals brute force (ties to the smallest index, far queries, tiny and "
    "huge coordinates)") {
  namespace d = rvloss::cuda::detail;
  scenes::Rng rng(7);
  // Scales: metres; squared distances below float's normal range (ties by underflow); 1e6.
  for (const float scale : {1.0f, 1e-18f, 1e6f})
    for (int trial = 0; trial < 6; ++trial) {
      CAPTURE(scale);
      const int n = trial == 0 ? 1 : 50 + 500 * trial;
      RowsF Q(n, 3);
      for (int i = 0; i < n; ++i) {
        // Points on a few planes (a LiDAR-like surface distribution), snapped to a 5 cm lattice
        // so that equidistant points (ties) are common, plus exact duplicates.
        const double x = rng.uniform(-30, 30), y = rng.uniform(-30, 30);
        const double z = trial % 2 ? 0.5 * rng.below(3) : rng.uniform(0, 2);
        Q.row(i) << float(std::round(x * 20) / 20), float(std::round(y * 20) / 20),
            float(std::round(z * 20) / 20);
        if (i > 0 && rng.below(10) == 0) Q.row(i) = Q.row(rng.below(i));
      }
      Q *= scale;
      const int nq = 400;
      RowsF q(nq, 3);
      for (int t = 0; t < nq; ++t) {
        const double spread = t % 10 == 0 ? 200 : 35;
        q.row(t) << float(std::round(rng.uniform(-spread, spread) * 20) / 20),
            float(std::round(rng.uniform(-spread, spread) * 20) / 20),
            float(std::round(rng.uniform(-3, 5) * 20) / 20);
      }
      q *= scale;
      std::vector<int> expected(static_cast<std::size_t>(nq));
      const rvloss::KdTree<float> tree(Q);
      for (int t = 0; t < nq; ++t) {
        float best = std::numeric_limits<float>::infinity();
        for (int i = 0; i < n; ++i) {
          const float dx = q(t, 0) - Q(i, 0), dy = q(t, 1) - Q(i, 1), dz = q(t, 2) - Q(i, 2);
          const float dist = dx * dx + dy * dy + dz * dz;
          if (dist < best) best = dist, expected[static_cast<std::size_t>(t)] = i;
        }
        REQUIRE(static_cast<int>(tree.nearest(Eigen::Vector3f(q.row(t).transpose()))) ==
                expected[static_cast<std::size_t>(t)]);
      }
      rvloss::cuda::DeviceWorkspace ws;
      const auto dQ = d::upload(ws, Q.data(), 3 * static_cast<std::size_t>(n));
      const auto dq = d::upload(ws, q.data(), 3 * static_cast<std::size_t>(nq));
      // Automatic cells, and fixed ones from finer to much coarser than the spacing.
      for (const double cell : {0.0, 0.2, 1.0, 25.0}) {
        const d::Grid grid(ws, dQ.get(), nullptr, static_cast<std::uint64_t>(n), cell * scale);
        d::Buffer<std::uint32_t> found(ws, static_cast<std::size_t>(nq));
        thrust::transform(d::policy(ws), thrust::counting_iterator<std::uint64_t>(0),
                          thrust::counting_iterator<std::uint64_t>(static_cast<std::uint64_t>(nq)),
                          found.get(), NearestIndex{grid.view(), dq.get()});
        std::vector<std::uint32_t> got(static_cast<std::size_t>(nq));
        d::to_host(ws, found.get(), got.size(), got.data());
        for (int t = 0; t < nq; ++t)
          REQUIRE(static_cast<int>(got[static_cast<std::size_t>(t)]) ==
                  expected[static_cast<std::size_t>(t)]);
      }
    }
}

TEST_CASE("cuda keys: packing and quantization equal votes.hpp") {
  namespace d = rvloss::cuda::detail;
  for (const std::int32_t ix : {-2147483645, -7, -1, 0, 1, 12, 2147483645})
    for (const std::int32_t iy : {-2147483645, -3, 0, 5, 2147483645}) {
      CHECK(d::make_key(ix, iy) == rvloss::make_key(ix, iy));
      CHECK(d::key_x(d::make_key(ix, iy)) == ix);
      CHECK(d::key_y(d::make_key(ix, iy)) == iy);
    }
  for (const double v : {-1.0, -0.015, -0.005, -0.0049, 0.0, 0.004999, 0.005, 0.0151, 3.7, 1e6})
    for (const double step : {0.01, 0.1, 0.37})
      CHECK(d::quantize(v, step) == rvloss::quantize(v, step));
}

TEST_CASE("cuda compute: equals the CPU backend on small random scenes") {
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    const FloatScene s = small_scene(seed, 1 + static_cast<int>(seed % 4), 30, 25, 0.2);
    for (const bool bidi : {true, false}) {
      rvloss::Options opt;
      opt.bidirectional = bidi;
      opt.k = seed % 2 ? 10 : 2;
      opt.voting_step = seed % 3 ? 0.01 : 0.2;
      opt.free_weight = seed % 3 ? 1.0 : 0.25;
      opt.rigid_weight = seed % 5 ? 1.0 : 0.0;
      const auto cpu = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      const auto dev = rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      check_parity(cpu, dev);
      check_terms(cpu, dev, opt);
      if (!bidi) {
        CHECK(dev.flow1.rows() == 0);
        CHECK(dev.nn.size() == 0);
      }
    }
  }
}

TEST_CASE("cuda compute: degenerate inputs (one point, duplicates, all singletons, one cluster)") {
  rvloss::Options opt;
  {
    const Eigen::MatrixX3f P0 = Eigen::MatrixX3f::Constant(1, 3, 1.0f);
    const Eigen::MatrixX3f P1 = Eigen::MatrixX3f::Constant(1, 3, 1.5f);
    const Eigen::MatrixX3f F0 = Eigen::MatrixX3f::Zero(1, 3);
    const Eigen::VectorXi c = Eigen::VectorXi::Constant(1, -1);
    check_parity(rvloss::compute(P0, P1, F0, c, c, opt),
                 rvloss::cuda::compute(P0, P1, F0, c, c, opt));
  }
  {
    // Every point duplicated: ties everywhere, nn must take the smallest index.
    FloatScene s = small_scene(3, 2, 20, 10, 0.1);
    const Eigen::Index n = s.P0.rows();
    Eigen::MatrixX3f P0(2 * n, 3), F0(2 * n, 3);
    Eigen::VectorXi c0(2 * n);
    P0 << s.P0, s.P0;
    F0 << s.F0, -s.F0;
    c0 << s.c0, Eigen::VectorXi::Constant(n, -1);
    check_parity(rvloss::compute(P0, s.P1, F0, c0, s.c1, opt),
                 rvloss::cuda::compute(P0, s.P1, F0, c0, s.c1, opt));
    const Eigen::VectorXi one0 = Eigen::VectorXi::Zero(2 * n), one1 = Eigen::VectorXi::Zero(n);
    check_parity(rvloss::compute(P0, s.P1, F0, one0, one1, opt),
                 rvloss::cuda::compute(P0, s.P1, F0, one0, one1, opt));
  }
}

TEST_CASE("cuda compute: equals the CPU backend on synthetic LiDAR scenes") {
  for (const std::uint64_t seed : {1u, 2u}) {
    const FloatScene s = lidar_scene(seed == 1 ? 6000 : 12000, seed);
    rvloss::Options opt;
    const auto cpu = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
    const auto dev = rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
    check_parity(cpu, dev);
    check_terms(cpu, dev, opt);
    MESSAGE("synthetic " << s.P0.rows() << " + " << s.P1.rows() << " points: loss cpu " << cpu.loss
                         << " cuda " << dev.loss);
  }
}

TEST_CASE(
    "cuda compute: the terms equal the CPU's and make up the loss (several sum blocks, both "
    "directions and one, several weights)") {
  const FloatScene s = lidar_scene(7000, 5);  // more rows than kSumBlock in each direction
  REQUIRE(s.P0.rows() > 2 * static_cast<Eigen::Index>(rvloss::cuda::detail::kSumBlock));
  REQUIRE(s.P1.rows() > 2 * static_cast<Eigen::Index>(rvloss::cuda::detail::kSumBlock));
  const double weights[][2] = {{1.0, 1.0}, {0.3, 2.0}, {0.0, 1.0}, {1.5, 0.0}};
  for (const bool bidi : {true, false})
    for (const auto& w : weights) {
      CAPTURE(bidi);
      CAPTURE(w[0]);
      CAPTURE(w[1]);
      rvloss::Options opt;
      opt.bidirectional = bidi;
      opt.rigid_weight = w[0];
      opt.free_weight = w[1];
      const auto cpu = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      const auto dev = rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
      check_parity(cpu, dev);
      check_terms(cpu, dev, opt);
      CHECK(dev.terms.rigid0 > 0);
      CHECK(dev.terms.free0 > 0);
      if (bidi) {
        CHECK(dev.terms.rigid1 > 0);
        CHECK(dev.terms.free1 > 0);
      }
    }
  // Through the device entry point: the terms output leaves the loss and the gradient as they
  // are without it, to the bit; the backward terms are written (0) when not bidirectional.
  namespace d = rvloss::cuda::detail;
  const auto L0 = static_cast<std::size_t>(s.P0.rows());
  rvloss::cuda::DeviceWorkspace ws;
  const d::Uploaded up = d::upload_inputs(ws, s.P0, s.P1, s.F0, s.c0, s.c1);
  for (const bool bidi : {true, false}) {
    CAPTURE(bidi);
    rvloss::Options opt;
    opt.bidirectional = bidi;
    opt.rigid_weight = 0.7;
    opt.free_weight = 1.9;
    d::Buffer<float> loss(ws, 1), grad(ws, 3 * L0), loss_t(ws, 1), grad_t(ws, 3 * L0);
    d::Buffer<double> terms(ws, 4);
    const double nan = std::numeric_limits<double>::quiet_NaN();
    const double before[4] = {nan, nan, nan, nan};
    d::to_device(ws, before, 4, terms.get());
    rvloss::cuda::DeviceOutputs plain;
    plain.loss = loss.get();
    plain.grad = grad.get();
    rvloss::cuda::compute(up.in, plain, opt, ws);
    rvloss::cuda::DeviceOutputs with = plain;
    with.loss = loss_t.get();
    with.grad = grad_t.get();
    with.terms = terms.get();
    rvloss::cuda::compute(up.in, with, opt, ws);
    CHECK(d::read(ws, loss.get()) == d::read(ws, loss_t.get()));
    RowsF g(static_cast<Eigen::Index>(L0), 3), gt(static_cast<Eigen::Index>(L0), 3);
    d::to_host(ws, grad.get(), 3 * L0, g.data());
    d::to_host(ws, grad_t.get(), 3 * L0, gt.data());
    CHECK(g == gt);
    double t[4];
    d::to_host(ws, terms.get(), 4, t);
    const auto cpu = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
    const double c[4] = {cpu.terms.rigid0, cpu.terms.free0, cpu.terms.rigid1, cpu.terms.free1};
    for (int i = 0; i < 4; ++i) {
      CAPTURE(i);
      CHECK(std::abs(t[i] - c[i]) <= 1e-12 * std::abs(c[i]));
    }
    if (!bidi) {
      CHECK(t[2] == 0.0);
      CHECK(t[3] == 0.0);
    }
  }
}

TEST_CASE("cuda compute and refine: equal the CPU backend on av2-demo") {
  const std::string dir = av2_dir();
  if (dir.empty()) {
    MESSAGE("skipping: av2-demo not found (RVLOSS_SHARED_DIR/data/av2-demo)");
    return;
  }
  const Eigen::VectorXi g0 = rvloss::npy::load_labels(dir + "/ground0.npy");
  const Eigen::VectorXi g1 = rvloss::npy::load_labels(dir + "/ground1.npy");
  FloatScene s;
  s.P0 = keep_rows(Eigen::MatrixX3f(rvloss::npy::load_matrix<float>(dir + "/pc0.npy", 3)), g0);
  s.P1 = keep_rows(Eigen::MatrixX3f(rvloss::npy::load_matrix<float>(dir + "/pc1.npy", 3)), g1);
  s.F0 =
      keep_rows(Eigen::MatrixX3f(rvloss::npy::load_matrix<float>(dir + "/estimate0.npy", 3)), g0);
  s.c0 = rvloss::dbscan(s.P0, 0.5, 5);
  s.c1 = rvloss::dbscan(s.P1, 0.5, 5);
  rvloss::Options opt;
  const auto cpu = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  const auto dev = rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  check_parity(cpu, dev);
  check_terms(cpu, dev, opt);
  MESSAGE("av2-demo " << s.P0.rows() << " + " << s.P1.rows() << " points: loss cpu " << cpu.loss
                      << " cuda " << dev.loss << ", rigid0 rows equal "
                      << same_rows(cpu.rigid0, dev.rigid0) << ", gradient cosine "
                      << cosine(cpu.grad, dev.grad) << "; seconds cpu " << cpu.timings.total
                      << " cuda backend " << dev.timings.total);
  const auto rc = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
  const auto rd = rvloss::cuda::refine(s.P0, s.P1, s.F0, s.c0, opt);
  CHECK(rc.rigid == rd.rigid);
  CHECK(rc.free == rd.free);
}

TEST_CASE("cuda refine: equals the CPU backend") {
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const FloatScene s = small_scene(seed, 3, 40, 30, 0.1);
    rvloss::Options opt;
    opt.k = static_cast<int>(seed);
    const auto cpu = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
    const auto dev = rvloss::cuda::refine(s.P0, s.P1, s.F0, s.c0, opt);
    CHECK(cpu.rigid == dev.rigid);
    CHECK(cpu.free == dev.free);
  }
}

TEST_CASE("cuda refine: more than 256 candidates per cluster equal the CPU backend") {
  const FloatScene s = small_scene(41, 1, 1500, 0, 0.4);
  rvloss::Options opt;
  opt.k = 400;
  const auto cpu = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
  const auto dev = rvloss::cuda::refine(s.P0, s.P1, s.F0, s.c0, opt);
  CHECK(cpu.rigid == dev.rigid);
  CHECK(cpu.free == dev.free);
}

TEST_CASE("cuda compute: identical output on repeated runs, workspaces and thread counts") {
  const FloatScene s = lidar_scene(5000, 3);
  rvloss::Options opt;
  const auto first = rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  const auto same = [&](const rvloss::Result<float>& r) {
    check_identical(first, r);
    CHECK(r.terms.rigid0 == first.terms.rigid0);
    CHECK(r.terms.free0 == first.terms.free0);
    CHECK(r.terms.rigid1 == first.terms.rigid1);
    CHECK(r.terms.free1 == first.terms.free1);
  };
  same(rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
#if defined(_OPENMP) && !RVLOSS_CUDA_ON_GPU
  const int saved = omp_get_max_threads();
  for (const int threads : {1, 2, 3, 8}) {
    omp_set_num_threads(threads);
    same(rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
  }
  omp_set_num_threads(saved);
#endif
}

TEST_CASE("cuda compute: device entry points with caller buffers and a kept workspace") {
  const FloatScene s = small_scene(5, 3, 30, 20, 0.1);
  const auto L0 = static_cast<std::size_t>(s.P0.rows()), L1 = static_cast<std::size_t>(s.P1.rows());
  rvloss::cuda::DeviceWorkspace ws;
  namespace d = rvloss::cuda::detail;
  const d::Uploaded up = d::upload_inputs(ws, s.P0, s.P1, s.F0, s.c0, s.c1);
  const rvloss::cuda::DeviceInputs& in = up.in;
  const rvloss::Options opt;
  const auto cpu = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  for (int round = 0; round < 2; ++round) {
    d::Buffer<float> loss(ws, 1), grad(ws, 3 * L0);
    rvloss::cuda::DeviceOutputs out;
    out.loss = loss.get();
    out.grad = grad.get();
    rvloss::cuda::compute(in, out, opt, ws);
    CHECK(d::read(ws, loss.get()) == doctest::Approx(cpu.loss).epsilon(1e-6));
    RowsF g(static_cast<Eigen::Index>(L0), 3);
    d::to_host(ws, grad.get(), 3 * L0, g.data());
    CHECK(Eigen::MatrixX3f(g) == cpu.grad);
  }
  const rvloss::cuda::DeviceResult r = rvloss::cuda::compute(in, opt, ws);
  CHECK(r.loss == doctest::Approx(cpu.loss).epsilon(1e-6));
  CHECK(r.nn.size() == L1);
  CHECK(std::abs(r.terms.rigid0 - cpu.terms.rigid0) <= 1e-12 * cpu.terms.rigid0);
  CHECK(std::abs(r.terms.free1 - cpu.terms.free1) <= 1e-12 * cpu.terms.free1);
  const rvloss::cuda::DeviceRefineResult f = rvloss::cuda::refine(in, opt);
  const auto cf = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
  CHECK(d::download_rows(ws, f.rigid.data(), L0) == cf.rigid);
  CHECK(d::download_rows(ws, f.free.data(), L0) == cf.free);
}

TEST_CASE("cuda compute: bad input throws what the CPU throws, naming the argument") {
  const FloatScene s = small_scene(2, 2, 10, 5, 0.1);
  const rvloss::Options ok;
  const auto same = [&](const Eigen::MatrixX3f& P0, const Eigen::MatrixX3f& P1,
                        const Eigen::MatrixX3f& F0, const Eigen::VectorXi& c0,
                        const Eigen::VectorXi& c1, const rvloss::Options& opt,
                        const std::string& argument) {
    const std::string cpu = message_of([&] { rvloss::compute(P0, P1, F0, c0, c1, opt); });
    CHECK(argument_of([&] { rvloss::cuda::compute(P0, P1, F0, c0, c1, opt); }) == argument);
    CHECK(message_of([&] { rvloss::cuda::compute(P0, P1, F0, c0, c1, opt); }) == cpu);
    if (argument != "c1")
      CHECK(argument_of([&] { rvloss::cuda::refine(P0, P1, F0, c0, opt); }) == argument);
  };
  const Eigen::MatrixX3f empty(0, 3);
  same(empty, s.P1, empty, Eigen::VectorXi(0), s.c1, ok, "P0");
  same(s.P0, empty, s.F0, s.c0, Eigen::VectorXi(0), ok, "P1");
  same(s.P0, s.P1, s.F0.topRows(3), s.c0, s.c1, ok, "F0");
  same(s.P0, s.P1, s.F0, s.c0.head(2), s.c1, ok, "c0");
  same(s.P0, s.P1, s.F0, s.c0, s.c1.head(2), ok, "c1");
  Eigen::MatrixX3f bad = s.P0;
  bad(3, 1) = std::numeric_limits<float>::quiet_NaN();
  same(bad, s.P1, s.F0, s.c0, s.c1, ok, "P0");
  bad = s.F0;
  bad(4, 2) = std::numeric_limits<float>::infinity();
  same(s.P0, s.P1, bad, s.c0, s.c1, ok, "F0");
  bad = s.P1;
  bad(0, 0) = -std::numeric_limits<float>::infinity();
  same(s.P0, bad, s.F0, s.c0, s.c1, ok, "P1");
  rvloss::Options opt;
  opt.voting_step = 0;
  same(s.P0, s.P1, s.F0, s.c0, s.c1, opt, "voting_step");
  opt.voting_step = std::numeric_limits<double>::quiet_NaN();
  same(s.P0, s.P1, s.F0, s.c0, s.c1, opt, "voting_step");
  opt.voting_step = 1e-12;  // bins beyond the key range
  same(s.P0, s.P1, s.F0, s.c0, s.c1, opt, "voting_step");
  opt = ok;
  opt.k = 0;
  same(s.P0, s.P1, s.F0, s.c0, s.c1, opt, "k");
  opt = ok;
  opt.free_weight = -1;
  same(s.P0, s.P1, s.F0, s.c0, s.c1, opt, "free_weight");
}

TEST_CASE("cuda compute: device entry points check what raw pointers allow") {
  const FloatScene s = small_scene(4, 2, 10, 5, 0.1);
  const auto L0 = static_cast<std::size_t>(s.P0.rows()), L1 = static_cast<std::size_t>(s.P1.rows());
  namespace d = rvloss::cuda::detail;
  rvloss::cuda::DeviceWorkspace ws;
  RowsF bad = s.P1;
  bad(2, 2) = std::numeric_limits<float>::quiet_NaN();
  const d::Uploaded up = d::upload_inputs(ws, s.P0, s.P1, s.F0, s.c0, s.c1);
  const auto dbad = d::upload(ws, bad.data(), 3 * L1);
  const rvloss::cuda::DeviceInputs& in = up.in;
  d::Buffer<float> loss(ws, 1), grad(ws, 3 * L0);
  rvloss::cuda::DeviceOutputs out;
  out.loss = loss.get();
  out.grad = grad.get();
  const rvloss::Options opt;
  rvloss::cuda::compute(in, out, opt, ws.stream());
  CHECK(d::read(ws, loss.get()) ==
        doctest::Approx(rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt).loss));
  auto b = in;
  b.P1 = dbad.get();
  CHECK(message_of([&] { rvloss::cuda::compute(b, out, opt, ws); }) ==
        "P1: non-finite value in row 2");
  b = in;
  b.P0 = nullptr;
  CHECK(argument_of([&] { rvloss::cuda::compute(b, out, opt, ws); }) == "P0");
  b = in;
  b.L0 = 0;
  CHECK(argument_of([&] { rvloss::cuda::compute(b, out, opt, ws); }) == "P0");
  b = in;
  b.c1 = nullptr;
  CHECK(argument_of([&] { rvloss::cuda::compute(b, out, opt, ws); }) == "c1");
  CHECK(argument_of([&] { rvloss::cuda::refine(b, opt, ws); }) != "c1");
  b = in;
  b.F0 = nullptr;
  CHECK(argument_of([&] { rvloss::cuda::refine(b, opt, ws); }) == "F0");
  auto o = out;
  o.grad = nullptr;
  CHECK(argument_of([&] { rvloss::cuda::compute(in, o, opt, ws); }) == "grad");
  rvloss::Options k0;
  k0.k = 0;
  CHECK(argument_of([&] { rvloss::cuda::compute(in, out, k0, ws); }) == "k");
}

TEST_CASE("cuda: Selection::consistency equals the CPU backend") {
  rvloss::Options opt;
  opt.selection = rvloss::Selection::consistency;
  for (std::uint64_t seed = 1; seed <= 8; ++seed) {
    const FloatScene s = small_scene(seed, 1 + static_cast<int>(seed % 4), 40, 25, 0.3);
    opt.k = seed % 2 ? 10 : 1;
    opt.bidirectional = seed % 3 != 0;
    check_parity(rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt),
                 rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
    const auto rc = rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt);
    const auto rd = rvloss::cuda::refine(s.P0, s.P1, s.F0, s.c0, opt);
    CHECK(rc.rigid == rd.rigid);
    CHECK(rc.free == rd.free);
  }
  opt = rvloss::Options();
  opt.selection = rvloss::Selection::consistency;
  const FloatScene s = lidar_scene(8000, 4);
  const auto cpu = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  const auto dev = rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  check_parity(cpu, dev);
  check_terms(cpu, dev, opt);
  // The rule changes the labels of this scene, so the parity above covers it.
  CHECK_FALSE(results::same_labels(cpu, rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1)));
  const std::string dir = av2_dir();
  if (dir.empty()) return;
  const Eigen::VectorXi g0 = rvloss::npy::load_labels(dir + "/ground0.npy");
  FloatScene a;
  a.P0 = keep_rows(Eigen::MatrixX3f(rvloss::npy::load_matrix<float>(dir + "/pc0.npy", 3)), g0);
  a.P1 = keep_rows(Eigen::MatrixX3f(rvloss::npy::load_matrix<float>(dir + "/pc1.npy", 3)),
                   rvloss::npy::load_labels(dir + "/ground1.npy"));
  a.F0 =
      keep_rows(Eigen::MatrixX3f(rvloss::npy::load_matrix<float>(dir + "/estimate0.npy", 3)), g0);
  a.c0 = rvloss::dbscan(a.P0, 0.5, 5);
  const auto rc = rvloss::refine(a.P0, a.P1, a.F0, a.c0, opt);
  const auto rd = rvloss::cuda::refine(a.P0, a.P1, a.F0, a.c0, opt);
  CHECK(rc.rigid == rd.rigid);
  CHECK(rc.free == rd.free);
}

TEST_CASE("cuda: RigidModel::se2 is refused with invalid_argument naming rigid_model") {
  const FloatScene s = small_scene(6, 2, 20, 5, 0.1);
  rvloss::Options opt;
  opt.rigid_model = rvloss::RigidModel::se2;
  CHECK(argument_of([&] { rvloss::cuda::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt); }) ==
        "rigid_model");
  CHECK(argument_of([&] { rvloss::cuda::refine(s.P0, s.P1, s.F0, s.c0, opt); }) == "rigid_model");
  rvloss::cuda::DeviceWorkspace ws;
  namespace d = rvloss::cuda::detail;
  const d::Uploaded up = d::upload_inputs(ws, s.P0, s.P1, s.F0, s.c0, s.c1);
  CHECK(argument_of([&] { rvloss::cuda::compute(up.in, opt, ws); }) == "rigid_model");
  CHECK(argument_of([&] { rvloss::cuda::refine(up.in, opt, ws); }) == "rigid_model");
}
