#pragma once
// Comparisons of rvloss::Result values shared by the tests.

#include <doctest/doctest.h>

namespace results {

/// Whether two results hold the same pseudo labels and backward NN indices.
template <class R>
bool same_labels(const R& a, const R& b) {
  return a.rigid0 == b.rigid0 && a.free0 == b.free0 && a.rigid1 == b.rigid1 && a.free1 == b.free1 &&
         a.nn == b.nn;
}

/// Checks that two results are identical to the bit, field by field.
template <class R>
void check_identical(const R& a, const R& b) {
  CHECK(a.loss == b.loss);
  CHECK(a.grad == b.grad);
  CHECK(a.flow1 == b.flow1);
  CHECK(a.rigid0 == b.rigid0);
  CHECK(a.free0 == b.free0);
  CHECK(a.rigid1 == b.rigid1);
  CHECK(a.free1 == b.free1);
  CHECK(a.nn == b.nn);
}

}  // namespace results
