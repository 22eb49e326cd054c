#include <doctest/doctest.h>

#include <rvloss/synthetic/scene.hpp>

#include <cmath>
#include <cstddef>
#include <vector>

namespace {

using rvloss::make_scene;
using rvloss::make_scene_with_points;
using rvloss::ObjectKind;
using rvloss::SceneObject;
using rvloss::SceneOptions;
using rvloss::ScenePair;

/// Signed distance of p (m) to the surface of `o` at time t: 0 on the surface, < 0 inside.
double box_surface_distance(const SceneObject& o, double t, const Eigen::Vector3d& p) {
  const Eigen::Vector3d c = o.center_at(t);
  const double yaw = o.yaw_at(t);
  const double cy = std::cos(yaw);
  const double sy = std::sin(yaw);
  const double qx = cy * (p.x() - c.x()) + sy * (p.y() - c.y());
  const double qy = -sy * (p.x() - c.x()) + cy * (p.y() - c.y());
  const double qz = p.z() - c.z();
  const Eigen::Vector3d e(std::abs(qx) - o.half_extent.x(), std::abs(qy) - o.half_extent.y(),
                          std::abs(qz) - o.half_extent.z());
  const Eigen::Vector3d outside = e.cwiseMax(0.0);
  return outside.norm() + std::min(e.maxCoeff(), 0.0);
}

/// Corners of the footprint of `o` at time t, counter-clockwise.
std::vector<Eigen::Vector2d> corners(const SceneObject& o, double t) {
  const Eigen::Vector3d c = o.center_at(t);
  const double yaw = o.yaw_at(t);
  const Eigen::Vector2d ax(std::cos(yaw), std::sin(yaw));
  const Eigen::Vector2d ay(-ax.y(), ax.x());
  const double hx = o.half_extent.x();
  const double hy = o.half_extent.y();
  const Eigen::Vector2d m(c.x(), c.y());
  return {m - hx * ax - hy * ay, m + hx * ax - hy * ay, m + hx * ax + hy * ay,
          m - hx * ax + hy * ay};
}

/// Separating-axis test between two convex polygons given by their corners.
bool polygons_intersect(const std::vector<Eigen::Vector2d>& a,
                        const std::vector<Eigen::Vector2d>& b) {
  for (const auto* poly : {&a, &b}) {
    for (std::size_t i = 0; i < poly->size(); ++i) {
      const Eigen::Vector2d edge = (*poly)[(i + 1) % poly->size()] - (*poly)[i];
      const Eigen::Vector2d axis(-edge.y(), edge.x());
      double amin = 1e300, amax = -1e300, bmin = 1e300, bmax = -1e300;
      for (const auto& v : a) {
        amin = std::min(amin, axis.dot(v));
        amax = std::max(amax, axis.dot(v));
      }
      for (const auto& v : b) {
        bmin = std::min(bmin, axis.dot(v));
        bmax = std::max(bmax, axis.dot(v));
      }
      if (amax < bmin || bmax < amin) return false;
    }
  }
  return true;
}

double distance_origin_to_polygon(const std::vector<Eigen::Vector2d>& poly) {
  double best = 1e300;
  for (std::size_t i = 0; i < poly.size(); ++i) {
    const Eigen::Vector2d a = poly[i];
    const Eigen::Vector2d b = poly[(i + 1) % poly.size()];
    const Eigen::Vector2d ab = b - a;
    const double t = std::min(std::max(-a.dot(ab) / ab.squaredNorm(), 0.0), 1.0);
    best = std::min(best, (a + t * ab).norm());
  }
  return best;
}

void check_shapes(const ScenePair& s) {
  const Eigen::Index n0 = s.P0.rows();
  const Eigen::Index n1 = s.P1.rows();
  CHECK(s.flow0.rows() == n0);
  CHECK(s.object0.size() == n0);
  CHECK(s.ground0.size() == n0);
  CHECK(s.dynamic0.size() == n0);
  CHECK(s.object1.size() == n1);
  CHECK(s.ground1.size() == n1);
  const int num_objects = static_cast<int>(s.objects.size());
  if (n0 > 0) {
    CHECK(s.object0.maxCoeff() < num_objects);
    CHECK(s.object0.minCoeff() >= -1);
  }
  if (n1 > 0) {
    CHECK(s.object1.maxCoeff() < num_objects);
    CHECK(s.object1.minCoeff() >= -1);
  }
}

bool identical(const ScenePair& a, const ScenePair& b) {
  return a.P0.rows() == b.P0.rows() && a.P1.rows() == b.P1.rows() && a.P0 == b.P0 && a.P1 == b.P1 &&
         a.flow0 == b.flow0 && a.object0 == b.object0 && a.object1 == b.object1 &&
         a.ground0 == b.ground0 && a.ground1 == b.ground1 && a.dynamic0 == b.dynamic0 &&
         a.objects.size() == b.objects.size();
}

}  // namespace

