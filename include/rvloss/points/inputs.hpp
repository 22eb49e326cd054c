#pragma once
/// \file points/inputs.hpp
/// The input checks of compute() and refine() (and of the CUDA backend's host calls): options,
/// clouds, labels and weights, each error naming its argument (docs/semantics.md "Errors").

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <limits>
#include <utility>

#include "rvloss/errors.hpp"
#include "rvloss/options.hpp"
#include "rvloss/points/checks.hpp"
#include "rvloss/points/traits.hpp"

namespace rvloss {
namespace detail {

/// Checks the options shared by compute() and refine().
inline void check_options(const Options& opt) {
  require(std::isfinite(opt.voting_step) && opt.voting_step > 0, "voting_step",
          "must be finite and > 0, got ", opt.voting_step);
  require(opt.k >= 1, "k", "must be >= 1, got ", opt.k);
  require(std::isfinite(opt.rigid_weight) && opt.rigid_weight >= 0, "rigid_weight",
          "must be finite and >= 0, got ", opt.rigid_weight);
  require(std::isfinite(opt.free_weight) && opt.free_weight >= 0, "free_weight",
          "must be finite and >= 0, got ", opt.free_weight);
  require(opt.num_threads >= 0, "num_threads", "must be >= 0, got ", opt.num_threads);
  require(opt.selection == Selection::votes || opt.selection == Selection::consistency, "selection",
          "must be Selection::votes or Selection::consistency, got ",
          static_cast<int>(opt.selection));
  require(opt.rigid_model == RigidModel::translation || opt.rigid_model == RigidModel::se2,
          "rigid_model", "must be RigidModel::translation or RigidModel::se2, got ",
          static_cast<int>(opt.rigid_model));
  require(std::isfinite(opt.yaw_step) && opt.yaw_step > 0 && opt.yaw_step <= 3.141592653589793,
          "yaw_step", "must be finite and in (0, pi], got ", opt.yaw_step);
  require(std::isfinite(opt.se2_gate) && opt.se2_gate > 0, "se2_gate",
          "must be finite and > 0, got ", opt.se2_gate);
  require(opt.se2_iterations >= 1, "se2_iterations", "must be >= 1, got ", opt.se2_iterations);
}

/// Checks the source side of a runoff vote: `P` non-empty and finite, `F` and `labels` of
/// matching length, both within coordinate_limit(). Returns the largest |coordinate| of `P`
/// and of `F`.
template <class CloudP, class CloudF>
std::pair<double, double> check_source(const CloudP& P, const char* p_name, const CloudF& F,
                                       const char* f_name,
                                       const Eigen::Ref<const Eigen::VectorXi>& labels,
                                       const char* c_name) {
  using Scalar = traits::scalar_t<CloudP>;
  require(traits::size(P) > 0, p_name, "is empty");
  const double p = check_cloud(P, p_name);
  check_magnitude<Scalar>(p, p_name);
  const double f = check_cloud(F, f_name, traits::size(P), p_name);
  check_magnitude<Scalar>(f, f_name);
  require(labels.size() == traits::size(P), c_name, "has ", labels.size(), " entries but ", p_name,
          " has ", traits::size(P), " rows");
  return {p, f};
}

/// Checks the inputs refine() takes: the options, `P0` with `F0` and `c0`, and `P1`. Returns
/// the clouds' magnitude: the largest |coordinate| of P0 and P1 plus that of F0 (make_plan
/// checks each step against the scalar type's spacing there).
template <class CloudP0, class CloudF0, class CloudP1>
double check_inputs(const Options& opt, const CloudP0& P0, const CloudF0& F0,
                    const Eigen::Ref<const Eigen::VectorXi>& c0, const CloudP1& P1) {
  check_options(opt);
  const auto [p0, f0] = check_source(P0, "P0", F0, "F0", c0, "c0");
  require(traits::size(P1) > 0, "P1", "is empty");
  const double p1 = check_cloud(P1, "P1");
  check_magnitude<traits::scalar_t<CloudP1>>(p1, "P1");
  return std::max(p0, p1) + f0;
}

/// Checks the inputs compute() takes: those of refine(), `c1` matching `P1`, and weights small
/// enough that the loss cannot overflow. Returns the clouds' magnitude.
template <class CloudP0, class CloudF0, class CloudP1>
double check_inputs(const Options& opt, const CloudP0& P0, const CloudF0& F0,
                    const Eigen::Ref<const Eigen::VectorXi>& c0, const CloudP1& P1,
                    const Eigen::Ref<const Eigen::VectorXi>& c1) {
  using Scalar = traits::scalar_t<CloudP0>;
  const double magnitude = check_inputs(opt, P0, F0, c0, P1);
  require(c1.size() == traits::size(P1), "c1", "has ", c1.size(), " entries but P1 has ",
          traits::size(P1), " rows");
  // Each point's term is at most (w_r + w_f) * 7 * magnitude, a gradient row (both directions)
  // 4 (w_r + w_f); the loss is summed in double and returned in Scalar.
  const double term = (opt.rigid_weight + opt.free_weight) * std::max(8 * magnitude, 4.0);
  const auto rows = static_cast<double>(std::max(traits::size(P0), traits::size(P1)));
  require(term <= static_cast<double>(std::numeric_limits<Scalar>::max()) &&
              term * rows <= std::numeric_limits<double>::max(),
          opt.rigid_weight >= opt.free_weight ? "rigid_weight" : "free_weight",
          "too large: with coordinates and flows up to ", magnitude, " m the loss would overflow ",
          scalar_name<Scalar>(),
          " (rigid_weight + free_weight = ", opt.rigid_weight + opt.free_weight, ")");
  return magnitude;
}

}  // namespace detail
}  // namespace rvloss
