// rvloss._cuda (CUDA tensors, DLPack device cuda) and rvloss._cuda_omp (the same bindings over
// CPU tensors, Thrust's OMP system): compute() of the CUDA backend into tensors the caller
// allocated on the device, ordered on the caller's stream. Called by rvloss/_device.py, which
// converts dtypes, allocates the outputs and checks shapes; this module checks what it reads.
// Arguments have the core's names (P0, P1, F0, c0, c1) and the options are read through the
// core's schema (the table of rvloss._core), so its errors are the host path's.
#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <cstdint>
#include <rvloss/errors.hpp>
#include <rvloss/options.hpp>
#include <string>

#include "../src/common.hpp"
#include "backend.hpp"

#ifndef RVLOSS_DEVICE_MODULE
#error "define RVLOSS_DEVICE_MODULE (the module's name: _cuda or _cuda_omp)"
#endif

namespace nb = nanobind;

namespace {

#if defined(RVLOSS_DEVICE_MODULE_CUDA)
using Device = nb::device::cuda;
#else
using Device = nb::device::cpu;
#endif

using Rows = nb::ndarray<const float, nb::ndim<2>, nb::c_contig, Device>;
using Labels = nb::ndarray<const std::int32_t, nb::ndim<1>, nb::c_contig, Device>;
using OutRows = nb::ndarray<float, nb::ndim<2>, nb::c_contig, Device>;
using OutScalar = nb::ndarray<float, nb::ndim<1>, nb::c_contig, Device>;
using OutTerms = nb::ndarray<double, nb::ndim<1>, nb::c_contig, Device>;
using OutIndex = nb::ndarray<std::int32_t, nb::ndim<1>, nb::c_contig, Device>;

using rvloss::python::type_error;
using rvloss::python::value_error;

/// The options of compute(), read from keywords as rvloss._core reads them.
const rvloss::python::ParamTable<rvloss::Options>& options_table() {
  static const rvloss::python::ParamTable<rvloss::Options> table;
  return table;
}

template <class A>
void require_rows(const A& a, std::int64_t rows, std::int64_t cols, const char* name) {
  const auto r = static_cast<std::int64_t>(a.shape(0));
  const auto c = a.ndim() > 1 ? static_cast<std::int64_t>(a.shape(1)) : 1;
  if (r != rows || c != cols)
    value_error(name, "expected shape (" + std::to_string(rows) + ", " + std::to_string(cols) +
                          "), got (" + std::to_string(r) + ", " + std::to_string(c) + ")");
}

template <class A>
int device_of(const A& a, int device, const char* name) {
  if (static_cast<int>(a.device_id()) != device)
    value_error(name, "is on device " + std::to_string(a.device_id()) + ", P0 on device " +
                          std::to_string(device));
  return device;
}

struct Out {
  OutRows rigid0, free0, flow1, rigid1, free1;
  OutIndex nn;
};

void compute(const Rows& p0, const Rows& p1, const Rows& f0, const Labels& c0, const Labels& c1,
             const OutScalar& loss, const OutRows& grad, const OutTerms& terms,
             const OutRows& rigid0, const OutRows& free0, nb::handle flow1, nb::handle rigid1,
             nb::handle free1, nb::handle nn, std::uintptr_t stream, const nb::kwargs& options) {
  const rvloss::Options opt = options_table().read(options, "compute");
  const bool bidirectional = opt.bidirectional;

  const auto l0 = static_cast<std::int64_t>(p0.shape(0));
  const auto l1 = static_cast<std::int64_t>(p1.shape(0));
  require_rows(p0, l0, 3, "P0");
  require_rows(p1, l1, 3, "P1");
  require_rows(f0, l0, 3, "F0");
  require_rows(c0, l0, 1, "c0");
  require_rows(c1, l1, 1, "c1");
  require_rows(loss, 1, 1, "loss");
  require_rows(grad, l0, 3, "grad");
  require_rows(terms, 4, 1, "terms");
  require_rows(rigid0, l0, 3, "rigid0");
  require_rows(free0, l0, 3, "free0");
  const int device = static_cast<int>(p0.device_id());
  device_of(p1, device, "P1");
  device_of(f0, device, "F0");
  device_of(c0, device, "c0");
  device_of(c1, device, "c1");
  device_of(loss, device, "loss");
  device_of(grad, device, "grad");
  device_of(terms, device, "terms");
  device_of(rigid0, device, "rigid0");
  device_of(free0, device, "free0");

  rvloss::python::device::Call call;
  call.p0 = p0.data();
  call.l0 = l0;
  call.p1 = p1.data();
  call.l1 = l1;
  call.f0 = f0.data();
  call.c0 = c0.data();
  call.c1 = c1.data();
  call.loss = loss.data();
  call.grad = grad.data();
  call.terms = terms.data();
  call.rigid0 = rigid0.data();
  call.free0 = free0.data();
  Out backward;  // keeps the backward outputs' arrays alive through the call
  if (bidirectional) {
    const char* names[] = {"flow1", "rigid1", "free1"};
    OutRows* rows[] = {&backward.flow1, &backward.rigid1, &backward.free1};
    const nb::handle given[] = {flow1, rigid1, free1};
    for (int i = 0; i < 3; ++i) {
      if (!nb::try_cast(given[i], *rows[i], false))
        type_error(names[i], "expected a C-contiguous (L1, 3) float32 array on P0's device");
      require_rows(*rows[i], l1, 3, names[i]);
      device_of(*rows[i], device, names[i]);
    }
    if (!nb::try_cast(nn, backward.nn, false))
      type_error("nn", "expected a C-contiguous (L1,) int32 array on P0's device");
    require_rows(backward.nn, l1, 1, "nn");
    device_of(backward.nn, device, "nn");
    call.flow1 = backward.flow1.data();
    call.rigid1 = backward.rigid1.data();
    call.free1 = backward.free1.data();
    call.nn = backward.nn.data();
  }
  call.device = device;
  call.stream = stream;
  rvloss::python::translate([&] {
    nb::gil_scoped_release nogil;
    rvloss::python::device::compute(call, opt);
  });
}

}  // namespace

