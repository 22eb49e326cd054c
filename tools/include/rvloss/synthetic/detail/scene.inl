#pragma once
/// \file synthetic/detail/scene.inl
/// The machinery of synthetic/scene.hpp: object placement, the sensor's drive, ray casting and
/// ground truth.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <utility>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/synthetic/scene_schema.hpp"

namespace rvloss {
namespace detail {

constexpr double kScenePi = 3.141592653589793;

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

inline double footprint_distance_to(const Footprint& f, double x, double y) {
  const double qx = f.c * (x - f.cx) + f.s * (y - f.cy);
  const double qy = -f.s * (x - f.cx) + f.c * (y - f.cy);
  const double dx = std::max(std::abs(qx) - f.hx, 0.0);
  const double dy = std::max(std::abs(qy) - f.hy, 0.0);
  return std::sqrt(dx * dx + dy * dy);
}

/// Footprint covering the object over [0, duration], grown by `margin` (m) on every side. A box
/// on an arc is bounded from 17 poses along it, grown by what it can move between two of them.
inline Footprint swept_footprint(const SceneObject& o, double duration, double margin) {
  Footprint f;
  f.c = std::cos(o.yaw);
  f.s = std::sin(o.yaw);
  if (!o.arc || o.yaw_rate == 0.0) {
    const double dx = o.velocity.x() * duration;
    const double dy = o.velocity.y() * duration;
    const double travel = std::sqrt(dx * dx + dy * dy);
    const double turn =
        std::abs(o.yaw_rate * duration) *
        std::sqrt(o.half_extent.x() * o.half_extent.x() + o.half_extent.y() * o.half_extent.y());
    f.cx = o.center.x() + 0.5 * dx;
    f.cy = o.center.y() + 0.5 * dy;
    f.hx = o.half_extent.x() + 0.5 * travel + turn + margin;
    f.hy = o.half_extent.y() + turn + margin;
    return f;
  }
  constexpr int kSamples = 16;
  double lo[2] = {std::numeric_limits<double>::infinity(), std::numeric_limits<double>::infinity()};
  double hi[2] = {-lo[0], -lo[1]};
  for (int k = 0; k <= kSamples; ++k) {
    const double t = duration * static_cast<double>(k) / kSamples;
    const Eigen::Vector3d ctr = o.center_at(t);
    const double cy = std::cos(o.yaw_at(t));
    const double sy = std::sin(o.yaw_at(t));
    for (int corner = 0; corner < 4; ++corner) {
      const double ex = (corner & 1) ? o.half_extent.x() : -o.half_extent.x();
      const double ey = (corner & 2) ? o.half_extent.y() : -o.half_extent.y();
      const double x = ctr.x() + cy * ex - sy * ey - o.center.x();
      const double y = ctr.y() + sy * ex + cy * ey - o.center.y();
      const double u = f.c * x + f.s * y;
      const double v = -f.s * x + f.c * y;
      lo[0] = std::min(lo[0], u);
      hi[0] = std::max(hi[0], u);
      lo[1] = std::min(lo[1], v);
      hi[1] = std::max(hi[1], v);
    }
  }
  const double step = duration / kSamples;
  const double slack =
      o.velocity.norm() * step +
      std::abs(o.yaw_rate) * step * std::hypot(o.half_extent.x(), o.half_extent.y());
  const double mu = 0.5 * (lo[0] + hi[0]);
  const double mv = 0.5 * (lo[1] + hi[1]);
  f.cx = o.center.x() + f.c * mu - f.s * mv;
  f.cy = o.center.y() + f.s * mu + f.c * mv;
  f.hx = 0.5 * (hi[0] - lo[0]) + slack + margin;
  f.hy = 0.5 * (hi[1] - lo[1]) + slack + margin;
  return f;
}

inline double wrap_angle(double a) {
  while (a > kScenePi) a -= 2.0 * kScenePi;
  while (a <= -kScenePi) a += 2.0 * kScenePi;
  return a;
}

/// The sensor at time t in the world (the first sweep's sensor frame): x, y (m), heading (rad).
struct EgoPose {
  double x = 0, y = 0, yaw = 0;
};

inline bool ego_static(const SceneOptions& p) {
  return p.ego_speed == 0.0 && p.ego_yaw_rate == 0.0;
}

inline EgoPose ego_at(const SceneOptions& p, double t) {
  EgoPose e;
  const double v = p.ego_speed;
  const double w = p.ego_yaw_rate;
  e.yaw = w * t;
  if (w == 0.0) {
    e.x = v * t;
  } else {
    e.x = v / w * std::sin(e.yaw);
    e.y = v / w * (1.0 - std::cos(e.yaw));
  }
  return e;
}

/// A box centre and heading in the frame of the sensor at `e`.
inline std::pair<Eigen::Vector3d, double> to_sensor(const EgoPose& e, const Eigen::Vector3d& c,
                                                    double yaw) {
  const double ce = std::cos(e.yaw);
  const double se = std::sin(e.yaw);
  const double dx = c.x() - e.x;
  const double dy = c.y() - e.y;
  return {Eigen::Vector3d(ce * dx + se * dy, -se * dx + ce * dy, c.z()), yaw - e.yaw};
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

/// The box of half size `half` centred at `ctr` with heading `yaw`, in the sensor frame.
inline CastBox make_cast_box(const Eigen::Vector3d& ctr, double yaw, const Eigen::Vector3d& half,
                             double sensor_height, int id) {
  CastBox b;
  b.c = std::cos(yaw);
  b.s = std::sin(yaw);
  b.ox = -b.c * ctr.x() - b.s * ctr.y();
  b.oy = b.s * ctr.x() - b.c * ctr.y();
  b.oz = sensor_height - ctr.z();
  b.hx = half.x();
  b.hy = half.y();
  b.hz = half.z();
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

/// Every object's box at time t in the frame of the sensor at that time: centre and heading.
inline std::vector<std::pair<Eigen::Vector3d, double>> boxes_at(
    const SceneOptions& p, const std::vector<SceneObject>& objects, double t) {
  std::vector<std::pair<Eigen::Vector3d, double>> out;
  out.reserve(objects.size());
  const bool still = ego_static(p);
  const EgoPose e = ego_at(p, t);
  for (const SceneObject& o : objects) {
    if (still)
      out.emplace_back(o.center_at(t), o.yaw_at(t));
    else
      out.push_back(to_sensor(e, o.center_at(t), o.yaw_at(t)));
  }
  return out;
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

/// Casts one sweep against the objects with their boxes at `poses` (boxes_at() of the sweep's
/// time) and calls `emit(range, dx, dy, dz, object_id)` for every hit within max_range
/// (object_id -1 = ground), ordered by azimuth step then beam. The range is the exact hit
/// distance along the unit direction (d), noise not applied.
template <class Emit>
void cast_sweep(const SceneOptions& p, const std::vector<SceneObject>& objects,
                const std::vector<std::pair<Eigen::Vector3d, double>>& poses, Emit&& emit) {
  std::vector<CastBox> boxes;
  boxes.reserve(objects.size());
  for (std::size_t i = 0; i < objects.size(); ++i) {
    boxes.push_back(make_cast_box(poses[i].first, poses[i].second, objects[i].half_extent,
                                  p.sensor_height, static_cast<int>(i)));
  }
  const int beams = p.beams;
  std::vector<double> cos_el(static_cast<std::size_t>(beams));
  std::vector<double> sin_el(static_cast<std::size_t>(beams));
  for (int b = 0; b < beams; ++b) {
    const double frac = beams > 1 ? static_cast<double>(b) / static_cast<double>(beams - 1) : 0.0;
    const double el = (p.min_elevation_deg + (p.max_elevation_deg - p.min_elevation_deg) * frac) *
                      kScenePi / 180.0;
    cos_el[static_cast<std::size_t>(b)] = std::cos(el);
    sin_el[static_cast<std::size_t>(b)] = std::sin(el);
  }
  std::vector<const CastBox*> cand;
  cand.reserve(boxes.size());
  const double h = p.sensor_height;
  for (int a = 0; a < p.azimuth_steps; ++a) {
    const double az =
        2.0 * kScenePi * static_cast<double>(a) / static_cast<double>(p.azimuth_steps);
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

/// Most rays of one sweep (beams x azimuth_steps).
constexpr double kMaxSceneRays = 2147483647.0;

inline void validate(const SceneOptions& p) {
  check_fields(p);
  require(static_cast<double>(p.beams) * static_cast<double>(p.azimuth_steps) <= kMaxSceneRays,
          "azimuth_steps", "beams x azimuth_steps must be at most 2^31 - 1 rays, got ", p.beams,
          " x ", p.azimuth_steps);
}

/// Places the objects in a road frame: moving and parked vehicles in four lanes, pedestrians on
/// the pavements, poles and walls along the kerbs, buildings behind them. A static sensor sits
/// on the road at a random angle, a driving one starts on its centre line heading along it. An
/// object that cannot be placed after 200 tries (0.3 m margin, swept over [0, duration], 3 m
/// clear of the sensor at every sweep) is skipped.
inline std::vector<SceneObject> place_objects(const SceneOptions& p, double duration, int frames) {
  constexpr double kMargin = 0.3;
  constexpr double kClearZone = 3.0;
  constexpr int kTries = 200;
  SplitMix64 rng(p.seed ^ 0x5CE7E0B1EC75ULL);
  const bool still = ego_static(p);
  const double drawn_yaw = rng.uniform(-kScenePi, kScenePi);
  const double road_yaw = still ? drawn_yaw : 0.0;
  const double rc = std::cos(road_yaw);
  const double rs = std::sin(road_yaw);
  const double half_len = 0.6 * std::min(p.max_range, 70.0);
  const double lanes[4] = {-5.25, -1.75, 1.75, 5.25};
  std::vector<EgoPose> sensor;
  if (!still)
    for (int k = 0; k < frames; ++k) sensor.push_back(ego_at(p, k * p.frame_dt));

  std::vector<SceneObject> placed;
  std::vector<Footprint> prints;
  const std::size_t total =
      static_cast<std::size_t>(p.num_cars) + static_cast<std::size_t>(p.num_trucks) +
      static_cast<std::size_t>(p.num_static) + static_cast<std::size_t>(p.num_pedestrians);
  placed.reserve(total);
  prints.reserve(total);

  auto set_pose = [&](SceneObject& o, double u, double w, double local_yaw, double bottom) {
    o.center = Eigen::Vector3d(rc * u - rs * w, rs * u + rc * w, bottom + o.half_extent.z());
    o.yaw = wrap_angle(road_yaw + local_yaw);
  };
  auto too_close = [&](const SceneObject& o) {
    const Footprint f = swept_footprint(o, duration, 0.0);
    if (still) return footprint_distance_to_origin(f) < kClearZone;
    for (const EgoPose& e : sensor)
      if (footprint_distance_to(f, e.x, e.y) < kClearZone) return true;
    return false;
  };
  auto try_add = [&](const SceneObject& o) {
    const Footprint f = swept_footprint(o, duration, kMargin);
    if (too_close(o)) return false;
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
        heading = (rng.uniform() < 0.5 ? 0.0 : kScenePi) + rng.uniform(-0.05, 0.05);
      } else {
        const std::uint64_t lane = rng.next() % 4;
        w = lanes[lane] + rng.uniform(-0.3, 0.3);
        heading = (w < 0.0 ? 0.0 : kScenePi) + rng.uniform(-0.1, 0.1);
      }
      set_pose(o, u, w, heading, bottom);
      if (!parked) {
        const double speed = rng.uniform(2.0, speed_max);
        o.velocity = Eigen::Vector2d(speed * std::cos(o.yaw), speed * std::sin(o.yaw));
        if (rng.uniform() < p.turning_fraction) {
          o.yaw_rate = rng.uniform(-p.max_yaw_rate, p.max_yaw_rate);
          o.arc = p.arcs;
        }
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
        local_yaw = rng.uniform(-kScenePi, kScenePi);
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
  for (int i = 0; i < p.num_pedestrians; ++i) {
    for (int attempt = 0; attempt < kTries; ++attempt) {
      SceneObject o;
      o.kind = ObjectKind::kPedestrian;
      const double r = 0.5 * rng.uniform(0.5, 0.7);
      o.half_extent = Eigen::Vector3d(r, r, 0.5 * rng.uniform(1.5, 1.9));
      const double u = rng.uniform(-half_len, half_len);
      const double w = side() * rng.uniform(6.9, 7.6);
      const double heading = (rng.uniform() < 0.5 ? 0.0 : kScenePi) + rng.uniform(-0.3, 0.3);
      set_pose(o, u, w, heading, 0.05);
      const double speed = rng.uniform(1.0, 1.8);
      o.velocity = Eigen::Vector2d(speed * std::cos(o.yaw), speed * std::sin(o.yaw));
      if (try_add(o)) break;
    }
  }
  return placed;
}

/// The noise stream of sweep k (sweeps 0 and 1: 0xA0A0A0A0, 0xB1B1B1B1).
inline std::uint64_t noise_stream(int k) {
  return 0xA0A0A0A0ULL + static_cast<std::uint64_t>(k) * 0x11111111ULL;
}

/// Sweep k of the objects: points, object ids and ground flags.
inline void render_sweep(const SceneOptions& p, const std::vector<SceneObject>& objects, int k,
                         SceneFrame& out) {
  const double t = k * p.frame_dt;
  const std::size_t rays =
      static_cast<std::size_t>(p.beams) * static_cast<std::size_t>(p.azimuth_steps);
  const std::size_t expected = std::min<std::size_t>(rays, std::size_t{1} << 22);
  std::vector<double> xyz;
  std::vector<int> object, ground;
  xyz.reserve(3 * expected);
  object.reserve(expected);
  ground.reserve(expected);
  SplitMix64 noise(p.seed ^ noise_stream(k));
  const double h = p.sensor_height;
  const auto poses = boxes_at(p, objects, t);
  cast_sweep(p, objects, poses, [&](double r, double dx, double dy, double dz, int id) {
    if (p.range_noise > 0.0) r += p.range_noise * noise.gaussian();
    if (id < 0 && !p.keep_ground) return;
    if (r <= 0.0 || r > p.max_range) return;
    xyz.push_back(r * dx);
    xyz.push_back(r * dy);
    xyz.push_back(id < 0 && p.range_noise == 0.0 ? 0.0 : h + r * dz);
    object.push_back(id);
    ground.push_back(id < 0 ? 1 : 0);
  });
  const Eigen::Index n = static_cast<Eigen::Index>(object.size());
  out.time = t;
  out.points.resize(n, 3);
  out.object.resize(n);
  out.ground.resize(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const std::size_t j = static_cast<std::size_t>(i);
    out.points(i, 0) = xyz[3 * j];
    out.points(i, 1) = xyz[3 * j + 1];
    out.points(i, 2) = xyz[3 * j + 2];
    out.object(i) = object[j];
    out.ground(i) = ground[j];
  }
  out.boxes.resize(static_cast<Eigen::Index>(objects.size()), 4);
  for (std::size_t i = 0; i < poses.size(); ++i) {
    const auto r = static_cast<Eigen::Index>(i);
    out.boxes.row(r) << poses[i].first.x(), poses[i].first.y(), poses[i].first.z(), poses[i].second;
  }
  const EgoPose e = ego_at(p, t);
  const double yaw = p.map_yaw + e.yaw;
  const double cm = std::cos(p.map_yaw);
  const double sm = std::sin(p.map_yaw);
  out.pose.setIdentity();
  out.pose(0, 0) = std::cos(yaw);
  out.pose(0, 1) = -std::sin(yaw);
  out.pose(1, 0) = std::sin(yaw);
  out.pose(1, 1) = std::cos(yaw);
  out.pose(0, 3) = p.map_x + cm * e.x - sm * e.y;
  out.pose(1, 3) = p.map_y + sm * e.x + cm * e.y;
}

/// Flow of sweep k's points into sweep k + 1's sensor frame; `moved` (optional, #P) is 1 where
/// the point moves in the world.
inline void ground_truth(const SceneOptions& p, const std::vector<SceneObject>& objects, int k,
                         SceneFrame& f, Eigen::VectorXi* moved) {
  const Eigen::Index n = f.points.rows();
  const double t0 = k * p.frame_dt;
  const double t1 = (k + 1) * p.frame_dt;
  const bool still = ego_static(p);
  const EgoPose e0 = ego_at(p, t0);
  const EgoPose e1 = ego_at(p, t1);
  const double c0 = std::cos(e0.yaw), s0 = std::sin(e0.yaw);
  const double c1 = std::cos(e1.yaw), s1 = std::sin(e1.yaw);
  f.flow.setZero(n, 3);
  if (moved) moved->setZero(n);
  for (Eigen::Index i = 0; i < n; ++i) {
    const int id = f.object(i);
    const SceneObject* o = id >= 0 && objects[static_cast<std::size_t>(id)].is_moving()
                               ? &objects[static_cast<std::size_t>(id)]
                               : nullptr;
    const Eigen::Vector3d ps = f.points.row(i).transpose();
    if (still) {
      if (!o) continue;
      const Eigen::Vector3d d = o->displacement(ps, t0, t1);
      f.flow.row(i) = d.transpose();
      if (moved) (*moved)(i) = d.squaredNorm() > 0.0 ? 1 : 0;
      continue;
    }
    Eigen::Vector3d pw(e0.x + c0 * ps.x() - s0 * ps.y(), e0.y + s0 * ps.x() + c0 * ps.y(), ps.z());
    if (o) {
      const Eigen::Vector3d d = o->displacement(pw, t0, t1);
      pw += d;
      if (moved) (*moved)(i) = d.squaredNorm() > 0.0 ? 1 : 0;
    }
    const double dx = pw.x() - e1.x;
    const double dy = pw.y() - e1.y;
    f.flow.row(i) << (c1 * dx + s1 * dy) - ps.x(), (-s1 * dx + c1 * dy) - ps.y(), 0.0;
  }
}

/// Non-ground hits of one noise-free sweep, without storing them.
inline Eigen::Index count_object_hits(const SceneOptions& p,
                                      const std::vector<SceneObject>& objects, double t) {
  Eigen::Index n = 0;
  cast_sweep(p, objects, boxes_at(p, objects, t), [&](double, double, double, double, int id) {
    if (id >= 0) ++n;
  });
  return n;
}

inline void check_frames(int frames) {
  require(frames >= 1, "frames", "must be >= 1, got ", frames);
  require(frames <= 100000, "frames", "must be at most 100000, got ", frames);
}

}  // namespace detail

inline SceneSequence make_sequence(const SceneOptions& options, int frames) {
  detail::validate(options);
  detail::check_frames(frames);
  SceneSequence out;
  out.objects = detail::place_objects(options, (frames - 1) * options.frame_dt, frames);
  out.frames.resize(static_cast<std::size_t>(frames));
  for (int k = 0; k < frames; ++k) {
    SceneFrame& f = out.frames[static_cast<std::size_t>(k)];
    detail::render_sweep(options, out.objects, k, f);
    if (k + 1 < frames) detail::ground_truth(options, out.objects, k, f, nullptr);
  }
  return out;
}

inline ScenePair make_scene(const SceneOptions& params, std::vector<SceneObject> objects) {
  detail::validate(params);
  ScenePair out;
  out.objects = std::move(objects);
  SceneFrame f0, f1;
  detail::render_sweep(params, out.objects, 0, f0);
  detail::render_sweep(params, out.objects, 1, f1);
  detail::ground_truth(params, out.objects, 0, f0, &out.dynamic0);
  out.P0 = std::move(f0.points);
  out.P1 = std::move(f1.points);
  out.flow0 = std::move(f0.flow);
  out.object0 = std::move(f0.object);
  out.object1 = std::move(f1.object);
  out.ground0 = std::move(f0.ground);
  out.ground1 = std::move(f1.ground);
  return out;
}

inline ScenePair make_scene(const SceneOptions& params) {
  detail::validate(params);
  return make_scene(params, detail::place_objects(params, params.frame_dt, 2));
}

inline ScenePair make_scene_with_points(Eigen::Index n, std::uint64_t seed) {
  detail::require(n > 0, "n", "must be > 0, got ", n);
  SceneOptions params;
  params.seed = seed;
  const std::vector<SceneObject> objects = detail::place_objects(params, params.frame_dt, 2);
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
