#pragma once

/// \file
/// Deterministic synthetic LiDAR scene pairs: a rotating multi-beam sensor above a flat ground
/// plane, observing oriented boxes (moving and parked vehicles, walls, buildings, poles) at two
/// instants. Used by the demo, the tests and the benchmarks. The output depends only on the
/// parameters and on the platform's `std::sin`/`std::cos`/`std::atan2`/`std::log`/`std::sqrt`;
/// no `<random>` distribution is used.

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <stdexcept>
#include <utility>
#include <vector>

namespace rvloss {

/// Small deterministic pseudo-random generator (splitmix64) with its own uniform and Gaussian
/// sampling, so that scenes are identical across standard libraries.
class SplitMix64 {
 public:
  /// Seeds the generator; every seed (0 included) gives a full-period sequence.
  explicit SplitMix64(std::uint64_t seed) : state_(seed) {}

  /// Next 64 random bits.
  std::uint64_t next() {
    state_ += 0x9E3779B97F4A7C15ULL;
    std::uint64_t z = state_;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ULL;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBULL;
    return z ^ (z >> 31);
  }

  /// Uniform double in [0, 1), 53 random bits.
  double uniform() { return static_cast<double>(next() >> 11) * (1.0 / 9007199254740992.0); }

  /// Uniform double in [lo, hi).
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }

  /// Standard normal sample (Box-Muller, one value per call).
  double gaussian() {
    const double u1 = 1.0 - uniform();
    const double u2 = uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(6.283185307179586 * u2);
  }

 private:
  std::uint64_t state_;
};

/// Parameters of make_scene(). Lengths in metres, angles in degrees, times in seconds.
struct SceneOptions {
  /// Seed of the object layout and of the range noise.
  std::uint64_t seed = 1;
  /// Elevation channels of the rotating LiDAR, evenly spaced in [min, max] elevation.
  int beams = 64;
  /// Elevation of the lowest beam (deg, negative = towards the ground).
  double min_elevation_deg = -25;
  /// Elevation of the highest beam (deg).
  double max_elevation_deg = 15;
  /// Rays per revolution, evenly spaced in azimuth starting at azimuth 0 (the +x axis).
  int azimuth_steps = 1800;
  /// Maximum range (m, measured from the sensor centre); points farther are dropped.
  double max_range = 70.0;
  /// Height of the sensor centre above the ground plane z = 0 (m).
  double sensor_height = 1.8;
  /// Number of cars to place (a quarter of them parked, the rest moving at 2-15 m/s).
  int num_cars = 8;
  /// Number of trucks to place (a third of them parked, the rest moving at 2-12 m/s).
  int num_trucks = 2;
  /// Number of static structures, cycling through wall, pole, building, parked car.
  int num_static = 12;
  /// Time between the two sweeps (s).
  double frame_dt = 0.1;
  /// When false, ground hits are removed from the output.
  bool keep_ground = false;
  /// Standard deviation of Gaussian noise added to every range (m, 0 = exact).
  double range_noise = 0.0;
  /// Fraction of the moving vehicles that also turn (yaw rate uniform in +-max_yaw_rate).
  double turning_fraction = 1.0 / 3.0;
  /// Largest |yaw rate| of a turning vehicle (rad/s).
  double max_yaw_rate = 0.3;
};

/// Kind of a scene object.
enum class ObjectKind { kCar, kTruck, kWall, kBuilding, kPole };

/// An oriented box with vertical axis that moves rigidly at constant velocity and yaw rate.
/// The box spans `center +- R(yaw) * half_extent`, with R the rotation about +z.
struct SceneObject {
  /// What the box represents.
  ObjectKind kind = ObjectKind::kCar;
  /// Box centre at time 0 (m, sensor frame, ground plane z = 0).
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  /// Half size along the box axes: heading, lateral, vertical (m, all > 0).
  Eigen::Vector3d half_extent = Eigen::Vector3d::Ones();
  /// Heading at time 0: angle of the box x axis from the sensor x axis about +z (rad).
  double yaw = 0.0;
  /// Translation velocity of the centre in the xy plane (m/s), along the heading at time 0.
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  /// Rotation rate about the vertical axis through the centre (rad/s).
  double yaw_rate = 0.0;