NB_MODULE(RVLOSS_DEVICE_MODULE, m) {
  m.doc() =
      "The CUDA backend of rvloss (rvloss/cuda/rvloss.cuh) on tensors of one device; used by "
      "rvloss.torch through rvloss._device.";
  m.attr("on_gpu") = rvloss::python::device::on_gpu();
  // noconvert: an array of another dtype, layout or device is refused, never copied (a copy of
  // an output would be written and dropped).
  m.def("compute", &compute, nb::arg("P0").noconvert(), nb::arg("P1").noconvert(),
        nb::arg("F0").noconvert(), nb::arg("c0").noconvert(), nb::arg("c1").noconvert(),
        nb::arg("loss").noconvert(), nb::arg("grad").noconvert(), nb::arg("terms").noconvert(),
        nb::arg("rigid0").noconvert(), nb::arg("free0").noconvert(), nb::arg("flow1").none(),
        nb::arg("rigid1").none(), nb::arg("free1").none(), nb::arg("nn").none(), nb::kw_only(),
        nb::arg("stream"), nb::arg("options"),
        "RVLoss of device clouds P0 (L0, 3), P1 (L1, 3), flow F0 (L0, 3) (C-contiguous float32)\n"
        "and int32 labels c0 (L0,), c1 (L1,), written into the caller's arrays on the same\n"
        "device: loss (1,), grad (L0, 3), terms (4,) float64 (rigid0, free0, rigid1, free1:\n"
        "the unweighted means, metres; the backward ones 0 when not bidirectional), rigid0,\n"
        "free0 (L0, 3) and, when bidirectional, flow1, rigid1, free1 (L1, 3) and nn (L1,)\n"
        "int32 (None otherwise). Enqueued on `stream` (a cudaStream_t as an int; 0 = the\n"
        "legacy default stream), one kept DeviceWorkspace per device and stream. Releases the\n"
        "GIL. `options`: those of rvloss.options_schema(), read and checked as rvloss.compute\n"
        "reads them. TypeError and ValueError name the bad argument with the core's names (P0,\n"
        "P1, F0, c0, c1, the options) in the message and the `argument` attribute.");
  m.def("workspaces", &rvloss::python::device::workspaces,
        "Number of DeviceWorkspaces kept (one per device and stream used).");
  m.def("workspace_bytes", &rvloss::python::device::workspace_bytes,
        "Device memory held by the kept DeviceWorkspaces, bytes.");
  m.def("release", &rvloss::python::device::release,
        "Frees the kept DeviceWorkspaces' cached device memory.");
}
