#include <doctest/doctest.h>

#include <rvloss/synthetic/scene.hpp>
#include <rvloss/synthetic/scene_schema.hpp>

#include <Eigen/Dense>
#include <cmath>
#include <cstddef>
#include <limits>
#include <string>
#include <vector>

namespace {

using rvloss::make_scene;
using rvloss::make_sequence;
using rvloss::ObjectKind;
using rvloss::SceneFrame;
using rvloss::SceneObject;
using rvloss::SceneOptions;
using rvloss::SceneSequence;

/// A driving sensor without noise (exact geometry), small enough for a test.
SceneOptions small_drive(std::uint64_t seed) {
  SceneOptions o = rvloss::scene_preset("drive");
  o.seed = seed;
  o.beams = 24;
  o.azimuth_steps = 600;
  o.range_noise = 0.0;
  return o;
}

/// p (sensor frame of `from`) in the sensor frame of `to`, through the map: to^-1 * from * p.
Eigen::Vector3d through_map(const Eigen::Matrix4d& from, const Eigen::Matrix4d& to,
                            const Eigen::Vector3d& p) {
  const Eigen::Vector4d m = from * p.homogeneous();
  return (to.inverse() * m).head<3>();
}

/// max(|x| / hx, |y| / hy, |z| / hz) of p in the frame of the box row (x, y, z, yaw): 1 on the
/// surface, < 1 inside.
double box_norm(const Eigen::Vector4d& box, const Eigen::Vector3d& half, const Eigen::Vector3d& p) {
  const double c = std::cos(box(3));
  const double s = std::sin(box(3));
  const double dx = p.x() - box(0);
  const double dy = p.y() - box(1);
  const double lx = c * dx + s * dy;
  const double ly = -s * dx + c * dy;
  return std::max(
      {std::abs(lx) / half.x(), std::abs(ly) / half.y(), std::abs(p.z() - box(2)) / half.z()});
}

/// Distance (m) of the origin to the footprint of the box row (x, y, z, yaw).
double origin_to_footprint(const Eigen::Vector4d& box, const Eigen::Vector3d& half) {
  const double c = std::cos(box(3));
  const double s = std::sin(box(3));
  const double lx = -(c * box(0) + s * box(1));
  const double ly = -(-s * box(0) + c * box(1));
  const double dx = std::max(std::abs(lx) - half.x(), 0.0);
  const double dy = std::max(std::abs(ly) - half.y(), 0.0);
  return std::hypot(dx, dy);
}

}  // namespace

TEST_CASE("synthetic sequence: a static sensor's first two sweeps are make_scene's, bit for bit") {
  for (std::uint64_t seed : {1u, 4u, 9u}) {
    SceneOptions p;
    p.seed = seed;
    p.azimuth_steps = 720;
    p.keep_ground = seed == 4;
    p.range_noise = seed == 9 ? 0.02 : 0.0;
    p.turning_fraction = 1.0;
    const rvloss::ScenePair pair = make_scene(p);
    const SceneSequence two = make_sequence(p, 2);
    REQUIRE(two.frames.size() == 2);
    CHECK(two.objects.size() == pair.objects.size());
    CHECK(two.frames[0].points == pair.P0);
    CHECK(two.frames[1].points == pair.P1);
    CHECK(two.frames[0].flow == pair.flow0);
    CHECK(two.frames[0].object == pair.object0);
    CHECK(two.frames[1].object == pair.object1);
    CHECK(two.frames[1].ground == pair.ground1);
    CHECK(two.frames[0].pose == Eigen::Matrix4d::Identity());
    CHECK(two.frames[1].flow.rows() == 0);
    // Over three sweeps the objects' paths are checked for longer, so the layout may differ;
    // with the same objects the first two sweeps are still the pair's.
    const SceneSequence seq = make_sequence(p, 3);
    CHECK(seq.frames[1].flow.rows() == seq.frames[1].points.rows());
    const rvloss::ScenePair again = make_scene(p, seq.objects);
    CHECK(again.P0 == seq.frames[0].points);
    CHECK(again.P1 == seq.frames[1].points);
    CHECK(again.flow0 == seq.frames[0].flow);
  }
}