  /// True when the object moves (non-zero velocity or yaw rate).
  bool is_moving() const { return velocity.x() != 0.0 || velocity.y() != 0.0 || yaw_rate != 0.0; }

  /// Box centre at time t (s): `center + (velocity * t, 0)` (m).
  Eigen::Vector3d center_at(double t) const {
    return Eigen::Vector3d(center.x() + velocity.x() * t, center.y() + velocity.y() * t,
                           center.z());
  }

  /// Heading at time t (s): `yaw + yaw_rate * t` (rad).
  double yaw_at(double t) const { return yaw + yaw_rate * t; }

  /// Rigid displacement over `dt` (s) of the point `p` attached to the box at time 0 (m):
  /// `pose(dt) * pose(0)^-1 * p - p`. Exactly `(velocity * dt, 0)` when `yaw_rate == 0`.
  Eigen::Vector3d displacement(const Eigen::Vector3d& p, double dt) const {
    const double a = yaw_rate * dt;
    const double c = std::cos(a);
    const double s = std::sin(a);
    const double qx = p.x() - center.x();
    const double qy = p.y() - center.y();
    return Eigen::Vector3d((c * qx - s * qy - qx) + velocity.x() * dt,
                           (s * qx + c * qy - qy) + velocity.y() * dt, 0.0);
  }
};

/// Two consecutive sweeps of a synthetic scene with ground truth.
/// Rows of P0 are ordered by azimuth step, then by beam (lowest first); likewise P1.
struct ScenePair {
  /// Sweep 0 (#P0 by 3) and sweep 1 (#P1 by 3), metres, sensor frame (ego static), ground z = 0.
  Eigen::MatrixX3d P0, P1;
  /// Ground-truth flow of P0 (#P0 by 3, m per frame_dt); 0 for static and ground points.
  Eigen::MatrixX3d flow0;
  /// Object id per point (#P0, #P1): an index into `objects`, or -1 for ground hits.
  Eigen::VectorXi object0, object1;
  /// 1 where the point is a ground hit (#P0, #P1); all zeros unless keep_ground.
  Eigen::VectorXi ground0, ground1;
  /// 1 where |flow0| > 0 (#P0).
  Eigen::VectorXi dynamic0;
  /// The placed objects; an object id indexes this vector.
  std::vector<SceneObject> objects;
};