TEST_CASE("synthetic scene: PRNG is deterministic and roughly uniform / normal") {
  rvloss::SplitMix64 a(42), b(42), c(43);
  bool differs = false;
  for (int i = 0; i < 100; ++i) {
    const std::uint64_t x = a.next();
    CHECK(x == b.next());
    differs = differs || x != c.next();
  }
  CHECK(differs);
  CHECK(rvloss::SplitMix64(0).next() == 0xE220A8397B1DCDAFULL);
  rvloss::SplitMix64 r(7);
  double sum = 0.0, sum_sq = 0.0, gsum = 0.0, gsum_sq = 0.0;
  const int n = 200000;
  int out_of_range = 0;
  for (int i = 0; i < n; ++i) {
    const double u = r.uniform();
    if (u < 0.0 || u >= 1.0) ++out_of_range;
    sum += u;
    sum_sq += u * u;
    const double g = r.gaussian();
    gsum += g;
    gsum_sq += g * g;
  }
  CHECK(out_of_range == 0);
  CHECK(sum / n == doctest::Approx(0.5).epsilon(0.01));
  CHECK(sum_sq / n - (sum / n) * (sum / n) == doctest::Approx(1.0 / 12.0).epsilon(0.02));
  CHECK(std::abs(gsum / n) < 0.01);
  CHECK(gsum_sq / n == doctest::Approx(1.0).epsilon(0.02));
}

TEST_CASE("synthetic scene: same seed gives identical output, different seed differs") {
  SceneOptions p;
  p.azimuth_steps = 600;
  const ScenePair a = make_scene(p);
  const ScenePair b = make_scene(p);
  check_shapes(a);
  CHECK(a.P0.rows() > 1000);
  CHECK(a.P1.rows() > 1000);
  CHECK(identical(a, b));
  p.seed = 2;
  const ScenePair c = make_scene(p);
  check_shapes(c);
  CHECK_FALSE(identical(a, c));

  SceneOptions noisy;
  noisy.azimuth_steps = 600;
  noisy.range_noise = 0.02;
  const ScenePair n1 = make_scene(noisy);
  const ScenePair n2 = make_scene(noisy);
  CHECK(identical(n1, n2));
  CHECK_FALSE(identical(n1, a));
}

TEST_CASE("synthetic scene: every point lies within max_range of the sensor") {
  for (const double noise : {0.0, 0.05, 0.5}) {
    for (const bool keep_ground : {false, true}) {
      SceneOptions p;
      p.azimuth_steps = 500;
      p.max_range = 20.0;
      p.range_noise = noise;
      p.keep_ground = keep_ground;
      const ScenePair s = make_scene(p);
      check_shapes(s);
      REQUIRE(s.P0.rows() > 0);
      REQUIRE(s.P1.rows() > 0);
      const Eigen::RowVector3d sensor(0.0, 0.0, p.sensor_height);
      const double r0 = (s.P0.rowwise() - sensor).rowwise().norm().maxCoeff();
      const double r1 = (s.P1.rowwise() - sensor).rowwise().norm().maxCoeff();
      CHECK(r0 <= p.max_range + 1e-9);
      CHECK(r1 <= p.max_range + 1e-9);
    }
  }
}