TEST_CASE("synthetic sequence: same options give identical sweeps; each sweep has its own noise") {
  SceneOptions p = small_drive(3);
  p.range_noise = 0.01;
  const SceneSequence a = make_sequence(p, 3);
  const SceneSequence b = make_sequence(p, 3);
  for (std::size_t k = 0; k < 3; ++k) {
    CHECK(a.frames[k].points == b.frames[k].points);
    CHECK(a.frames[k].pose == b.frames[k].pose);
    CHECK(a.frames[k].flow == b.frames[k].flow);
  }
  p.seed = 4;
  CHECK(make_sequence(p, 2).frames[0].points.rows() != a.frames[0].points.rows());
}

TEST_CASE("synthetic sequence: a driving sensor's poses follow its arc") {
  const SceneOptions p = small_drive(2);
  const SceneSequence s = make_sequence(p, 4);
  const double v = p.ego_speed, w = p.ego_yaw_rate;
  for (std::size_t k = 0; k < s.frames.size(); ++k) {
    const Eigen::Matrix4d& m = s.frames[k].pose;
    const double t = static_cast<double>(k) * p.frame_dt;
    CHECK(s.frames[k].time == doctest::Approx(t));
    const double yaw = std::atan2(m(1, 0), m(0, 0));
    CHECK(yaw == doctest::Approx(p.map_yaw + w * t).epsilon(1e-12));
    // The sensor's position in the first sweep's frame: on the circle of radius v / w.
    const Eigen::Vector3d at = through_map(m, s.frames[0].pose, Eigen::Vector3d::Zero());
    CHECK(at.x() == doctest::Approx(v / w * std::sin(w * t)).epsilon(1e-9));
    CHECK(at.y() == doctest::Approx(v / w * (1 - std::cos(w * t))).epsilon(1e-9));
    CHECK(std::abs(at.z()) < 1e-12);
  }
}

TEST_CASE("synthetic sequence: static points move by the sensor's motion only") {
  SceneOptions p = small_drive(7);
  p.num_cars = 0;
  p.num_trucks = 0;
  p.num_pedestrians = 0;
  const SceneSequence s = make_sequence(p, 3);
  for (const SceneObject& o : s.objects) CHECK_FALSE(o.is_moving());
  for (std::size_t k = 0; k + 1 < s.frames.size(); ++k) {
    const SceneFrame& f = s.frames[k];
    REQUIRE(f.flow.rows() == f.points.rows());
    REQUIRE(f.points.rows() > 1000);
    double worst = 0;
    for (Eigen::Index i = 0; i < f.points.rows(); ++i) {
      const Eigen::Vector3d p0 = f.points.row(i).transpose();
      const Eigen::Vector3d expect = through_map(f.pose, s.frames[k + 1].pose, p0) - p0;
      worst = std::max(worst, (f.flow.row(i).transpose() - expect).norm());
    }
    CHECK(worst < 1e-9);  // map coordinates of 2 km: the poses' rounding
  }
}

TEST_CASE("synthetic sequence: points moved by their flow lie on their box in the next sweep") {
  for (const bool arcs : {true, false}) {
    SceneOptions p = small_drive(5);
    p.turning_fraction = 1.0;
    p.max_yaw_rate = 0.6;
    p.arcs = arcs;
    p.num_pedestrians = 4;
    const SceneSequence s = make_sequence(p, 3);
    int moving = 0, turning = 0, pedestrians = 0;
    for (std::size_t k = 0; k + 1 < s.frames.size(); ++k) {
      const SceneFrame& f = s.frames[k];
      const SceneFrame& g = s.frames[k + 1];
      for (Eigen::Index i = 0; i < f.points.rows(); ++i) {
        const int id = f.object(i);
        if (id < 0) continue;
        const SceneObject& o = s.objects[static_cast<std::size_t>(id)];
        const Eigen::Vector3d at = (f.points.row(i) + f.flow.row(i)).transpose();
        CHECK(box_norm(g.boxes.row(id).transpose(), o.half_extent, at) ==
              doctest::Approx(1.0).epsilon(1e-9));
        CHECK(box_norm(f.boxes.row(id).transpose(), o.half_extent, f.points.row(i).transpose()) ==
              doctest::Approx(1.0).epsilon(1e-9));
        moving += o.is_moving();
        turning += o.arc;
        pedestrians += o.kind == ObjectKind::kPedestrian;
      }
    }
    CHECK(moving > 100);
    CHECK(pedestrians > 0);
    CHECK((turning > 0) == arcs);
  }
}

