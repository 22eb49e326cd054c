// rvloss.metrics: evaluate() and Accumulator, the AV2 scene flow metrics of rvloss::metrics.

#include <mutex>
#include <rvloss/eval/metrics.hpp>

#include "bindings.hpp"

namespace rvloss::python {

namespace {

namespace m = rvloss::metrics;

m::Options convention_options(nb::handle convention) {
  if (!nb::isinstance<nb::str>(convention))
    type_error("convention",
               "expected 'official' or 'opensceneflow', got " + detail::type_of(convention));
  const std::string c = nb::cast<std::string>(convention);
  if (c == "official") return m::Options::official();
  if (c == "opensceneflow") return m::Options::opensceneflow();
  value_error("convention", "expected 'official' or 'opensceneflow', got '" + c + "'");
}

/// The report as a dict (NaN for an empty bucket).
nb::dict report_dict(const m::Report& r) {
  nb::dict three_way, bucketed, out;
  three_way["foreground_dynamic"] = r.three_way.foreground_dynamic;
  three_way["foreground_static"] = r.three_way.foreground_static;
  three_way["background_static"] = r.three_way.background_static;
  three_way["mean"] = r.three_way.mean;
  for (int b = 0; b < m::kBuckets; ++b) {
    const m::ClassResult& c = r.bucketed.classes[static_cast<std::size_t>(b)];
    nb::dict cls;
    cls["static"] = c.static_epe;
    cls["dynamic"] = c.dynamic;
    bucketed[m::bucket_name(static_cast<m::Bucket>(b))] = cls;
  }
  bucketed["mean_dynamic"] = r.bucketed.mean_dynamic;
  out["three_way"] = three_way;
  out["bucketed"] = bucketed;
  return out;
}

/// rvloss::metrics::Accumulator taking Python arrays; add() calls from several threads take
/// turns.
class PyAccumulator {
 public:
  explicit PyAccumulator(nb::handle convention)
      : acc_(convention_options(convention)), convention_(nb::cast<std::string>(convention)) {}

  void add(nb::handle points, nb::handle flow, nb::handle gt, nb::handle classes,
           nb::handle valid) {
    const Array p = import_array(points, "points"), f = import_array(flow, "flow"),
                g = import_array(gt, "gt");
    const int bp = cloud_bytes(p, "points"), bf = cloud_bytes(f, "flow"), bg = cloud_bytes(g, "gt");
    if (bf != bg)
      type_error("flow, gt",
                 "must share one dtype, got " + dtype_name(f) + " and " + dtype_name(g));
    const Labels c(classes, "classes");
    std::optional<Labels> v;
    if (!valid.is_none()) v.emplace(valid, "valid", true);
    if (bp == 4)
      bf == 4 ? add_as<float, float>(p, f, g, c, v) : add_as<float, double>(p, f, g, c, v);
    else
      bf == 4 ? add_as<double, float>(p, f, g, c, v) : add_as<double, double>(p, f, g, c, v);
  }

  nb::dict report() {
    const std::lock_guard<std::mutex> lock(mutex_);
    return report_dict(acc_.report());
  }

  std::int64_t frames() {
    const std::lock_guard<std::mutex> lock(mutex_);
    return acc_.frames();
  }

  void merge(PyAccumulator& other) {
    if (other.convention_ != convention_)
      value_error("other",
                  "has convention '" + other.convention_ + "', this one '" + convention_ + "'");
    if (&other == this) {
      const std::lock_guard<std::mutex> lock(mutex_);
      const m::Accumulator copy = acc_;
      acc_.merge(copy);
      return;
    }
    const std::scoped_lock lock(mutex_, other.mutex_);
    translate([&] { acc_.merge(other.acc_); });
  }

 private:
  template <class SP, class SF>
  void add_as(const Array& p, const Array& f, const Array& g, const Labels& c,
              const std::optional<Labels>& v) {
    const Cloud<SP> P(p);
    const Cloud<SF> F(f), G(g);
    translate([&] {
      nb::gil_scoped_release nogil;
      const std::lock_guard<std::mutex> lock(mutex_);
      if (v)
        acc_.add(P.map(), F.map(), G.map(), c.map(), v->map());
      else
        acc_.add(P.map(), F.map(), G.map(), c.map());
    });
  }