namespace detail {

/// Footprint rectangle in the xy plane: centre, unit heading (c, s), half sizes.
struct Footprint {
  double cx, cy, c, s, hx, hy;
};

inline bool footprints_overlap(const Footprint& a, const Footprint& b) {
  const double tx = b.cx - a.cx;
  const double ty = b.cy - a.cy;
  const double axes[4][2] = {{a.c, a.s}, {-a.s, a.c}, {b.c, b.s}, {-b.s, b.c}};
  for (const auto& l : axes) {
    const double ra =
        a.hx * std::abs(a.c * l[0] + a.s * l[1]) + a.hy * std::abs(-a.s * l[0] + a.c * l[1]);
    const double rb =
        b.hx * std::abs(b.c * l[0] + b.s * l[1]) + b.hy * std::abs(-b.s * l[0] + b.c * l[1]);
    if (std::abs(tx * l[0] + ty * l[1]) > ra + rb) return false;
  }
  return true;
}

inline double footprint_distance_to_origin(const Footprint& f) {
  const double qx = -f.c * f.cx - f.s * f.cy;
  const double qy = f.s * f.cx - f.c * f.cy;
  const double dx = std::max(std::abs(qx) - f.hx, 0.0);
  const double dy = std::max(std::abs(qy) - f.hy, 0.0);
  return std::sqrt(dx * dx + dy * dy);
}

/// Footprint covering the object over [0, dt], grown by `margin` (m) on every side.
inline Footprint swept_footprint(const SceneObject& o, double dt, double margin) {
  const double dx = o.velocity.x() * dt;
  const double dy = o.velocity.y() * dt;
  const double travel = std::sqrt(dx * dx + dy * dy);
  const double turn = std::abs(o.yaw_rate * dt) * std::sqrt(o.half_extent.x() * o.half_extent.x() +
                                                            o.half_extent.y() * o.half_extent.y());
  Footprint f;
  f.cx = o.center.x() + 0.5 * dx;
  f.cy = o.center.y() + 0.5 * dy;
  f.c = std::cos(o.yaw);
  f.s = std::sin(o.yaw);
  f.hx = o.half_extent.x() + 0.5 * travel + turn + margin;
  f.hy = o.half_extent.y() + turn + margin;
  return f;
}

inline double wrap_angle(double a) {
  constexpr double kPi = 3.141592653589793;
  while (a > kPi) a -= 2.0 * kPi;
  while (a <= -kPi) a += 2.0 * kPi;
  return a;
}

/// Box pose at one instant, pre-transformed for ray casting from the sensor centre.
struct CastBox {
  double c, s;          ///< cos and sin of the heading
  double ox, oy, oz;    ///< sensor centre in the box frame (m)
  double hx, hy, hz;    ///< half extents (m)
  double az_mid;        ///< azimuth of the footprint centre seen from the sensor (rad)
  double az_lo, az_hi;  ///< azimuth range of the footprint relative to az_mid (rad)
  int id;               ///< object id
};

inline CastBox make_cast_box(const SceneObject& o, double t, double sensor_height, int id) {
  const Eigen::Vector3d ctr = o.center_at(t);
  const double yaw = o.yaw_at(t);
  CastBox b;
  b.c = std::cos(yaw);
  b.s = std::sin(yaw);
  b.ox = -b.c * ctr.x() - b.s * ctr.y();
  b.oy = b.s * ctr.x() - b.c * ctr.y();
  b.oz = sensor_height - ctr.z();
  b.hx = o.half_extent.x();
  b.hy = o.half_extent.y();
  b.hz = o.half_extent.z();
  b.id = id;
  b.az_mid = std::atan2(ctr.y(), ctr.x());
  b.az_lo = 0.0;
  b.az_hi = 0.0;
  for (int k = 0; k < 4; ++k) {
    const double ex = (k & 1) ? b.hx : -b.hx;
    const double ey = (k & 2) ? b.hy : -b.hy;
    const double px = ctr.x() + b.c * ex - b.s * ey;
    const double py = ctr.y() + b.s * ex + b.c * ey;
    const double off = wrap_angle(std::atan2(py, px) - b.az_mid);
    b.az_lo = std::min(b.az_lo, off);
    b.az_hi = std::max(b.az_hi, off);
  }
  b.az_lo -= 1e-9;
  b.az_hi += 1e-9;
  return b;
}

/// Slab test of the ray `t * d` (from the sensor centre) against the box; returns the entry
/// distance if it lies in (0, t_max), else t_max.
inline double slab_hit(const CastBox& b, double dx, double dy, double dz, double t_max) {
  const double o[3] = {b.ox, b.oy, b.oz};
  const double d[3] = {b.c * dx + b.s * dy, -b.s * dx + b.c * dy, dz};
  const double h[3] = {b.hx, b.hy, b.hz};
  double t_near = 0.0;
  double t_far = t_max;
  for (int i = 0; i < 3; ++i) {
    if (std::abs(d[i]) < 1e-15) {
      if (std::abs(o[i]) > h[i]) return t_max;
      continue;
    }
    const double inv = 1.0 / d[i];
    double t0 = (-h[i] - o[i]) * inv;
    double t1 = (h[i] - o[i]) * inv;
    if (t0 > t1) std::swap(t0, t1);
    t_near = std::max(t_near, t0);
    t_far = std::min(t_far, t1);
    if (t_near > t_far) return t_max;
  }
  return (t_near > 0.0 && t_near < t_max) ? t_near : t_max;
}

/// Casts one sweep against `objects` at time t and calls `emit(range, dx, dy, dz, object_id)`
/// for every hit within max_range (object_id -1 = ground), ordered by azimuth step then beam.
/// The range is the exact hit distance along the unit direction (d), noise not applied.
template <class Emit>
void cast_sweep(const SceneOptions& p, const std::vector<SceneObject>& objects, double t,
                Emit&& emit) {
  constexpr double kPi = 3.141592653589793;
  std::vector<CastBox> boxes;
  boxes.reserve(objects.size());
  for (std::size_t i = 0; i < objects.size(); ++i) {
    boxes.push_back(make_cast_box(objects[i], t, p.sensor_height, static_cast<int>(i)));
  }
  const int beams = p.beams;
  std::vector<double> cos_el(static_cast<std::size_t>(beams));
  std::vector<double> sin_el(static_cast<std::size_t>(beams));
  for (int b = 0; b < beams; ++b) {
    const double frac = beams > 1 ? static_cast<double>(b) / static_cast<double>(beams - 1) : 0.0;
    const double el =
        (p.min_elevation_deg + (p.max_elevation_deg - p.min_elevation_deg) * frac) * kPi / 180.0;
    cos_el[static_cast<std::size_t>(b)] = std::cos(el);
    sin_el[static_cast<std::size_t>(b)] = std::sin(el);
  }
  std::vector<const CastBox*> cand;
  cand.reserve(boxes.size());
  const double h = p.sensor_height;
  for (int a = 0; a < p.azimuth_steps; ++a) {
    const double az = 2.0 * kPi * static_cast<double>(a) / static_cast<double>(p.azimuth_steps);
    const double ca = std::cos(az);
    const double sa = std::sin(az);
    cand.clear();
    for (const CastBox& bx : boxes) {
      const double off = wrap_angle(az - bx.az_mid);
      if (off >= bx.az_lo && off <= bx.az_hi) cand.push_back(&bx);
    }
    for (int b = 0; b < beams; ++b) {
      const double ce = cos_el[static_cast<std::size_t>(b)];
      const double dx = ce * ca;
      const double dy = ce * sa;
      const double dz = sin_el[static_cast<std::size_t>(b)];
      double best = p.max_range;
      int hit = -2;
      if (dz < 0.0) {
        const double tg = h / -dz;
        if (tg <= best) {
          best = tg;
          hit = -1;
        }
      }
      for (const CastBox* bx : cand) {
        const double tb = slab_hit(*bx, dx, dy, dz, best);
        if (tb < best) {
          best = tb;
          hit = bx->id;
        }
      }
      if (hit != -2) emit(best, dx, dy, dz, hit);
    }
  }
}

inline void validate(const SceneOptions& p) {
  if (p.beams < 1) throw std::invalid_argument("SceneOptions: beams must be >= 1");
  if (p.azimuth_steps < 1) throw std::invalid_argument("SceneOptions: azimuth_steps must be >= 1");
  if (!(p.max_range > 0.0)) throw std::invalid_argument("SceneOptions: max_range must be > 0");
  if (!(p.sensor_height > 0.0))
    throw std::invalid_argument("SceneOptions: sensor_height must be > 0");
  if (!(p.frame_dt >= 0.0)) throw std::invalid_argument("SceneOptions: frame_dt must be >= 0");
  if (!(p.range_noise >= 0.0))
    throw std::invalid_argument("SceneOptions: range_noise must be >= 0");
  if (p.num_cars < 0 || p.num_trucks < 0 || p.num_static < 0)
    throw std::invalid_argument("SceneOptions: object counts must be >= 0");
  if (!(p.turning_fraction >= 0.0 && p.turning_fraction <= 1.0))
    throw std::invalid_argument("SceneOptions: turning_fraction must be in [0, 1]");
  if (!(p.max_yaw_rate >= 0.0 && std::isfinite(p.max_yaw_rate)))
    throw std::invalid_argument("SceneOptions: max_yaw_rate must be finite and >= 0");
}

/// Places the objects in a road frame rotated by a random angle: moving and parked vehicles in
/// four lanes around the sensor, poles and walls along the kerbs, buildings behind them.
/// An object that cannot be placed without overlap (0.3 m margin, swept over [0, frame_dt],
/// 3 m clear of the sensor) after 200 tries is skipped.
inline std::vector<SceneObject> place_objects(const SceneOptions& p) {
  constexpr double kPi = 3.141592653589793;
  constexpr double kMargin = 0.3;
  constexpr double kClearZone = 3.0;
  constexpr int kTries = 200;
  SplitMix64 rng(p.seed ^ 0x5CE7E0B1EC75ULL);
  const double road_yaw = rng.uniform(-kPi, kPi);
  const double rc = std::cos(road_yaw);
  const double rs = std::sin(road_yaw);
  const double half_len = 0.6 * std::min(p.max_range, 70.0);
  const double lanes[4] = {-5.25, -1.75, 1.75, 5.25};

  std::vector<SceneObject> placed;
  std::vector<Footprint> prints;
  const std::size_t total = static_cast<std::size_t>(p.num_cars) +
                            static_cast<std::size_t>(p.num_trucks) +
                            static_cast<std::size_t>(p.num_static);
  placed.reserve(total);
  prints.reserve(total);

  auto set_pose = [&](SceneObject& o, double u, double w, double local_yaw, double bottom) {
    o.center = Eigen::Vector3d(rc * u - rs * w, rs * u + rc * w, bottom + o.half_extent.z());
    o.yaw = wrap_angle(road_yaw + local_yaw);
  };
  auto try_add = [&](const SceneObject& o) {
    const Footprint f = swept_footprint(o, p.frame_dt, kMargin);
    if (footprint_distance_to_origin(swept_footprint(o, p.frame_dt, 0.0)) < kClearZone) {
      return false;
    }
    for (const Footprint& g : prints) {
      if (footprints_overlap(f, g)) return false;
    }
    placed.push_back(o);
    prints.push_back(f);
    return true;
  };
  auto side = [&]() { return rng.uniform() < 0.5 ? -1.0 : 1.0; };
  auto vehicle = [&](ObjectKind kind, bool parked, double speed_max) {
    const bool truck = kind == ObjectKind::kTruck;
    for (int attempt = 0; attempt < kTries; ++attempt) {
      SceneObject o;
      o.kind = kind;
      const double len = truck ? rng.uniform(8.0, 12.0) : rng.uniform(4.2, 4.8);
      const double wid = truck ? rng.uniform(2.45, 2.6) : rng.uniform(1.8, 2.0);
      const double bottom = truck ? 0.3 : 0.15;
      const double top = truck ? rng.uniform(3.2, 3.8) : rng.uniform(1.45, 1.7);
      o.half_extent = Eigen::Vector3d(0.5 * len, 0.5 * wid, 0.5 * (top - bottom));
      const double u = rng.uniform(-half_len, half_len);
      double w;
      double heading;
      if (parked) {
        const double sd = side();
        w = sd * rng.uniform(8.0, 8.6);
        heading = (rng.uniform() < 0.5 ? 0.0 : kPi) + rng.uniform(-0.05, 0.05);
      } else {
        const std::uint64_t lane = rng.next() % 4;
        w = lanes[lane] + rng.uniform(-0.3, 0.3);
        heading = (w < 0.0 ? 0.0 : kPi) + rng.uniform(-0.1, 0.1);
      }
      set_pose(o, u, w, heading, bottom);
      if (!parked) {
        const double speed = rng.uniform(2.0, speed_max);
        o.velocity = Eigen::Vector2d(speed * std::cos(o.yaw), speed * std::sin(o.yaw));
        if (rng.uniform() < p.turning_fraction)
          o.yaw_rate = rng.uniform(-p.max_yaw_rate, p.max_yaw_rate);
      }
      if (try_add(o)) return;
    }
  };

  for (int i = 0; i < p.num_static; ++i) {
    const int kind = i % 4;
    if (kind == 3) {
      vehicle(ObjectKind::kCar, true, 0.0);
      continue;
    }
    for (int attempt = 0; attempt < kTries; ++attempt) {
      SceneObject o;
      const double u = rng.uniform(-half_len, half_len);
      const double sd = side();
      double w;
      double local_yaw;
      if (kind == 0) {
        o.kind = ObjectKind::kWall;
        o.half_extent = Eigen::Vector3d(0.5 * rng.uniform(8.0, 30.0), 0.5 * rng.uniform(0.25, 0.5),
                                        0.5 * rng.uniform(1.5, 4.0));
        w = sd * rng.uniform(11.0, 13.0);
        local_yaw = rng.uniform(-0.03, 0.03);
      } else if (kind == 1) {
        o.kind = ObjectKind::kPole;
        const double r = rng.uniform(0.1, 0.2);
        o.half_extent = Eigen::Vector3d(r, r, 0.5 * rng.uniform(4.0, 8.0));
        w = sd * rng.uniform(9.5, 10.5);
        local_yaw = rng.uniform(-kPi, kPi);
      } else {
        o.kind = ObjectKind::kBuilding;
        o.half_extent = Eigen::Vector3d(0.5 * rng.uniform(10.0, 30.0), 0.5 * rng.uniform(8.0, 20.0),
                                        0.5 * rng.uniform(4.0, 20.0));
        w = sd * (14.0 + o.half_extent.y() + rng.uniform(0.0, 8.0));
        local_yaw = rng.uniform(-0.1, 0.1);
      }
      set_pose(o, u, w, local_yaw, 0.05);
      if (try_add(o)) break;
    }
  }
  for (int i = 0; i < p.num_trucks; ++i) vehicle(ObjectKind::kTruck, i % 3 == 2, 12.0);
  for (int i = 0; i < p.num_cars; ++i) vehicle(ObjectKind::kCar, i % 4 == 3, 15.0);
  return placed;
}

struct SweepData {
  std::vector<double> xyz;
  std::vector<int> object;
  std::vector<int> ground;
};

inline SweepData render_sweep(const SceneOptions& p, const std::vector<SceneObject>& objects,
                              double t, std::uint64_t noise_stream) {
  SweepData out;
  const std::size_t rays =
      static_cast<std::size_t>(p.beams) * static_cast<std::size_t>(p.azimuth_steps);
  out.xyz.reserve(3 * rays);
  out.object.reserve(rays);
  out.ground.reserve(rays);
  SplitMix64 noise(p.seed ^ noise_stream);
  const double h = p.sensor_height;
  cast_sweep(p, objects, t, [&](double r, double dx, double dy, double dz, int id) {
    if (p.range_noise > 0.0) r += p.range_noise * noise.gaussian();
    if (id < 0 && !p.keep_ground) return;
    if (r <= 0.0 || r > p.max_range) return;
    out.xyz.push_back(r * dx);
    out.xyz.push_back(r * dy);
    out.xyz.push_back(id < 0 && p.range_noise == 0.0 ? 0.0 : h + r * dz);
    out.object.push_back(id);
    out.ground.push_back(id < 0 ? 1 : 0);
  });
  return out;
}

inline void copy_sweep(const SweepData& s, Eigen::MatrixX3d& P, Eigen::VectorXi& object,
                       Eigen::VectorXi& ground) {
  const Eigen::Index n = static_cast<Eigen::Index>(s.object.size());
  P.resize(n, 3);
  object.resize(n);
  ground.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const std::size_t k = static_cast<std::size_t>(i);
    P(i, 0) = s.xyz[3 * k];
    P(i, 1) = s.xyz[3 * k + 1];
    P(i, 2) = s.xyz[3 * k + 2];
    object(i) = s.object[k];
    ground(i) = s.ground[k];
  }
}