TEST_CASE("synthetic scene: ground removed when keep_ground is false") {
  SceneOptions p;
  p.azimuth_steps = 900;
  const ScenePair s = make_scene(p);
  check_shapes(s);
  REQUIRE(s.P0.rows() > 0);
  CHECK(s.P0.col(2).minCoeff() > 0.01);
  CHECK(s.P1.col(2).minCoeff() > 0.01);
  CHECK(s.ground0.cwiseAbs().sum() == 0);
  CHECK(s.ground1.cwiseAbs().sum() == 0);
  CHECK(s.object0.minCoeff() >= 0);
  CHECK(s.object1.minCoeff() >= 0);
}

TEST_CASE("synthetic scene: ground flags when keep_ground is true") {
  SceneOptions p;
  p.azimuth_steps = 900;
  const ScenePair without = make_scene(p);
  p.keep_ground = true;
  const ScenePair with = make_scene(p);
  check_shapes(with);
  CHECK(with.ground0.sum() > 0);
  CHECK(with.ground1.sum() > 0);
  for (int sweep = 0; sweep < 2; ++sweep) {
    const Eigen::MatrixX3d& P = sweep == 0 ? with.P0 : with.P1;
    const Eigen::VectorXi& g = sweep == 0 ? with.ground0 : with.ground1;
    const Eigen::VectorXi& o = sweep == 0 ? with.object0 : with.object1;
    const Eigen::MatrixX3d& Pn = sweep == 0 ? without.P0 : without.P1;
    const Eigen::VectorXi& on = sweep == 0 ? without.object0 : without.object1;
    Eigen::Index k = 0;
    int bad = 0;
    for (Eigen::Index i = 0; i < P.rows(); ++i) {
      if (g(i) != 0 && g(i) != 1) ++bad;
      if (g(i) == 1) {
        if (o(i) != -1 || P(i, 2) != 0.0) ++bad;
        if (sweep == 0 && with.flow0.row(i).squaredNorm() != 0.0) ++bad;
        continue;
      }
      if (o(i) < 0 || P(i, 2) <= 0.01) ++bad;
      if (k >= Pn.rows() || P.row(i) != Pn.row(k) || o(i) != on(k)) ++bad;
      ++k;
    }
    CHECK(bad == 0);
    CHECK(k == Pn.rows());
  }
}

TEST_CASE("synthetic scene: objects do not overlap and keep clear of the sensor") {
  for (std::uint64_t seed = 1; seed <= 5; ++seed) {
    SceneOptions p;
    p.seed = seed;
    p.num_cars = 20;
    p.num_static = 20;
    const std::vector<SceneObject> objects = rvloss::detail::place_objects(p, p.frame_dt, 2);
    CHECK(objects.size() >= 30);
    int near_sensor = 0, overlaps = 0, sunk = 0;
    for (std::size_t i = 0; i < objects.size(); ++i) {
      for (const double t : {0.0, p.frame_dt}) {
        if (distance_origin_to_polygon(corners(objects[i], t)) < 3.0) ++near_sensor;
        for (std::size_t j = i + 1; j < objects.size(); ++j) {
          for (const double u : {0.0, p.frame_dt}) {
            if (polygons_intersect(corners(objects[i], t), corners(objects[j], u))) ++overlaps;
          }
        }
      }
      if (objects[i].center.z() - objects[i].half_extent.z() < 0.05 - 1e-12) ++sunk;
    }
    CHECK(near_sensor == 0);
    CHECK(overlaps == 0);
    CHECK(sunk == 0);
  }
}

