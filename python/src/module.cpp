// rvloss._core: the nanobind extension behind the rvloss package.

#include "bindings.hpp"

NB_MODULE(_core, m) {
  using namespace rvloss::python;
  m.doc() = "rvloss's C++ core (numpy in, numpy out); use it through the rvloss package.";
  bind_errors(m);
  bind_compute(m);
  bind_refine(m);
  bind_workspace(m);
  bind_clustering(m);
  bind_metrics(m);
  bind_options(m);
  bind_synthetic(m);
}
