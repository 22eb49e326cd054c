#pragma once
/// \file bindings.hpp
/// The bind_*() functions of rvloss._core (one per concept) and what compute(), refine() and
/// Workspace share.

#include <rvloss/cluster/hdbscan_schema.hpp>
#include <rvloss/compute.hpp>
#include <rvloss/refine.hpp>
#include <utility>

#include "common.hpp"

namespace rvloss {
struct SceneOptions;
}

namespace rvloss::python {

void bind_errors(nb::module_& m);
void bind_compute(nb::module_& m);
void bind_refine(nb::module_& m);
void bind_workspace(nb::module_& m);
void bind_clustering(nb::module_& m);
void bind_metrics(nb::module_& m);
void bind_options(nb::module_& m);
void bind_synthetic(nb::module_& m);

/// The SceneOptions table with the defaults of `preset` (None: "default", or "drive").
const ParamTable<rvloss::SceneOptions>& scene_table(nb::handle preset);

/// rvloss.Result: numpy arrays owning the buffers of an rvloss::Result.
struct PyResult {
  double loss = 0;
  nb::object grad, rigid0, free0, flow1, rigid1, free1, nn;
  nb::dict terms, timings;
};

/// rvloss.RefineResult: (rigid, free) numpy arrays and the timings of the call.
struct PyRefineResult {
  nb::object rigid, free;
  nb::dict timings;
};

template <class S>
PyResult wrap(rvloss::Result<S>&& r) {
  PyResult out;
  out.loss = static_cast<double>(r.loss);
  out.grad = to_numpy(std::move(r.grad));
  out.rigid0 = to_numpy(std::move(r.rigid0));
  out.free0 = to_numpy(std::move(r.free0));
  out.flow1 = to_numpy(std::move(r.flow1));
  out.rigid1 = to_numpy(std::move(r.rigid1));
  out.free1 = to_numpy(std::move(r.free1));
  const bool backward = r.nn.size() > 0;
  out.nn = to_numpy(std::move(r.nn));
  out.terms["rigid0"] = r.terms.rigid0;
  out.terms["free0"] = r.terms.free0;
  if (backward) {
    out.terms["rigid1"] = r.terms.rigid1;
    out.terms["free1"] = r.terms.free1;
  }
  out.timings = timings_dict(r.timings);
  return out;
}

/// An rvloss::RefineResult as rvloss.RefineResult.
template <class S>
PyRefineResult wrap(rvloss::RefineResult<S>&& r) {
  return {to_numpy(std::move(r.rigid)), to_numpy(std::move(r.free)), timings_dict(r.timings)};
}

/// P0, P1 and F0 imported and checked: (N, 3) float arrays of one dtype (TypeError otherwise).
/// Messages name the arguments as the core does: P0, P1, F0, c0, c1.
struct CloudInputs {
  Array p0, p1, f0;
  int bytes = 0;  ///< 4 (float32) or 8 (float64)
};
CloudInputs read_clouds(nb::handle p0, nb::handle p1, nb::handle f0);

/// The keyword settings of hdbscan() and HDBSCAN: Schema<HdbscanOptions> with the package's
/// defaults (HdbscanOptions{}).
const ParamTable<rvloss::HdbscanOptions>& hdbscan_table();

/// Signature text of array arguments: "p0: numpy.typing.ArrayLike, ...".
inline std::string args_sig(std::initializer_list<const char*> names) {
  std::string s;
  for (const char* n : names)
    s += std::string(s.empty() ? "" : ", ") + n + ": numpy.typing.ArrayLike";
  return s;
}

/// Docstring pieces shared by compute(), refine() and Workspace.
std::string compute_doc();
std::string refine_doc();

}  // namespace rvloss::python