TEST_CASE("synthetic scene: object kinds, sizes and speeds") {
  SceneOptions p;
  const ScenePair s = make_scene(p);
  int cars = 0, trucks = 0, parked = 0, moving = 0;
  for (const SceneObject& o : s.objects) {
    const double speed = o.velocity.norm();
    if (o.kind == ObjectKind::kCar) {
      ++cars;
      CHECK(2 * o.half_extent.x() == doctest::Approx(4.5).epsilon(0.1));
      CHECK(2 * o.half_extent.y() == doctest::Approx(1.9).epsilon(0.1));
    }
    if (o.kind == ObjectKind::kTruck) {
      ++trucks;
      CHECK(2 * o.half_extent.x() == doctest::Approx(10.0).epsilon(0.25));
    }
    if (o.kind == ObjectKind::kCar || o.kind == ObjectKind::kTruck) {
      if (speed == 0.0) {
        ++parked;
        CHECK(o.yaw_rate == 0.0);
      } else {
        ++moving;
        CHECK(speed >= 2.0);
        CHECK(speed <= 15.0);
        const Eigen::Vector2d heading(std::cos(o.yaw), std::sin(o.yaw));
        CHECK(o.velocity.dot(heading) == doctest::Approx(speed).epsilon(1e-12));
      }
    } else {
      CHECK_FALSE(o.is_moving());
    }
  }
  CHECK(cars >= p.num_cars);
  CHECK(trucks == p.num_trucks);
  CHECK(parked >= 2);
  CHECK(moving >= 5);
}

TEST_CASE("synthetic scene: static points have zero flow, translating ones move by v * dt") {
  SceneOptions p;
  p.azimuth_steps = 900;
  p.frame_dt = 0.1;
  int static_pts = 0, translating_pts = 0, bad = 0;
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    p.seed = seed;
    const ScenePair s = make_scene(p);
    for (Eigen::Index i = 0; i < s.P0.rows(); ++i) {
      const SceneObject& o = s.objects[static_cast<std::size_t>(s.object0(i))];
      const Eigen::Vector3d f = s.flow0.row(i).transpose();
      if (!o.is_moving()) {
        ++static_pts;
        if (f.squaredNorm() != 0.0) ++bad;
      } else if (o.yaw_rate == 0.0) {
        ++translating_pts;
        const Eigen::Vector3d expected(o.velocity.x() * p.frame_dt, o.velocity.y() * p.frame_dt,
                                       0.0);
        if ((f - expected).norm() > 1e-12) ++bad;
        if (std::abs(f.norm() - o.velocity.norm() * p.frame_dt) > 1e-12) ++bad;
      }
    }
  }
  CHECK(static_pts > 1000);
  CHECK(translating_pts > 100);
  CHECK(bad == 0);
}

TEST_CASE("synthetic scene: flowed points lie on the moved box surface") {
  SceneOptions p;
  p.azimuth_steps = 900;
  int checked = 0, turning = 0;
  double worst0 = 0.0, worst1 = 0.0;
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    p.seed = seed;
    const ScenePair s = make_scene(p);
    for (Eigen::Index i = 0; i < s.P0.rows(); ++i) {
      const SceneObject& o = s.objects[static_cast<std::size_t>(s.object0(i))];
      const Eigen::Vector3d x0 = s.P0.row(i).transpose();
      worst0 = std::max(worst0, std::abs(box_surface_distance(o, 0.0, x0)));
      if (!o.is_moving()) continue;
      ++checked;
      if (o.yaw_rate != 0.0) ++turning;
      const Eigen::Vector3d x1 = x0 + s.flow0.row(i).transpose();
      worst1 = std::max(worst1, std::abs(box_surface_distance(o, p.frame_dt, x1)));
    }
    for (Eigen::Index i = 0; i < s.P1.rows(); ++i) {
      const SceneObject& o = s.objects[static_cast<std::size_t>(s.object1(i))];
      worst1 = std::max(worst1, std::abs(box_surface_distance(o, p.frame_dt, s.P1.row(i))));
    }
  }
  CHECK(checked > 500);
  CHECK(turning > 0);
  CHECK(worst0 < 1e-9);
  CHECK(worst1 < 1e-9);
}

TEST_CASE("synthetic scene: every ray stops at the first surface it meets") {
  SceneOptions p;
  p.azimuth_steps = 360;
  p.keep_ground = true;
  const ScenePair s = make_scene(p);
  const Eigen::Vector3d sensor(0.0, 0.0, p.sensor_height);
  int bad = 0;
  for (Eigen::Index i = 0; i < s.P0.rows(); ++i) {
    const Eigen::Vector3d x = s.P0.row(i).transpose();
    const double r = (x - sensor).norm();
    const Eigen::Vector3d d = (x - sensor) / r;
    for (const double frac : {0.25, 0.5, 0.75, 0.98}) {
      const Eigen::Vector3d y = sensor + frac * r * d;
      if (y.z() < -1e-9) ++bad;
      for (const SceneObject& o : s.objects) {
        if (box_surface_distance(o, 0.0, y) < -1e-9) ++bad;
      }
    }
  }
  CHECK(bad == 0);
}

