// rvloss.options_schema() and rvloss.check_options(): the options schemas of the C++ core.

#include <rvloss/synthetic/scene_schema.hpp>

#include "bindings.hpp"

namespace rvloss::python {

const ParamTable<rvloss::HdbscanOptions>& hdbscan_table() {
  static const ParamTable<rvloss::HdbscanOptions> table;
  return table;
}

namespace {

/// The HDBSCAN table with the defaults of `preset` (None: "default").
const ParamTable<rvloss::HdbscanOptions>& hdbscan_preset_table(nb::handle preset) {
  static const ParamTable<rvloss::HdbscanOptions> osf(rvloss::HdbscanOptions::opensceneflow()),
      osf_cluster(rvloss::HdbscanOptions::opensceneflow_cluster());
  if (preset.is_none()) return hdbscan_table();
  if (!nb::isinstance<nb::str>(preset))
    type_error("preset", "expected a str, got " + detail::described(preset));
  const std::string name = nb::cast<std::string>(preset);
  if (name == "default") return hdbscan_table();
  if (name == "opensceneflow") return osf;
  if (name == "opensceneflow_cluster") return osf_cluster;
  value_error("preset",
              "must be default, opensceneflow or opensceneflow_cluster, got '" + name + "'");
}

void check_kind(const std::string& kind, nb::handle preset) {
  if (kind != "compute" && kind != "hdbscan" && kind != "scene")
    value_error("kind", "must be compute, hdbscan or scene, got '" + kind + "'");
  if (kind == "compute" && !preset.is_none())
    value_error("preset",
                "compute options have no presets, got " + std::string(nb::repr(preset).c_str()));
}

}  // namespace

void bind_options(nb::module_& m) {
  m.def(
      "options_schema",
      [](const std::string& kind, nb::handle preset) {
        check_kind(kind, preset);
        if (kind == "scene") return scene_table(preset).schema();
        return kind == "compute" ? options_table().schema() : hdbscan_preset_table(preset).schema();
      },
      nb::arg("kind") = "compute", nb::kw_only(), nb::arg("preset").none() = nb::none(),
      nb::sig(
          "def options_schema(kind: typing.Literal['compute', 'hdbscan', 'scene'] = 'compute', *, "
          "preset: str | None = None) -> tuple[dict[str, typing.Any], ...]"),
      "The options of compute()/refine()/Workspace (kind='compute', rvloss::Options) or of\n"
      "hdbscan()/HDBSCAN (kind='hdbscan', rvloss::HdbscanOptions) or of the synthetic scenes\n"
      "(kind='scene', rvloss::SceneOptions, synthetic_sequence()), as declared once in C++\n"
      "(include/rvloss/options_schema.hpp and the Schema specialisations): one dict per option\n"
      "with its name, type\n"
      "('float', 'int', 'bool', or typing.Literal[...] of its choices), default, doc,\n"
      "requirement (the text of its allowed values), min, min_open, max, max_open (None:\n"
      "unbounded), finite, choices (a tuple of names, None if not a choice) and none_is_unset\n"
      "(None is a value: 'not set').\n\n"
      "preset (hdbscan only): the defaults of 'default' (HdbscanOptions{}, the package's),\n"
      "'opensceneflow' (HdbscanOptions::opensceneflow(): min_cluster_size 20,\n"
      "cluster_selection_epsilon 0.7) or 'opensceneflow_cluster' (the same with alpha 1.1).\n"
      "preset (scene only): 'default' (SceneOptions{}) or 'drive' (rvloss::scene_preset).");
  m.def(
      "check_options",
      [](const std::string& kind, nb::handle preset, const nb::kwargs& kwargs) {
        check_kind(kind, preset);
        if (kind == "compute")
          return options_table().to_dict(options_table().read(kwargs, "check_options"));
        if (kind == "scene") {
          const auto& table = scene_table(preset);
          return table.to_dict(table.read(kwargs, "check_options"));
        }
        const auto& table = hdbscan_preset_table(preset);
        return table.to_dict(table.read(kwargs, "check_options"));
      },
      nb::arg("kind") = "compute", nb::kw_only(), nb::arg("preset").none() = nb::none(),
      nb::arg("options"),
      nb::sig(
          "def check_options(kind: typing.Literal['compute', 'hdbscan', 'scene'] = 'compute', *, "
          "preset: str | None = None, **options: typing.Any) -> dict[str, typing.Any]"),
      "Every option of `kind` (see options_schema()) as a dict of plain Python values: the\n"
      "defaults (of `preset`) with `options` applied, each checked as compute()/hdbscan() check\n"
      "it. Raises TypeError (wrong type, unknown keyword) or ValueError (a value out of range),\n"
      "the message starting with the option's name (also the exception's `argument`).");
}

}  // namespace rvloss::python
