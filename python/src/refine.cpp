// rvloss.refine().

#include "bindings.hpp"

namespace rvloss::python {

std::string refine_doc() {
  return "Parameters\n----------\n"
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
         "\nReturns\n-------\n(rigid, free) : tuple of two (L0, 3) arrays of p0's dtype\n"
         "    The refined flows of p0: T'' (the cluster's voted rigid flow, z = 0) and\n"
         "    F'' = NN(p0 + T'', p1) - p0, metres.\n"
         "\nRaises\n------\nTypeError\n    Wrong array types, dtypes or shapes, options of the "
         "wrong type.\n"
         "ValueError\n    Bad values; the message starts with the argument's name.\n";
}

namespace {

template <class S>
nb::tuple refine_as(const CloudInputs& in, nb::handle c0, const rvloss::Options& opt) {
  const Cloud<S> P0(in.p0), P1(in.p1), F0(in.f0);
  const Labels l0(c0, "c0");
  rvloss::RefineResult<S> r = translate(kComputeNames, [&] {
    nb::gil_scoped_release nogil;
    return rvloss::refine(P0.map(), P1.map(), F0.map(), l0.map(), opt);
  });
  return wrap(std::move(r));
}

nb::tuple refine(nb::handle p0, nb::handle p1, nb::handle f0, nb::handle c0,
                 const nb::kwargs& kwargs) {
  const CloudInputs in = read_clouds(p0, p1, f0);
  const rvloss::Options opt = options_table().read(kwargs, "refine");
  return in.bytes == 4 ? refine_as<float>(in, c0, opt) : refine_as<double>(in, c0, opt);
}

}  // namespace

void bind_refine(nb::module_& m) {
  const std::string sig = "def refine(" + args_sig({"p0", "p1", "f0", "c0"}) + ", *" +
                          options_table().signature() +
                          ") -> tuple[numpy.typing.NDArray[typing.Any], "
                          "numpy.typing.NDArray[typing.Any]]";
  m.def("refine", &refine, nb::arg("p0").none(), nb::arg("p1").none(), nb::arg("f0").none(),
        nb::arg("c0").none(), nb::arg("options"), nb::sig(keep(sig)),
        keep("The runoff vote as offline refinement of the predicted flow f0 of p0 towards p1\n"
             "(forward direction only, no loss). Releases the GIL.\n\n" +
             refine_doc()));
}

}  // namespace rvloss::python