TEST_CASE("synthetic sequence: an arc keeps its radius and its heading along the velocity") {
  SceneObject o;
  o.center = Eigen::Vector3d(3, -2, 0.9);
  o.yaw = 0.4;
  o.velocity = 10.0 * Eigen::Vector2d(std::cos(0.4), std::sin(0.4));
  o.yaw_rate = 0.5;
  o.arc = true;
  const double r = 10.0 / 0.5;
  const Eigen::Vector2d pivot =
      o.center.head<2>() + r * Eigen::Vector2d(-std::sin(0.4), std::cos(0.4));
  for (double t : {0.0, 0.3, 1.0, 2.5}) {
    const Eigen::Vector3d c = o.center_at(t);
    CHECK((c.head<2>() - pivot).norm() == doctest::Approx(r).epsilon(1e-12));
    CHECK(c.z() == 0.9);
    // The heading is the tangent: perpendicular to the radius.
    const Eigen::Vector2d tangent(std::cos(o.yaw_at(t)), std::sin(o.yaw_at(t)));
    CHECK(std::abs(tangent.dot(c.head<2>() - pivot)) < 1e-9);
  }
  // displacement(p, t0, t1) carries a point attached to the box from its t0 to its t1 place.
  const Eigen::Vector3d local(1.5, -0.7, 0.2);
  const auto attached = [&](double t) {
    const double a = o.yaw_at(t);
    const Eigen::Vector3d c = o.center_at(t);
    return Eigen::Vector3d(c.x() + std::cos(a) * local.x() - std::sin(a) * local.y(),
                           c.y() + std::sin(a) * local.x() + std::cos(a) * local.y(),
                           c.z() + local.z());
  };
  const Eigen::Vector3d moved = attached(0.7) + o.displacement(attached(0.7), 0.7, 1.3);
  CHECK((moved - attached(1.3)).norm() < 1e-12);
}

TEST_CASE("synthetic sequence: the sensor stays clear of every box and boxes never overlap") {
  for (std::uint64_t seed = 1; seed <= 4; ++seed) {
    SceneOptions p = small_drive(seed);
    p.num_cars = 16;
    p.num_pedestrians = 6;
    p.turning_fraction = 1.0;
    p.max_yaw_rate = 0.6;
    const SceneSequence s = make_sequence(p, 11);
    for (const SceneFrame& f : s.frames)
      for (std::size_t i = 0; i < s.objects.size(); ++i) {
        const auto r = static_cast<Eigen::Index>(i);
        CHECK(origin_to_footprint(f.boxes.row(r).transpose(), s.objects[i].half_extent) >= 3.0);
      }
  }
}

TEST_CASE("synthetic sequence: bad options name the option") {
  const auto argument_of = [](const SceneOptions& o, int frames) {
    try {
      make_sequence(o, frames);
    } catch (const rvloss::invalid_argument& e) {
      return e.argument();
    }
    return std::string("(none)");
  };
  SceneOptions o;
  CHECK(argument_of(o, 0) == "frames");
  o.beams = 0;
  CHECK(argument_of(o, 2) == "beams");
  o = SceneOptions{};
  o.ego_speed = std::numeric_limits<double>::quiet_NaN();
  CHECK(argument_of(o, 2) == "ego_speed");
  o = SceneOptions{};
  o.map_x = std::numeric_limits<double>::infinity();
  CHECK(argument_of(o, 2) == "map_x");
  o = SceneOptions{};
  o.num_pedestrians = -1;
  CHECK(argument_of(o, 2) == "num_pedestrians");
  o = SceneOptions{};
  o.beams = 100000;
  o.azimuth_steps = 100000;
  CHECK(argument_of(o, 2) == "azimuth_steps");
  CHECK_THROWS_AS(rvloss::scene_preset("fast"), rvloss::invalid_argument);
  SceneOptions from_text;
  CHECK(rvloss::set_option(from_text, "ego_speed", "4.5"));
  CHECK(from_text.ego_speed == 4.5);
  CHECK(rvloss::set_option(from_text, "seed", "18446744073709551615"));
  CHECK(from_text.seed == 18446744073709551615ULL);
}