  std::mutex mutex_;
  m::Accumulator acc_;
  std::string convention_;
};

constexpr const char* kAddArgs =
    "points : (N, 3) float32 or float64 array\n"
    "    Positions, metres (x, y decide the evaluation radius).\n"
    "flow : (N, 3) float32 or float64 array\n"
    "    Predicted flow, metres per frame.\n"
    "gt : (N, 3) array of flow's dtype\n"
    "    Ground-truth flow, metres per frame. float32 inputs are evaluated in float32, as the\n"
    "    official evaluator does.\n"
    "classes : (N,) integer array\n"
    "    AV2 category index per point, -1 = background, 0..29 the AV2 categories.\n";

constexpr const char* kValidArg =
    "valid : (N,) bool or integer array, optional\n"
    "    Only points with valid != 0 count (None: all points).\n";

constexpr const char* kReport =
    "dict\n"
    "    Keys: {'three_way': {'foreground_dynamic',\n"
    "    'foreground_static', 'background_static', 'mean'}, 'bucketed': {'CAR',\n"
    "    'OTHER_VEHICLES', 'PEDESTRIAN', 'WHEELED_VRU', 'BACKGROUND': {'static', 'dynamic'},\n"
    "    'mean_dynamic'}}; EPE in metres, dynamic values normalized by speed; NaN for an\n"
    "    empty bucket (no point in it).\n";

constexpr const char* kConvention =
    "convention : {'official', 'opensceneflow'}, default 'official'\n"
    "    'official': the AV2 challenge evaluator (bucketed-scene-flow-eval); 'opensceneflow':\n"
    "    OpenSceneFlow's eval_metric.py (L2 radius, three-way over all labelled points\n"
    "    averaged per frame, non-finite points skipped). docs/metrics.md lists the choices.\n";

}  // namespace

void bind_metrics(nb::module_& mod) {
  const char* conv = "typing.Literal['official', 'opensceneflow']";
  mod.def(
      "evaluate",
      [](nb::handle points, nb::handle flow, nb::handle gt, nb::handle classes,
         nb::handle convention, nb::handle valid) {
        PyAccumulator acc(convention);
        acc.add(points, flow, gt, classes, valid);
        return acc.report();
      },
      nb::arg("points").none(), nb::arg("flow").none(), nb::arg("gt").none(),
      nb::arg("classes").none(), nb::arg("convention").none() = "official", nb::kw_only(),
      nb::arg("valid").none() = nb::none(),
      nb::sig(keep(std::string("def evaluate(points: numpy.typing.ArrayLike, flow: "
                               "numpy.typing.ArrayLike, gt: numpy.typing.ArrayLike, classes: "
                               "numpy.typing.ArrayLike, convention: ") +
                   conv +
                   " = 'official', *, valid: numpy.typing.ArrayLike | None = None) -> "
                   "dict[str, typing.Any]")),
      keep(std::string("AV2 scene flow metrics of one frame: three-way EPE and the dynamic\n"
                       "bucket-normalized EPE per class. Releases the GIL.\n\n"
                       "Parameters\n----------\n") +
           kAddArgs + kConvention + kValidArg + "\nReturns\n-------\n" + kReport +
           "\nRaises\n------\nTypeError\n    Wrong array types, dtypes or shapes.\nValueError\n"
           "    Mismatched rows, non-finite values (official convention), a category outside\n"
           "    [-1, 29]; the message starts with the argument's name.\n"));

  nb::class_<PyAccumulator>(
      mod, "Accumulator",
      keep(std::string("Pools the metrics of many frames the way the official evaluator does\n"
                       "(per-bucket sums over all points; three-way EPE pooled, or averaged per\n"
                       "frame with the opensceneflow convention).\n\n"
                       "Parameters\n----------\n") +
           kConvention))
      .def(nb::init<nb::handle>(), nb::arg("convention").none() = "official",
           nb::sig(keep(std::string("def __init__(self, convention: ") + conv +
                        " = 'official') -> None")))
      .def("add", &PyAccumulator::add, nb::arg("points").none(), nb::arg("flow").none(),
           nb::arg("gt").none(), nb::arg("classes").none(), nb::kw_only(),
           nb::arg("valid").none() = nb::none(),
           nb::sig("def add(self, points: numpy.typing.ArrayLike, flow: numpy.typing.ArrayLike, "
                   "gt: numpy.typing.ArrayLike, classes: numpy.typing.ArrayLike, *, valid: "
                   "numpy.typing.ArrayLike | None = None) -> None"),
           keep(std::string("Adds one frame. Releases the GIL.\n\nParameters\n----------\n") +
                kAddArgs + kValidArg))
      .def("report", &PyAccumulator::report,
           keep(std::string("The metrics of all frames added so far (all NaN before the first "
                            "point).\n\nReturns\n-------\n") +
                kReport))
      .def("merge", &PyAccumulator::merge, nb::arg("other"),
           "Adds the sums of `other` (an Accumulator of the same convention; ValueError\n"
           "naming 'other' otherwise), as if its frames had been added here. Merging\n"
           "accumulators in a fixed order gives the same result whatever order their own\n"
           "frames were pooled in (a dataset evaluated by several workers).")
      .def_prop_ro("frames", &PyAccumulator::frames, "Number of frames added.");
}

}  // namespace rvloss::python
