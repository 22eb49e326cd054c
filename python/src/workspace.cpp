// rvloss.Workspace: compute() and refine() keeping their trees and buffers across calls.

#include <mutex>
#include <rvloss/workspace.hpp>

#include "bindings.hpp"

namespace rvloss::python {

namespace {

/// One rvloss::Workspace per dtype, made on first use. Calls from several threads take turns.
class PyWorkspace {
 public:
  PyResult compute(nb::handle p0, nb::handle p1, nb::handle f0, nb::handle c0, nb::handle c1,
                   const nb::kwargs& kwargs) {
    const CloudInputs in = read_clouds(p0, p1, f0);
    const rvloss::Options opt = options_table().read(kwargs, "compute");
    return in.bytes == 4 ? compute_as<float>(in, c0, c1, opt) : compute_as<double>(in, c0, c1, opt);
  }

  PyRefineResult refine(nb::handle p0, nb::handle p1, nb::handle f0, nb::handle c0,
                        const nb::kwargs& kwargs) {
    const CloudInputs in = read_clouds(p0, p1, f0);
    const rvloss::Options opt = options_table().read(kwargs, "refine");
    return in.bytes == 4 ? refine_as<float>(in, c0, opt) : refine_as<double>(in, c0, opt);
  }

 private:
  template <class S>
  rvloss::Workspace<S>& get() {
    if constexpr (std::is_same_v<S, float>) {
      if (!f32_) f32_ = std::make_unique<rvloss::Workspace<float>>();
      return *f32_;
    } else {
      if (!f64_) f64_ = std::make_unique<rvloss::Workspace<double>>();
      return *f64_;
    }
  }

  // The results are moved out of the workspace (the arrays returned own them); its trees and
  // vote buffers stay for the next call.
  template <class S>
  PyResult compute_as(const CloudInputs& in, nb::handle c0, nb::handle c1,
                      const rvloss::Options& opt) {
    const Cloud<S> P0(in.p0), P1(in.p1), F0(in.f0);
    const Labels l0(c0, "c0"), l1(c1, "c1");
    rvloss::Result<S> r = translate([&] {
      nb::gil_scoped_release nogil;
      const std::lock_guard<std::mutex> lock(mutex_);
      const auto& kept = get<S>().compute(P0.map(), P1.map(), F0.map(), l0.map(), l1.map(), opt);
      check_finite_loss(kept.loss);
      return std::move(const_cast<rvloss::Result<S>&>(kept));
    });
    return wrap(std::move(r));
  }

  template <class S>
  PyRefineResult refine_as(const CloudInputs& in, nb::handle c0, const rvloss::Options& opt) {
    const Cloud<S> P0(in.p0), P1(in.p1), F0(in.f0);
    const Labels l0(c0, "c0");
    rvloss::RefineResult<S> r = translate([&] {
      nb::gil_scoped_release nogil;
      const std::lock_guard<std::mutex> lock(mutex_);
      const auto& kept = get<S>().refine(P0.map(), P1.map(), F0.map(), l0.map(), opt);
      return std::move(const_cast<rvloss::RefineResult<S>&>(kept));
    });
    return wrap(std::move(r));
  }

  std::mutex mutex_;
  std::unique_ptr<rvloss::Workspace<float>> f32_;
  std::unique_ptr<rvloss::Workspace<double>> f64_;
};

}  // namespace

void bind_workspace(nb::module_& m) {
  const std::string compute_sig = "def compute(self, " + args_sig({"p0", "p1", "f0", "c0", "c1"}) +
                                  ", *" + options_table().signature() + ") -> Result";
  const std::string refine_sig = "def refine(self, " + args_sig({"p0", "p1", "f0", "c0"}) + ", *" +
                                 options_table().signature() + ") -> RefineResult";
  nb::class_<PyWorkspace>(
      m, "Workspace",
      "Storage kept across compute() and refine() calls (one per training loop or job): the\n"
      "KD-trees and vote buffers are reused, so steady-state calls on clouds no larger than\n"
      "before allocate little besides the arrays they return. Results equal those of\n"
      "rvloss.compute() and rvloss.refine(). Calls from several threads take turns; use one\n"
      "Workspace per thread to run them in parallel.")
      .def(nb::init<>())
      .def("compute", &PyWorkspace::compute, nb::arg("p0").none(), nb::arg("p1").none(),
           nb::arg("f0").none(), nb::arg("c0").none(), nb::arg("c1").none(), nb::arg("options"),
           nb::sig(keep(compute_sig)),
           keep("rvloss.compute() reusing this workspace's storage. Releases the GIL.\n\n" +
                compute_doc()))
      .def("refine", &PyWorkspace::refine, nb::arg("p0").none(), nb::arg("p1").none(),
           nb::arg("f0").none(), nb::arg("c0").none(), nb::arg("options"),
           nb::sig(keep(refine_sig)),
           keep("rvloss.refine() reusing this workspace's storage. Releases the GIL.\n\n" +
                refine_doc()));
}

}  // namespace rvloss::python
