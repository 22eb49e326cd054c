#pragma once

/// \file
/// Deterministic synthetic LiDAR scenes: a rotating multi-beam sensor above a flat ground plane,
/// observing oriented boxes (moving and parked vehicles, pedestrians, walls, buildings, poles).
/// make_scene() renders two sweeps (the demo, the tests and the benchmarks); make_sequence()
/// renders any number of sweeps of a sensor that may drive, with poses and ground truth to the
/// next sweep (the Python dataset tools write them as OpenSceneFlow h5 scenes). The output depends
/// only on the options and on the platform's `std::sin`/`std::cos`/`std::atan2`/`std::log`/
/// `std::sqrt`; no `<random>` distribution is used.

#include <Eigen/Core>
#include <cmath>
#include <cstdint>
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

/// Parameters of make_scene() and make_sequence(). Lengths in metres, angles in degrees where
/// the name says so (else radians), times in seconds. Schema<SceneOptions>
/// (synthetic/scene_schema.hpp) gives each field's range and doc, scene_preset() the presets.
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
  /// Number of pedestrians walking along the kerbs at 1-1.8 m/s.
  int num_pedestrians = 0;
  /// Time between two sweeps (s).
  double frame_dt = 0.1;
  /// When false, ground hits are removed from the output.
  bool keep_ground = false;
  /// Standard deviation of Gaussian noise added to every range (m, 0 = exact).
  double range_noise = 0.0;
  /// Fraction of the moving vehicles that also turn (yaw rate uniform in +-max_yaw_rate).
  double turning_fraction = 1.0 / 3.0;
  /// Largest |yaw rate| of a turning vehicle (rad/s).
  double max_yaw_rate = 0.3;
  /// When true a turning vehicle drives an arc (its velocity turns with its heading); when
  /// false it yaws about its centre while the centre moves in a straight line.
  bool arcs = false;
  /// Speed of the sensor along its heading (m/s); 0 with ego_yaw_rate 0: a static sensor.
  double ego_speed = 0.0;
  /// Yaw rate of the sensor (rad/s): it drives an arc of radius ego_speed / ego_yaw_rate.
  double ego_yaw_rate = 0.0;
  /// Pose of the first sweep's sensor frame in the map: x, y (m) and heading (rad). Only the
  /// poses depend on it (city-scale coordinates, as real maps have).
  double map_x = 0.0;
  double map_y = 0.0;
  double map_yaw = 0.0;
};

/// Kind of a scene object.
enum class ObjectKind { kCar, kTruck, kWall, kBuilding, kPole, kPedestrian };

/// An oriented box with vertical axis that moves rigidly at constant speed and yaw rate.
/// The box spans `center_at(t) +- R(yaw_at(t)) * half_extent`, with R the rotation about +z.
/// Coordinates are those of the first sweep's sensor frame (the world of the scene).
struct SceneObject {
  /// What the box represents.
  ObjectKind kind = ObjectKind::kCar;
  /// Box centre at time 0 (m, ground plane z = 0).
  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  /// Half size along the box axes: heading, lateral, vertical (m, all > 0).
  Eigen::Vector3d half_extent = Eigen::Vector3d::Ones();
  /// Heading at time 0: angle of the box x axis from the world x axis about +z (rad).
  double yaw = 0.0;
  /// Velocity of the centre in the xy plane at time 0 (m/s), along the heading at time 0.
  Eigen::Vector2d velocity = Eigen::Vector2d::Zero();
  /// Rotation rate about the vertical axis through the centre (rad/s).
  double yaw_rate = 0.0;
  /// When true (and yaw_rate != 0) the velocity turns with the heading: the centre drives an
  /// arc of radius |velocity| / yaw_rate; else it moves in a straight line.
  bool arc = false;

  /// True when the object moves (non-zero velocity or yaw rate).
  bool is_moving() const { return velocity.x() != 0.0 || velocity.y() != 0.0 || yaw_rate != 0.0; }

  /// Box centre at time t (s) (m): `center + (velocity * t, 0)`, or the point reached on the
  /// arc.
  Eigen::Vector3d center_at(double t) const {
    if (!arc || yaw_rate == 0.0)
      return Eigen::Vector3d(center.x() + velocity.x() * t, center.y() + velocity.y() * t,
                             center.z());
    const double r = velocity.norm() / yaw_rate;
    const double phi0 = std::atan2(velocity.y(), velocity.x());
    const double phi = phi0 + yaw_rate * t;
    return Eigen::Vector3d(center.x() + r * (std::sin(phi) - std::sin(phi0)),
                           center.y() + r * (std::cos(phi0) - std::cos(phi)), center.z());
  }

  /// Heading at time t (s): `yaw + yaw_rate * t` (rad).
  double yaw_at(double t) const { return yaw + yaw_rate * t; }

  /// Rigid displacement from time t0 to t1 (s) of the point `p` attached to the box (m, its
  /// position at t0): `pose(t1) * pose(t0)^-1 * p - p`, the z component 0.
  Eigen::Vector3d displacement(const Eigen::Vector3d& p, double t0, double t1) const {
    const double dt = t1 - t0;
    const double a = yaw_rate * dt;
    const double c = std::cos(a);
    const double s = std::sin(a);
    const Eigen::Vector3d c0 = t0 == 0.0 ? center : center_at(t0);
    const double qx = p.x() - c0.x();
    const double qy = p.y() - c0.y();
    double tx = velocity.x() * dt;
    double ty = velocity.y() * dt;
    if (arc && yaw_rate != 0.0) {
      const Eigen::Vector3d c1 = center_at(t1);
      tx = c1.x() - c0.x();
      ty = c1.y() - c0.y();
    }
    return Eigen::Vector3d((c * qx - s * qy - qx) + tx, (s * qx + c * qy - qy) + ty, 0.0);
  }