/// Non-ground hits of one noise-free sweep, without storing them.
inline Eigen::Index count_object_hits(const SceneOptions& p,
                                      const std::vector<SceneObject>& objects, double t) {
  Eigen::Index n = 0;
  cast_sweep(p, objects, t, [&](double, double, double, double, int id) {
    if (id >= 0) ++n;
  });
  return n;
}

}  // namespace detail

/// Renders two sweeps of the given `objects` (placed by the caller, e.g. boxes turning at known
/// yaw rates) with the sensor and timing of `params` (its object counts are not used; its seed
/// drives the range noise), as make_scene(params) renders the objects it places.
inline ScenePair make_scene(const SceneOptions& params, std::vector<SceneObject> objects) {
  detail::validate(params);
  ScenePair out;
  out.objects = std::move(objects);
  const detail::SweepData s0 = detail::render_sweep(params, out.objects, 0.0, 0xA0A0A0A0ULL);
  const detail::SweepData s1 =
      detail::render_sweep(params, out.objects, params.frame_dt, 0xB1B1B1B1ULL);
  detail::copy_sweep(s0, out.P0, out.object0, out.ground0);
  detail::copy_sweep(s1, out.P1, out.object1, out.ground1);
  const Eigen::Index n0 = out.P0.rows();
  out.flow0.setZero(n0, 3);
  out.dynamic0.setZero(n0);
  for (Eigen::Index i = 0; i < n0; ++i) {
    const int id = out.object0(i);
    if (id < 0) continue;
    const SceneObject& o = out.objects[static_cast<std::size_t>(id)];
    if (!o.is_moving()) continue;
    const Eigen::Vector3d f = o.displacement(out.P0.row(i).transpose(), params.frame_dt);
    out.flow0.row(i) = f.transpose();
    out.dynamic0(i) = f.squaredNorm() > 0.0 ? 1 : 0;
  }
  return out;
}

