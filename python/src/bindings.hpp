#pragma once
/// \file bindings.hpp
/// The bind_*() functions of rvloss._core (one per concept) and what compute(), refine() and
/// Workspace share.

#include <rvloss/compute.hpp>
#include <rvloss/refine.hpp>
#include <utility>

#include "common.hpp"

namespace rvloss::python {

void bind_errors(nb::module_& m);
void bind_compute(nb::module_& m);
void bind_refine(nb::module_& m);
void bind_workspace(nb::module_& m);
void bind_clustering(nb::module_& m);
void bind_metrics(nb::module_& m);

/// C++ names of compute()'s and refine()'s arguments -> the Python ones.
inline constexpr Names kComputeNames = {{"P0", "p0"}, {"P1", "p1"}, {"F0", "f0"}};

/// rvloss.Result: numpy arrays owning the buffers of an rvloss::Result.
struct PyResult {
  double loss = 0;
  nb::object grad, rigid0, free0, flow1, rigid1, free1, nn;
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
  out.nn = to_numpy(std::move(r.nn));
  out.timings = timings_dict(r.timings);
  return out;
}

/// (rigid, free) of an rvloss::RefineResult.
template <class S>
nb::tuple wrap(rvloss::RefineResult<S>&& r) {
  return nb::make_tuple(to_numpy(std::move(r.rigid)), to_numpy(std::move(r.free)));
}

/// P0, P1 and F0 imported and checked: (N, 3) float arrays of one dtype (TypeError otherwise).
struct CloudInputs {
  Array p0, p1, f0;
  int bytes = 0;  ///< 4 (float32) or 8 (float64)
};
CloudInputs read_clouds(nb::handle p0, nb::handle p1, nb::handle f0);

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