TEST_CASE("synthetic scene: dynamic0 is consistent with flow0") {
  SceneOptions p;
  p.azimuth_steps = 900;
  const ScenePair s = make_scene(p);
  int dynamic = 0, bad = 0;
  for (Eigen::Index i = 0; i < s.P0.rows(); ++i) {
    const bool moving = s.flow0.row(i).norm() > 0.0;
    if (s.dynamic0(i) != (moving ? 1 : 0)) ++bad;
    dynamic += s.dynamic0(i);
    const bool object_moving = s.objects[static_cast<std::size_t>(s.object0(i))].is_moving();
    if (moving != object_moving) ++bad;
  }
  CHECK(bad == 0);
  CHECK(dynamic > 100);
  CHECK(dynamic < s.P0.rows());
  CHECK(s.flow0.rowwise().norm().maxCoeff() <= 15.0 * p.frame_dt + 0.1);
  CHECK(s.flow0.col(2).cwiseAbs().maxCoeff() == 0.0);
}

TEST_CASE("synthetic scene: make_scene_with_points hits the requested size") {
  for (const Eigen::Index n : {10000, 40000, 80000}) {
    CAPTURE(n);
    const ScenePair s = make_scene_with_points(n);
    check_shapes(s);
    const double target = static_cast<double>(n);
    CHECK(std::abs(static_cast<double>(s.P0.rows()) - target) <= 0.1 * target);
    CHECK(std::abs(static_cast<double>(s.P1.rows()) - target) <= 0.1 * target);
    CHECK(s.ground0.sum() == 0);
    CHECK(s.P0.col(2).minCoeff() > 0.01);
  }
  const ScenePair a = make_scene_with_points(40000, 3);
  const ScenePair b = make_scene_with_points(40000, 3);
  CHECK(identical(a, b));
  CHECK(std::abs(static_cast<double>(a.P0.rows()) - 40000.0) <= 4000.0);
  CHECK_THROWS_AS(make_scene_with_points(0), std::invalid_argument);
}

TEST_CASE("synthetic scene: invalid parameters throw") {
  SceneOptions p;
  p.beams = 0;
  CHECK_THROWS_AS(make_scene(p), std::invalid_argument);
  p = SceneOptions{};
  p.azimuth_steps = 0;
  CHECK_THROWS_AS(make_scene(p), std::invalid_argument);
  p = SceneOptions{};
  p.range_noise = -1.0;
  CHECK_THROWS_AS(make_scene(p), std::invalid_argument);
}

TEST_CASE("make_scene(params, objects) renders given objects as make_scene(params) does") {
  SceneOptions p;
  p.seed = 4;
  const ScenePair a = make_scene(p);
  const ScenePair b = make_scene(p, a.objects);
  CHECK(a.P0 == b.P0);
  CHECK(a.P1 == b.P1);
  CHECK(a.flow0 == b.flow0);
  CHECK(a.object0 == b.object0);
  // Turning vehicles: every moving vehicle turns when turning_fraction = 1, within the rate.
  p.turning_fraction = 1.0;
  p.max_yaw_rate = 1.0;
  const ScenePair t = make_scene(p);
  int moving = 0;
  for (const SceneObject& o : t.objects) {
    if (o.velocity.norm() == 0.0) continue;
    ++moving;
    CHECK(o.yaw_rate != 0.0);
    CHECK(std::abs(o.yaw_rate) <= 1.0);
  }
  CHECK(moving > 0);
  SceneOptions bad;
  bad.turning_fraction = 1.5;
  CHECK_THROWS_AS(make_scene(bad), std::invalid_argument);
  bad = SceneOptions();
  bad.max_yaw_rate = -1;
  CHECK_THROWS_AS(make_scene(bad), std::invalid_argument);
}