  /// displacement(p, 0, dt): exactly `(velocity * dt, 0)` when `yaw_rate == 0`.
  Eigen::Vector3d displacement(const Eigen::Vector3d& p, double dt) const {
    return displacement(p, 0.0, dt);
  }
};

/// Two consecutive sweeps of a synthetic scene with ground truth.
/// Rows of P0 are ordered by azimuth step, then by beam (lowest first); likewise P1.
struct ScenePair {
  /// Sweep 0 (#P0 by 3) and sweep 1 (#P1 by 3), metres, each in its sensor frame (the sensor
  /// centre at (0, 0, sensor_height), ground z = 0).
  Eigen::MatrixX3d P0, P1;
  /// Ground-truth flow of P0 into sweep 1's sensor frame (#P0 by 3, m per frame_dt): the motion
  /// of the object the point lies on, plus the sensor's own motion when it drives; 0 for static
  /// and ground points of a static sensor.
  Eigen::MatrixX3d flow0;
  /// Object id per point (#P0, #P1): an index into `objects`, or -1 for ground hits.
  Eigen::VectorXi object0, object1;
  /// 1 where the point is a ground hit (#P0, #P1); all zeros unless keep_ground.
  Eigen::VectorXi ground0, ground1;
  /// 1 where the point lies on a moving object and moves in the world (#P0).
  Eigen::VectorXi dynamic0;
  /// The placed objects; an object id indexes this vector.
  std::vector<SceneObject> objects;
};

/// One sweep of a sequence. Rows are ordered by azimuth step, then by beam (lowest first).
struct SceneFrame {
  /// Time of the sweep (s): index * frame_dt.
  double time = 0.0;
  /// The points (#P by 3, m) in this sweep's sensor frame: sensor centre at
  /// (0, 0, sensor_height), ground z = 0.
  Eigen::MatrixX3d points;
  /// Sensor frame to map (4 by 4, rigid: a rotation about z and a translation in xy).
  Eigen::Matrix4d pose = Eigen::Matrix4d::Identity();
  /// Object id per point (#P): an index into SceneSequence::objects, or -1 for ground hits.
  Eigen::VectorXi object;
  /// 1 where the point is a ground hit (#P).
  Eigen::VectorXi ground;
  /// Ground-truth flow (#P by 3, m) of each point into the next sweep's sensor frame: the
  /// object's motion plus the sensor's. Empty (0 rows) on the last sweep.
  Eigen::MatrixX3d flow;
  /// Every object's box in this sweep's sensor frame (#objects by 4): centre x, y, z (m) and
  /// heading (rad).
  Eigen::MatrixX4d boxes;
};

/// The sweeps of one drive through a scene, and the objects in it.
struct SceneSequence {
  std::vector<SceneFrame> frames;
  /// The placed objects, in the first sweep's sensor frame; an object id indexes this vector.
  std::vector<SceneObject> objects;
};

/// Renders `frames` sweeps of a deterministic synthetic scene, sweep k at time k * frame_dt.
/// The sensor starts at the world origin heading +x and drives as ego_speed and ego_yaw_rate
/// say; the objects are placed so that their paths over the whole sequence do not overlap
/// (0.3 m margin) and keep 3 m clear of the sensor's positions. A ray keeps its nearest hit
/// (ground or box) within max_range, else it yields no point. The ranges of sweep k carry noise
/// of their own stream. Throws rvloss::invalid_argument naming the field (or "frames") on bad
/// options.
inline SceneSequence make_sequence(const SceneOptions& options, int frames);

/// Renders two sweeps of a deterministic synthetic scene: sweeps 0 and 1 of
/// make_sequence(params, 2). Sweep 0 sees every object at its time-0 pose, sweep 1 at time
/// `frame_dt`. Ground points have z = 0 exactly when range_noise is 0. With
/// `keep_ground == false` every point has z >= 0.05 when range_noise is 0 (boxes stand
/// 0.05-0.3 m above the ground). With a static sensor `flow0` of a box point is the box's rigid
/// motion over frame_dt (SceneObject::displacement). Throws rvloss::invalid_argument on invalid
/// params.
inline ScenePair make_scene(const SceneOptions& params);

/// Renders two sweeps of the given `objects` (placed by the caller, e.g. boxes turning at known
/// yaw rates) with the sensor and timing of `params` (its object counts are not used; its seed
/// drives the range noise), as make_scene(params) renders the objects it places.
inline ScenePair make_scene(const SceneOptions& params, std::vector<SceneObject> objects);

/// Convenience: choose azimuth_steps so that each sweep has about `n` non-ground points.
/// Starts from the default SceneOptions (with `seed`) at 1800 azimuth steps, scales azimuth_steps
/// by the ratio of `n` to the mean non-ground count of the two sweeps, and refines up to twice
/// until the mean is within 3% of `n`. Returns the scene of the last azimuth_steps tried (ground
/// removed, no noise). Requires n > 0.
inline ScenePair make_scene_with_points(Eigen::Index n, std::uint64_t seed = 1);

}  // namespace rvloss

#include "rvloss/synthetic/detail/scene.inl"
