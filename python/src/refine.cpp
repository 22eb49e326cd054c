// rvloss.refine().

#include "bindings.hpp"

namespace rvloss::python {

std::string refine_doc() {
  return "Parameters\n----------\n"
         "Messages name the arrays as the C++ core does: P0, P1, F0, c0.\n\n"
         "p0 : (L0, 3) float32 or float64 array\n"
         "    Source cloud, metres (numpy array, CPU tensor, DLPack or buffer protocol; read in\n"
         "    place when C- or F-contiguous, else copied once).\n"
         "p1 : (L1, 3) array of p0's dtype\n    Target cloud, metres.\n"
         "f0 : (L0, 3) array of p0's dtype\n    Predicted flow of p0 that guides the vote, "
         "metres.\n"
         "c0 : (L0,) integer array\n    Cluster labels of p0; negative = unclustered.\n" +
         options_table().doc() +
         "    (bidirectional, rigid_weight and free_weight only shape the loss: refine ignores\n"
         "    them.)\n"
         "\nReturns\n-------\nRefineResult\n"
         "    rigid, free: (L0, 3) arrays of p0's dtype, the refined flows of p0: T'' (the\n"
         "    cluster's voted rigid flow, z = 0) and F'' = NN(p0 + T'', p1) - p0, metres; and\n"
         "    timings. It unpacks as ``rigid, free = refine(...)``.\n"
         "\nRaises\n------\nTypeError\n    Wrong array types, dtypes or shapes, options of the "
         "wrong type.\n"
         "ValueError\n    Bad values; the message starts with the argument's name.\n";
}

namespace {

template <class S>
PyRefineResult refine_as(const CloudInputs& in, nb::handle c0, const rvloss::Options& opt) {
  const Cloud<S> P0(in.p0), P1(in.p1), F0(in.f0);
  const Labels l0(c0, "c0");
  rvloss::RefineResult<S> r = translate([&] {
    nb::gil_scoped_release nogil;
    return rvloss::refine(P0.map(), P1.map(), F0.map(), l0.map(), opt);
  });
  return wrap(std::move(r));
}

PyRefineResult refine(nb::handle p0, nb::handle p1, nb::handle f0, nb::handle c0,
                      const nb::kwargs& kwargs) {
  const CloudInputs in = read_clouds(p0, p1, f0);
  const rvloss::Options opt = options_table().read(kwargs, "refine");
  return in.bytes == 4 ? refine_as<float>(in, c0, opt) : refine_as<double>(in, c0, opt);
}

}  // namespace

void bind_refine(nb::module_& m) {
  const char* nd = "numpy.typing.NDArray[typing.Any]";
  nb::class_<PyRefineResult>(m, "RefineResult",
                             "What refine() returns: rigid and free ((L0, 3) numpy arrays of the\n"
                             "inputs' dtype) and timings; unpacks as (rigid, free).")
      .def_ro("rigid", &PyRefineResult::rigid,
              nb::for_getter(nb::sig(keep(std::string("def rigid(self, /) -> ") + nd))),
              "(L0, 3) rigid flow T'' of p0 (the cluster's voted rigid flow, z = 0), metres.")
      .def_ro("free", &PyRefineResult::free,
              nb::for_getter(nb::sig(keep(std::string("def free(self, /) -> ") + nd))),
              "(L0, 3) free-form flow F'' = NN(p0 + T'', p1) - p0, metres.")
      .def_ro("timings", &PyRefineResult::timings,
              nb::for_getter(nb::sig("def timings(self, /) -> dict[str, float]")),
              "Seconds per stage and nn_queries, as Result.timings.")
      .def("__len__", [](const PyRefineResult&) { return 2; })
      .def("__iter__",
           [](const PyRefineResult& r) { return nb::iter(nb::make_tuple(r.rigid, r.free)); })
      .def("__getitem__",
           [](const PyRefineResult& r, Py_ssize_t i) {
             if (i < 0) i += 2;
             if (i != 0 && i != 1) throw nb::index_error("RefineResult index out of range");
             return i == 0 ? r.rigid : r.free;
           })
      .def("__repr__", [](const PyRefineResult& r) {
        return "RefineResult(L0=" +
               std::string(nb::repr(r.rigid.attr("shape")[nb::int_(0)]).c_str()) +
               ", dtype=" + nb::cast<std::string>(r.rigid.attr("dtype").attr("name")) + ")";
      });
  const std::string sig = "def refine(" + args_sig({"p0", "p1", "f0", "c0"}) + ", *" +
                          options_table().signature() + ") -> RefineResult";
  m.def("refine", &refine, nb::arg("p0").none(), nb::arg("p1").none(), nb::arg("f0").none(),
        nb::arg("c0").none(), nb::arg("options"), nb::sig(keep(sig)),
        keep("The runoff vote as offline refinement of the predicted flow f0 of p0 towards p1\n"
             "(forward direction only, no loss). Releases the GIL.\n\n" +
             refine_doc()));
}

}  // namespace rvloss::python
