// Errors: rvloss::invalid_argument is a ValueError; the zero-copy debug hook.

#include "bindings.hpp"

namespace rvloss::python {

void bind_errors(nb::module_& m) {
  // translate() raises ValueError with the `argument` attribute; this catches any other.
  nb::register_exception_translator([](const std::exception_ptr& p, void*) {
    try {
      std::rethrow_exception(p);
    } catch (const rvloss::invalid_argument& e) {
      PyErr_SetString(PyExc_ValueError, e.what());
    }
  });
  m.def(
      "_input_copies", [] { return input_copies.load(); },
      "Number of inputs copied so far because they were neither C- nor F-contiguous int32/float\n"
      "arrays (a debug hook of the zero-copy tests).");
}

}  // namespace rvloss::python
