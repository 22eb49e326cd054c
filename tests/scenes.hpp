#pragma once
// Small random scenes for tests: a few boxes of points moving rigidly, static clutter,
// noisy guidance. Deterministic (own PRNG, no std:: distributions).

#include <Eigen/Core>
#include <cmath>
#include <cstdint>

namespace scenes {

struct Rng {
  std::uint64_t s;
  explicit Rng(std::uint64_t seed) : s(seed * 0x9E3779B97F4A7C15ull + 1) {}
  std::uint64_t next() {
    std::uint64_t z = (s += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double uniform(double a = 0, double b = 1) {
    return a + (b - a) * static_cast<double>(next() >> 11) * 0x1.0p-53;
  }
  int below(int n) { return static_cast<int>(next() % static_cast<std::uint64_t>(n)); }
};

struct Scene {
  Eigen::MatrixX3d P0, P1, F0, gt0;
  Eigen::VectorXi c0, c1;
};

/// `n` random points in a 4 x 2 x 1.5 m box (P) and the same points moved by `t` (Q).
struct Box {
  Eigen::MatrixX3d P, Q;
};
inline Box translated_box(int n, std::uint64_t seed, const Eigen::RowVector3d& t) {
  Rng rng(seed);
  Box b;
  b.P.resize(n, 3);
  for (int i = 0; i < n; ++i)
    b.P.row(i) << rng.uniform(0, 4), rng.uniform(0, 2), rng.uniform(0, 1.5);
  b.Q = b.P.rowwise() + t;
  return b;
}

/// `objects` boxes of `per_object` points each (moving by up to 1 m) and `clutter` static
/// unclustered points; P1 is sampled anew from the moved surfaces; F0 = gt + noise(sigma).
inline Scene random_scene(std::uint64_t seed, int objects = 4, int per_object = 40,
                          int clutter = 30, double sigma = 0.05) {
  Rng rng(seed);
  Scene s;
  const int n = objects * per_object + clutter;
  s.P0.resize(n, 3);
  s.P1.resize(n, 3);
  s.gt0.resize(n, 3);
  s.c0.resize(n);
  s.c1.resize(n);
  int row = 0;
  for (int o = 0; o < objects; ++o) {
    const Eigen::Vector3d centre(rng.uniform(-20, 20), rng.uniform(-20, 20), 1.0);
    const Eigen::Vector3d motion(rng.uniform(-1, 1), rng.uniform(-1, 1), 0);
    for (int p = 0; p < per_object; ++p, ++row) {
      const Eigen::Vector3d a(rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-0.7, 0.7));
      const Eigen::Vector3d b(rng.uniform(-2, 2), rng.uniform(-1, 1), rng.uniform(-0.7, 0.7));
      s.P0.row(row) = (centre + a).transpose();
      s.P1.row(row) = (centre + b + motion).transpose();
      s.gt0.row(row) = motion.transpose();
      s.c0[row] = 10 * o + 3;  // non-contiguous ids
      s.c1[row] = 7 * o;
    }
  }
  for (int p = 0; p < clutter; ++p, ++row) {
    const Eigen::Vector3d a(rng.uniform(-25, 25), rng.uniform(-25, 25), rng.uniform(0, 3));
    s.P0.row(row) = a.transpose();
    s.P1.row(row) =
        (a + Eigen::Vector3d(rng.uniform(-0.05, 0.05), rng.uniform(-0.05, 0.05), 0)).transpose();
    s.gt0.row(row).setZero();
    s.c0[row] = -1 - rng.below(3);
    s.c1[row] = -1;
  }
  s.F0 = s.gt0;
  for (int i = 0; i < n; ++i)
    for (int a = 0; a < 3; ++a) s.F0(i, a) += sigma * (rng.uniform() + rng.uniform() - 1.0) * 1.7;
  return s;
}

}  // namespace scenes
