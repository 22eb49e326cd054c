#pragma once
/// \file synthetic/scene_schema.hpp
/// Schema<SceneOptions>: the options of the synthetic scenes as options_schema.hpp rows, and
/// their named presets (scene_preset()). The Python dataset tools read both
/// (rvloss.options_schema("scene"), rvloss.datasets.synthetic.SceneSpec).

#include <string>

#include "rvloss/errors.hpp"
#include "rvloss/options_schema.hpp"
#include "rvloss/synthetic/scene.hpp"

namespace rvloss {

/// The options of make_scene() and make_sequence(); defaults are SceneOptions{}'s.
template <>
struct Schema<SceneOptions> {
  static constexpr auto fields = std::make_tuple(
      field("seed", &SceneOptions::seed, at_least(0), "Seed of the layout and the range noise."),
      field("beams", &SceneOptions::beams, at_least(1), "Elevation channels of the LiDAR."),
      field("min_elevation_deg", &SceneOptions::min_elevation_deg, finite_value(),
            "Elevation of the lowest beam, degrees."),
      field("max_elevation_deg", &SceneOptions::max_elevation_deg, finite_value(),
            "Elevation of the highest beam, degrees."),
      field("azimuth_steps", &SceneOptions::azimuth_steps, at_least(1),
            "Rays per revolution, evenly spaced from azimuth 0 (+x)."),
      field("max_range", &SceneOptions::max_range, above(0, true),
            "Farthest point from the sensor centre, metres."),
      field("sensor_height", &SceneOptions::sensor_height, above(0, true),
            "Height of the sensor centre above the ground z = 0, metres."),
      field("num_cars", &SceneOptions::num_cars, at_least(0),
            "Cars: a quarter parked, the rest moving at 2-15 m/s."),
      field("num_trucks", &SceneOptions::num_trucks, at_least(0),
            "Trucks: a third parked, the rest moving at 2-12 m/s."),
      field("num_static", &SceneOptions::num_static, at_least(0),
            "Static structures, cycling through wall, pole, building, parked car."),
      field("num_pedestrians", &SceneOptions::num_pedestrians, at_least(0),
            "Pedestrians walking along the kerbs at 1-1.8 m/s."),
      field("frame_dt", &SceneOptions::frame_dt, at_least(0, true),
            "Time between two sweeps, seconds."),
      field("keep_ground", &SceneOptions::keep_ground, any_value(),
            "Keep the ground hits (else they are removed)."),
      field("range_noise", &SceneOptions::range_noise, at_least(0, true),
            "Standard deviation of the Gaussian range noise, metres."),
      field("turning_fraction", &SceneOptions::turning_fraction, Range{0, false, 1, false, true},
            "Fraction of the moving vehicles that turn."),
      field("max_yaw_rate", &SceneOptions::max_yaw_rate, at_least(0, true),
            "Largest |yaw rate| of a turning vehicle (uniform in +-max), rad/s."),
      field("arcs", &SceneOptions::arcs, any_value(),
            "Turning vehicles drive arcs (velocity turns with the heading); else they yaw about "
            "a centre moving straight."),
      field("ego_speed", &SceneOptions::ego_speed, finite_value(),
            "Speed of the sensor along its heading, m/s (0: static)."),
      field("ego_yaw_rate", &SceneOptions::ego_yaw_rate, finite_value(),
            "Yaw rate of the sensor, rad/s."),
      field("map_x", &SceneOptions::map_x, finite_value(),
            "x of the first sweep's sensor frame in the map, metres."),
      field("map_y", &SceneOptions::map_y, finite_value(),
            "y of the first sweep's sensor frame in the map, metres."),
      field("map_yaw", &SceneOptions::map_yaw, finite_value(),
            "Heading of the first sweep's sensor frame in the map, radians."));
};

/// The names of the SceneOptions presets: "default" (SceneOptions{}: a static 64-beam sensor,
/// ground removed, no noise; the demo's, tests' and benchmarks' pairs) and "drive" (a 32-beam
/// sensor driving at 8 m/s and turning at 0.15 rad/s through a street with pedestrians and
/// vehicles on arcs, ground kept, 1 cm range noise, city-scale map coordinates; the Python
/// dataset tools' h5 scenes).
inline constexpr const char* kScenePresets[] = {"default", "drive"};

/// The preset called `name` (kScenePresets); throws rvloss::invalid_argument("preset").
inline SceneOptions scene_preset(const std::string& name) {
  SceneOptions o;
  if (name == "default") return o;
  if (name == "drive") {
    o.beams = 32;
    o.min_elevation_deg = -22;
    o.max_elevation_deg = 8;
    o.azimuth_steps = 900;
    o.max_range = 50;
    o.num_cars = 8;
    o.num_trucks = 2;
    o.num_static = 12;
    o.num_pedestrians = 2;
    o.keep_ground = true;
    o.range_noise = 0.01;
    o.arcs = true;
    o.ego_speed = 8;
    o.ego_yaw_rate = 0.15;
    o.map_x = 2150;
    o.map_y = -870;
    o.map_yaw = 0.7;
    return o;
  }
  detail::fail("preset", "must be default or drive, got '", name, "'");
}

}  // namespace rvloss
