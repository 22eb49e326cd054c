// rvloss.compute() and rvloss.Result.

#include "bindings.hpp"

namespace rvloss::python {

CloudInputs read_clouds(nb::handle p0, nb::handle p1, nb::handle f0) {
  CloudInputs in{import_array(p0, "P0"), import_array(p1, "P1"), import_array(f0, "F0")};
  in.bytes = cloud_bytes(in.p0, "P0");
  const int b1 = cloud_bytes(in.p1, "P1"), bf = cloud_bytes(in.f0, "F0");
  if (b1 != in.bytes || bf != in.bytes)
    type_error(b1 != in.bytes ? "P1" : "F0", "must have P0's dtype: P0, P1, F0 are " +
                                                 dtype_name(in.p0) + ", " + dtype_name(in.p1) +
                                                 " and " + dtype_name(in.f0));
  return in;
}

std::string compute_doc() {
  return "Parameters\n----------\n"
         "Messages name the arrays as the C++ core does: P0, P1, F0, c0, c1.\n\n"
         "p0 : (L0, 3) float32 or float64 array\n"
         "    Source cloud, metres: a numpy array, CPU tensor or anything with the DLPack or\n"
         "    buffer protocol. C- or F-contiguous input is read in place, other layouts are\n"
         "    copied once.\n"
         "p1 : (L1, 3) array of p0's dtype\n    Target cloud, metres.\n"
         "f0 : (L0, 3) array of p0's dtype\n    Predicted flow of p0, metres.\n"
         "c0 : (L0,) integer array\n    Cluster labels of p0; negative = unclustered.\n"
         "c1 : (L1,) integer array\n    Cluster labels of p1; negative = unclustered.\n" +
         options_table().doc() +
         "\nReturns\n-------\nResult\n"
         "    loss, its unweighted terms (rigid0, free0, rigid1, free1), grad = dloss/df0\n"
         "    (L0, 3), pseudo labels rigid0, free0 (L0, 3), the backward flow1, rigid1, free1\n"
         "    (L1, 3) and nn (L1,) (empty when not bidirectional) and timings; arrays of p0's\n"
         "    dtype (nn int32).\n"
         "\nRaises\n------\nTypeError\n"
         "    An argument that is not an (N, 3) float32/float64 array (labels: a 1-D integer\n"
         "    array), p0, p1 and f0 of different dtypes, an option of the wrong type.\n"
         "ValueError\n"
         "    A bad value (empty cloud, mismatched rows, NaN or inf, voting_step <= 0, k < 1,\n"
         "    ...); the message starts with the argument's name, also in the exception's\n"
         "    ``argument`` attribute.\n";
}

namespace {

template <class S>
PyResult compute_as(const CloudInputs& in, nb::handle c0, nb::handle c1,
                    const rvloss::Options& opt) {
  const Cloud<S> P0(in.p0), P1(in.p1), F0(in.f0);
  const Labels l0(c0, "c0"), l1(c1, "c1");
  rvloss::Result<S> r = translate([&] {
    nb::gil_scoped_release nogil;
    rvloss::Result<S> out = rvloss::compute(P0.map(), P1.map(), F0.map(), l0.map(), l1.map(), opt);
    check_finite_loss(out.loss);
    return out;
  });
  return wrap(std::move(r));
}

/// rvloss.terms_gradient(): the core's gradient of weighted loss terms.
template <class S>
nb::object terms_gradient_as(const Array& f0, const PyResult& r, const rvloss::LossTerms& g) {
  const Cloud<S> F0(f0), rigid0(import_array(r.rigid0, "rigid0")),
      free0(import_array(r.free0, "free0")), flow1(import_array(r.flow1, "flow1")),
      rigid1(import_array(r.rigid1, "rigid1")), free1(import_array(r.free1, "free1"));
  const Labels nn(r.nn, "nn");
  Eigen::MatrixX3d grad = translate([&] {
    nb::gil_scoped_release nogil;
    return rvloss::terms_gradient(F0.map(), rigid0.map(), free0.map(), flow1.map(), rigid1.map(),
                                  free1.map(), nn.map(), g);
  });
  return to_numpy(std::move(grad));
}

nb::object terms_gradient(nb::handle f0, const PyResult& r, double rigid0, double free0,
                          double rigid1, double free1) {
  const Array f = import_array(f0, "F0");
  const int bytes = cloud_bytes(f, "F0");
  const Array l = import_array(r.rigid0, "rigid0");
  if (bytes != cloud_bytes(l, "rigid0"))
    type_error("F0", "must have the result's dtype " + dtype_name(l) + ", got " + dtype_name(f));
  const bool backward = nb::len(r.nn) > 0;
  if (!backward && (rigid1 != 0 || free1 != 0))
    value_error(rigid1 != 0 ? "rigid1" : "free1",
                "the result has no backward terms (computed with bidirectional=False)");
  for (const auto& [name, w] : {std::pair<const char*, double>{"rigid0", rigid0},
                                {"free0", free0},
                                {"rigid1", rigid1},
                                {"free1", free1}})
    if (!std::isfinite(w)) value_error(name, "must be finite, got " + std::to_string(w));
  const rvloss::LossTerms g{rigid0, free0, rigid1, free1};
  return bytes == 4 ? terms_gradient_as<float>(f, r, g) : terms_gradient_as<double>(f, r, g);
}

PyResult compute(nb::handle p0, nb::handle p1, nb::handle f0, nb::handle c0, nb::handle c1,
                 const nb::kwargs& kwargs) {
  const CloudInputs in = read_clouds(p0, p1, f0);
  const rvloss::Options opt = options_table().read(kwargs, "compute");
  return in.bytes == 4 ? compute_as<float>(in, c0, c1, opt) : compute_as<double>(in, c0, c1, opt);
}

}  // namespace

void bind_compute(nb::module_& m) {
  const char* nd = "numpy.typing.NDArray[typing.Any]";
  auto array_prop = [&](const char* name) {
    return keep(std::string("def ") + name + "(self, /) -> " + nd);
  };
  nb::class_<PyResult>(m, "Result",
                       "What compute() returns. Arrays are numpy arrays of the inputs' dtype that\n"
                       "own the C++ buffers (column-major, i.e. F-ordered (N, 3)); nn is int32.")
      .def_ro("loss", &PyResult::loss, "loss0 + loss1 (loss0 alone when not bidirectional).")
      .def_ro("terms", &PyResult::terms,
              nb::for_getter(nb::sig("def terms(self, /) -> dict[str, float]")),
              "The unweighted terms, metres: rigid0 = mean |rigid0 - f0|, free0 = mean |free0 -\n"
              "f0| and, when bidirectional, rigid1, free1 likewise of flow1 (means summed\n"
              "pairwise, as numpy's). loss = rigid_weight (rigid0 + rigid1) + free_weight\n"
              "(free0 + free1) up to rounding.")
      .def_ro("grad", &PyResult::grad, nb::for_getter(nb::sig(array_prop("grad"))),
              "(L0, 3) dloss/df0.")
      .def_ro("rigid0", &PyResult::rigid0, nb::for_getter(nb::sig(array_prop("rigid0"))),
              "(L0, 3) rigid pseudo label T0'' of p0 (z = 0), metres.")
      .def_ro("free0", &PyResult::free0, nb::for_getter(nb::sig(array_prop("free0"))),
              "(L0, 3) free-form pseudo label F0'' of p0, metres.")
      .def_ro("flow1", &PyResult::flow1, nb::for_getter(nb::sig(array_prop("flow1"))),
              "(L1, 3) backward flow F1 = -f0[nn] (empty when not bidirectional).")
      .def_ro("rigid1", &PyResult::rigid1, nb::for_getter(nb::sig(array_prop("rigid1"))),
              "(L1, 3) rigid pseudo label T1'' of p1 (empty when not bidirectional).")
      .def_ro("free1", &PyResult::free1, nb::for_getter(nb::sig(array_prop("free1"))),
              "(L1, 3) free-form pseudo label F1'' of p1 (empty when not bidirectional).")
      .def_ro("nn", &PyResult::nn, nb::for_getter(nb::sig(array_prop("nn"))),
              "(L1,) int32: nn[j] = argmin_i |p1[j] - (p0[i] + f0[i])| (empty likewise).")
      .def_ro("timings", &PyResult::timings,
              nb::for_getter(nb::sig("def timings(self, /) -> dict[str, float]")),
              "Seconds per stage (trees, stage1, vote1, stage2, free, se2, backward_nn, loss,\n"
              "total)\n"
              "and nn_queries, the number of exact NN searches.")
      .def("__repr__", [](const PyResult& r) {
        return "Result(loss=" + std::string(nb::repr(nb::float_(r.loss)).c_str()) +
               ", L0=" + nb::repr(r.grad.attr("shape")[nb::int_(0)]).c_str() +
               ", L1=" + nb::repr(r.nn.attr("shape")[nb::int_(0)]).c_str() +
               ", dtype=" + nb::cast<std::string>(r.grad.attr("dtype").attr("name")) + ")";
      });

  m.def("terms_gradient", &terms_gradient, nb::arg("f0").none(), nb::arg("result"), nb::kw_only(),
        nb::arg("rigid0") = 0.0, nb::arg("free0") = 0.0, nb::arg("rigid1") = 0.0,
        nb::arg("free1") = 0.0,
        nb::sig("def terms_gradient(f0: numpy.typing.ArrayLike, result: Result, *, rigid0: float "
                "= 0.0, free0: float = 0.0, rigid1: float = 0.0, free1: float = 0.0) -> "
                "numpy.typing.NDArray[numpy.float64]"),
        "The gradient with respect to f0 of rigid0 * terms['rigid0'] + free0 * terms['free0'] +\n"
        "rigid1 * terms['rigid1'] + free1 * terms['free1'] of `result`, the compute() of flow f0\n"
        "(its pseudo labels held fixed), as an (L0, 3) float64 array. With the loss's weights\n"
        "(rigid_weight, free_weight, rigid_weight, free_weight) it equals result.grad; a zero\n"
        "weight leaves its term out. Releases the GIL.");

  const std::string sig = "def compute(" + args_sig({"p0", "p1", "f0", "c0", "c1"}) + ", *" +
                          options_table().signature() + ") -> Result";
  m.def("compute", &compute, nb::arg("p0").none(), nb::arg("p1").none(), nb::arg("f0").none(),
        nb::arg("c0").none(), nb::arg("c1").none(), nb::arg("options"), nb::sig(keep(sig)),
        keep("RVLoss of the predicted flow f0 of p0 towards p1, with its gradient and the\n"
             "pseudo labels of both directions. Releases the GIL.\n\n" +
             compute_doc()));
}

}  // namespace rvloss::python