/// Renders two sweeps of a deterministic synthetic scene.
/// Sweep 0 sees every object at its time-0 pose, sweep 1 at time `frame_dt`. The sensor centre is
/// at (0, 0, sensor_height), the ground plane is z = 0; a ray keeps its nearest hit (ground or
/// box) within max_range, else it yields no point. Ground points have z = 0 exactly when
/// range_noise is 0. With `keep_ground == false` every point has z >= 0.05 when range_noise is 0
/// (boxes stand 0.05-0.3 m above the ground). `flow0` of a box point is the box's rigid motion
/// over frame_dt (SceneObject::displacement). Throws std::invalid_argument on invalid params.
inline ScenePair make_scene(const SceneOptions& params) {
  detail::validate(params);
  return make_scene(params, detail::place_objects(params));
}

/// Convenience: choose azimuth_steps so that each sweep has about `n` non-ground points.
/// Starts from the default SceneOptions (with `seed`) at 1800 azimuth steps, scales azimuth_steps
/// by the ratio of `n` to the mean non-ground count of the two sweeps, and refines up to twice
/// until the mean is within 3% of `n`. Returns the scene of the last azimuth_steps tried (ground
/// removed, no noise). Requires n > 0.
inline ScenePair make_scene_with_points(Eigen::Index n, std::uint64_t seed = 1) {
  if (n <= 0) throw std::invalid_argument("make_scene_with_points: n must be > 0");
  SceneOptions params;
  params.seed = seed;
  const std::vector<SceneObject> objects = detail::place_objects(params);
  const double base =
      0.5 * static_cast<double>(detail::count_object_hits(params, objects, 0.0) +
                                detail::count_object_hits(params, objects, params.frame_dt));
  if (base <= 0.0) return make_scene(params);
  const double target = static_cast<double>(n);
  const auto steps_for = [](double steps, double ratio) {
    return static_cast<int>(std::min(std::max(std::round(steps * ratio), 8.0), 1.0e7));
  };
  params.azimuth_steps = steps_for(static_cast<double>(params.azimuth_steps), target / base);
  ScenePair scene = make_scene(params);
  for (int refine = 0; refine < 2; ++refine) {
    const double mean = 0.5 * static_cast<double>(scene.P0.rows() + scene.P1.rows());
    if (mean > 0.0 && std::abs(mean - target) <= 0.03 * target) break;
    if (mean <= 0.0) break;
    params.azimuth_steps = steps_for(static_cast<double>(params.azimuth_steps), target / mean);
    scene = make_scene(params);
  }
  return scene;
}

}  // namespace rvloss
