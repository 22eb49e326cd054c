// rvloss._core.synthetic_sequence(): the synthetic scenes of rvloss/synthetic/scene.hpp, which
// rvloss.datasets.synthetic writes as OpenSceneFlow h5 scenes.

#include <rvloss/synthetic/scene_schema.hpp>

#include "bindings.hpp"

namespace rvloss::python {

namespace {

const char* kind_name(rvloss::ObjectKind k) {
  switch (k) {
    case rvloss::ObjectKind::kCar:
      return "car";
    case rvloss::ObjectKind::kTruck:
      return "truck";
    case rvloss::ObjectKind::kWall:
      return "wall";
    case rvloss::ObjectKind::kBuilding:
      return "building";
    case rvloss::ObjectKind::kPole:
      return "pole";
    case rvloss::ObjectKind::kPedestrian:
      return "pedestrian";
  }
  return "unknown";
}

nb::dict objects_dict(const std::vector<rvloss::SceneObject>& objects) {
  const auto n = static_cast<Eigen::Index>(objects.size());
  Eigen::MatrixX3d center(n, 3), half(n, 3);
  Eigen::MatrixX2d velocity(n, 2);
  Eigen::VectorXd yaw(n), yaw_rate(n);
  Eigen::Matrix<bool, Eigen::Dynamic, 1> arc(n), moving(n);
  nb::list kinds;
  for (Eigen::Index i = 0; i < n; ++i) {
    const rvloss::SceneObject& o = objects[static_cast<std::size_t>(i)];
    kinds.append(kind_name(o.kind));
    center.row(i) = o.center.transpose();
    half.row(i) = o.half_extent.transpose();
    velocity.row(i) = o.velocity.transpose();
    yaw(i) = o.yaw;
    yaw_rate(i) = o.yaw_rate;
    arc(i) = o.arc;
    moving(i) = o.is_moving();
  }
  nb::dict d;
  d["kind"] = nb::tuple(kinds);
  d["center"] = to_numpy(std::move(center));
  d["half_extent"] = to_numpy(std::move(half));
  d["yaw"] = to_numpy(std::move(yaw));
  d["velocity"] = to_numpy(std::move(velocity));
  d["yaw_rate"] = to_numpy(std::move(yaw_rate));
  d["arc"] = to_numpy(std::move(arc));
  d["moving"] = to_numpy(std::move(moving));
  return d;
}

/// Sweep `f` as a dict; the last sweep of a sequence has no flow (None).
nb::dict frame_dict(rvloss::SceneFrame&& f, bool last) {
  nb::dict d;
  d["time"] = f.time;
  d["points"] = to_numpy(std::move(f.points));
  d["pose"] = to_numpy(Eigen::MatrixXd(f.pose));
  d["object"] = to_numpy(std::move(f.object));
  Eigen::Matrix<bool, Eigen::Dynamic, 1> ground = f.ground.array() != 0;
  d["ground"] = to_numpy(std::move(ground));
  d["flow"] = last ? nb::none() : to_numpy(std::move(f.flow));
  d["boxes"] = to_numpy(std::move(f.boxes));
  return d;
}

}  // namespace

const ParamTable<rvloss::SceneOptions>& scene_table(nb::handle preset) {
  static const ParamTable<rvloss::SceneOptions> plain, drive(rvloss::scene_preset("drive"));
  if (preset.is_none()) return plain;
  if (!nb::isinstance<nb::str>(preset))
    type_error("preset", "expected a str, got " + detail::described(preset));
  const std::string name = nb::cast<std::string>(preset);
  if (name == "default") return plain;
  if (name == "drive") return drive;
  value_error("preset", "must be default or drive, got '" + name + "'");
}

void bind_synthetic(nb::module_& m) {
  m.def(
      "synthetic_sequence",
      [](nb::handle frames, nb::handle preset, const nb::kwargs& kwargs) {
        const rvloss::SceneOptions o = scene_table(preset).read(kwargs, "synthetic_sequence");
        const int n = detail::cast_value<int>(frames, "frames");
        rvloss::SceneSequence s = translate([&] {
          nb::gil_scoped_release release;
          return rvloss::make_sequence(o, n);
        });
        nb::list out;
        for (std::size_t k = 0; k < s.frames.size(); ++k)
          out.append(frame_dict(std::move(s.frames[k]), k + 1 == s.frames.size()));
        nb::dict d;
        d["frames"] = nb::tuple(out);
        d["objects"] = objects_dict(s.objects);
        d["options"] = scene_table(nb::none()).to_dict(o);
        return d;
      },
      nb::arg("frames"), nb::kw_only(), nb::arg("preset").none() = nb::none(), nb::arg("options"),
      nb::sig("def synthetic_sequence(frames: int, *, preset: str | None = None, "
              "**options: typing.Any) -> dict[str, typing.Any]"),
      "`frames` sweeps of a synthetic scene (rvloss::make_sequence, rvloss/synthetic/scene.hpp):\n"
      "the options of options_schema('scene'), their defaults those of `preset` ('default':\n"
      "SceneOptions{}, a static sensor; 'drive': the dataset tools' driving sensor).\n\n"
      "Returns {'frames': tuple of dicts, 'objects': dict, 'options': dict}. Each frame has\n"
      "'time' (s), 'points' (N, 3) float64 in its sensor frame (ground z = 0, metres), 'pose'\n"
      "(4, 4) sensor to map, 'object' (N,) int32 (an object index, -1 ground), 'ground' (N,)\n"
      "bool, 'flow' (N, 3) float64 into the next sweep's sensor frame (None on the last) and\n"
      "'boxes' (#objects, 4): every box's centre x, y, z and heading in this sensor frame.\n"
      "'objects' has 'kind' (tuple of 'car', 'truck', 'wall', 'building', 'pole',\n"
      "'pedestrian'), 'center' (M, 3), 'half_extent' (M, 3), 'yaw' (M,), 'velocity' (M, 2),\n"
      "'yaw_rate' (M,), 'arc' (M,) and 'moving' (M,), in the first sweep's sensor frame.\n"
      "Raises TypeError or ValueError naming the option.");
}

}  // namespace rvloss::python
