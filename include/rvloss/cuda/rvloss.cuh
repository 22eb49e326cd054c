#pragma once
/// \file cuda/rvloss.cuh
/// The optional CUDA backend: rvloss::cuda::compute() and rvloss::cuda::refine() with the
/// semantics and outputs of the CPU compute() and refine() (docs/semantics.md), on device memory.
/// Not included by rvloss.hpp. Compile it with nvcc (GPU), or with a host compiler and
/// -DTHRUST_DEVICE_SYSTEM=THRUST_DEVICE_SYSTEM_OMP -fopenmp (the same code on the CPU's cores,
/// where device pointers are host pointers). Only the default policy (fixed voting step and k)
/// is supported; both Options::selection rules are, RigidModel::se2 is refused
/// (rvloss::invalid_argument "rigid_model").
///
/// Device entry points take row-major N x 3 float arrays and int32 labels (contiguous PyTorch
/// tensors of shape (N, 3) and (N,)), and write into caller-provided device buffers
/// (DeviceOutputs) or return owned ones (DeviceResult). Work is ordered on the DeviceWorkspace's
/// stream; the call returns once the outputs are enqueued (it waits on the stream a few times to
/// size intermediate buffers). The host overloads take the CPU's arguments and return the CPU's
/// Result<float> / RefineResult<float>.

#include <thrust/device_free.h>
#include <thrust/device_malloc.h>
#include <thrust/device_ptr.h>
#include <thrust/execution_policy.h>
#include <thrust/find.h>
#include <thrust/for_each.h>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/sequence.h>
#include <thrust/sort.h>
#include <Eigen/Core>
#include <chrono>
#include <cstdint>
#include <type_traits>
#include <utility>
#include <vector>

#include "rvloss/compute.hpp"
#include "rvloss/cuda/detail/config.cuh"
#include "rvloss/cuda/detail/grid.cuh"
#include "rvloss/cuda/detail/loss.cuh"
#include "rvloss/cuda/detail/memory.cuh"
#include "rvloss/cuda/detail/runoff.cuh"
#include "rvloss/errors.hpp"
#include "rvloss/options.hpp"
#include "rvloss/refine.hpp"
#include "rvloss/vote/votes.hpp"

namespace rvloss {
namespace cuda {

/// Inputs of the device entry points: device pointers; clouds are row-major N x 3 float, metres.
struct DeviceInputs {
  const float* P0 = nullptr;         ///< source, L0 x 3
  std::int64_t L0 = 0;               ///< rows of P0, F0, c0
  const float* P1 = nullptr;         ///< target, L1 x 3
  std::int64_t L1 = 0;               ///< rows of P1, c1
  const float* F0 = nullptr;         ///< predicted flow of P0, L0 x 3
  const std::int32_t* c0 = nullptr;  ///< cluster labels of P0 (L0), < 0 = singleton
  const std::int32_t* c1 = nullptr;  ///< cluster labels of P1 (L1); unused by refine()
};

/// Caller-owned device outputs of compute(). `loss` and `grad` are required; a null `terms` or
/// pseudo-label pointer means "not wanted". The backward pseudo labels are written only when
/// opt.bidirectional.
struct DeviceOutputs {
  float* loss = nullptr;       ///< 1 value: loss0 + loss1
  float* grad = nullptr;       ///< dloss/dF0, L0 x 3
  double* terms = nullptr;     ///< 4 values: rigid0, free0, rigid1, free1 (rvloss::LossTerms:
                               ///< unweighted means, metres; rigid1 = free1 = 0 when not
                               ///< bidirectional)
  float* rigid0 = nullptr;     ///< T0'', L0 x 3 (z = 0)
  float* free0 = nullptr;      ///< F0'', L0 x 3
  float* flow1 = nullptr;      ///< F1 = -F0[nn], L1 x 3
  float* rigid1 = nullptr;     ///< T1'', L1 x 3
  float* free1 = nullptr;      ///< F1'', L1 x 3
  std::int32_t* nn = nullptr;  ///< nn_j = argmin_i |P1_j - (P0_i + F0_i)|, L1
};

/// Caller-owned device outputs of refine(), both required.
struct DeviceRefineOutputs {
  float* rigid = nullptr;  ///< T'', L0 x 3 (z = 0)
  float* free = nullptr;   ///< F'', L0 x 3
};

/// An owned device array (not drawn from a DeviceWorkspace: it outlives the call).
template <class T>
class DeviceArray {
 public:
  DeviceArray() = default;
  explicit DeviceArray(std::size_t n)
      : n_(n), p_(n ? thrust::raw_pointer_cast(thrust::device_malloc<T>(n)) : nullptr) {}
  DeviceArray(DeviceArray&& o) noexcept : n_(o.n_), p_(o.p_) { o.p_ = nullptr, o.n_ = 0; }
  DeviceArray& operator=(DeviceArray&& o) noexcept {
    std::swap(n_, o.n_);
    std::swap(p_, o.p_);
    return *this;
  }
  DeviceArray(const DeviceArray&) = delete;
  DeviceArray& operator=(const DeviceArray&) = delete;
  ~DeviceArray() {
    try {
      if (p_) thrust::device_free(thrust::device_pointer_cast(p_));
    } catch (...) {  // as ~DeviceWorkspace: never terminate on a failed device
    }
  }
  T* data() const { return p_; }
  std::size_t size() const { return n_; }

 private:
  std::size_t n_ = 0;
  T* p_ = nullptr;
};

/// Device outputs of compute() owned by the result (shapes of DeviceOutputs; backward arrays
/// empty when not bidirectional).
struct DeviceResult {
  float loss = 0;   ///< on the host
  LossTerms terms;  ///< the unweighted terms of the loss, on the host
  DeviceArray<float> grad, rigid0, free0, flow1, rigid1, free1;
  DeviceArray<std::int32_t> nn;
};

/// Device outputs of refine() owned by the result.
struct DeviceRefineResult {
  DeviceArray<float> rigid, free;
};

namespace detail {

struct RowNotFinite {
  const float* p;
  RVLOSS_HD bool operator()(std::uint64_t i) const {
    for (std::uint64_t a = 0; a < 3; ++a)
      if (!(fsub(p[3 * i + a], p[3 * i + a]) == 0.0f)) return true;
    return false;
  }
};

/// Checks a device cloud: 1 <= n < 2^31 rows (`source_rows`), not null, finite.
inline void check_device_cloud(DeviceWorkspace& ws, const float* p, std::int64_t n,
                               const char* name, bool source_rows = true) {
  if (source_rows) {
    rvloss::detail::require(n > 0, name, "is empty");
    rvloss::detail::require(n < (std::int64_t{1} << 31), name, "too many points: ", n);
  }
  rvloss::detail::require(p != nullptr, name, "is a null pointer");
  const thrust::counting_iterator<std::uint64_t> first(0);
  const auto bad =
      thrust::find_if(policy(ws), first, first + static_cast<std::uint64_t>(n), RowNotFinite{p});
  rvloss::detail::require(bad == first + static_cast<std::uint64_t>(n), name,
                          "non-finite value in row ", *bad);
}

/// The backend computes the translation model only: RigidModel::se2 is refused, never ignored.
inline void check_rigid_model(const Options& opt) {
  rvloss::detail::require(opt.rigid_model == RigidModel::translation, "rigid_model",
                          "RigidModel::se2 is not supported by the CUDA backend (use the CPU "
                          "rvloss::compute() or refine())");
}

/// The key-range check of rvloss::make_plan for the fixed step, on device clouds.
inline void check_key_range(DeviceWorkspace& ws, const float* P0, std::int64_t L0, const float* P1,
                            std::int64_t L1, double step) {
  Buffer<float> x(ws, static_cast<std::uint64_t>(L0)), y(ws, static_cast<std::uint64_t>(L0)),
      z(ws, static_cast<std::uint64_t>(L0));
  const thrust::counting_iterator<std::uint64_t> first(0);
  thrust::for_each(policy(ws), first, first + static_cast<std::uint64_t>(L0),
                   SplitRows{P0, nullptr, x.get(), y.get(), z.get()});
  const Box b0 = bounding_box(ws, x.get(), y.get(), z.get(), static_cast<std::uint64_t>(L0));
  Buffer<float> x1(ws, static_cast<std::uint64_t>(L1)), y1(ws, static_cast<std::uint64_t>(L1)),
      z1(ws, static_cast<std::uint64_t>(L1));
  thrust::for_each(policy(ws), first, first + static_cast<std::uint64_t>(L1),
                   SplitRows{P1, nullptr, x1.get(), y1.get(), z1.get()});
  const Box b1 = bounding_box(ws, x1.get(), y1.get(), z1.get(), static_cast<std::uint64_t>(L1));
  double bound = -std::numeric_limits<double>::infinity();
  for (int a = 0; a < 2; ++a) {
    bound = std::max(bound, static_cast<double>(b1.hi[a]) - static_cast<double>(b0.lo[a]));
    bound = std::max(bound, static_cast<double>(b0.hi[a]) - static_cast<double>(b1.lo[a]));
  }
  rvloss::detail::require(bound / step + 0.5 <= max_bin_index, "voting_step",
                          "too small for the extent of the clouds: motions up to ", bound,
                          " m give bin indices beyond the 32-bit key range at step ", step);
}

/// Input checks of the device entry points (docs/semantics.md "Inputs that are errors", as far as
/// raw pointers allow: label arrays cannot be checked for length).
inline void check_inputs(DeviceWorkspace& ws, const DeviceInputs& in, const Options& opt,
                         bool backward) {
  rvloss::detail::check_options(opt);
  check_rigid_model(opt);
  check_device_cloud(ws, in.P0, in.L0, "P0");
  check_device_cloud(ws, in.F0, in.L0, "F0", false);
  rvloss::detail::require(in.c0 != nullptr, "c0", "is a null pointer");
  check_device_cloud(ws, in.P1, in.L1, "P1");
  if (backward) rvloss::detail::require(in.c1 != nullptr, "c1", "is a null pointer");
  check_key_range(ws, in.P0, in.L0, in.P1, in.L1, opt.voting_step);
}

/// out or, when out is null, a buffer of `n` floats from `ws` held by `hold`.
inline float* or_scratch(float* out, DeviceWorkspace& ws, std::uint64_t n, Buffer<float>& hold) {
  if (out) return out;
  hold = Buffer<float>(ws, n);
  return hold.get();
}

/// nn_j and F1_j = -F0[nn_j] for every row j of P1, against the grid over P0 + F0.
struct BackwardNN {
  GridView warped;
  const float* p1;
  const float* f0;
  std::int32_t* nn;
  float* flow1;
  RVLOSS_HD void operator()(std::uint64_t j) const {
    const std::uint32_t pos = warped.nearest(p1[3 * j], p1[3 * j + 1], p1[3 * j + 2]);
    const std::uint64_t i = warped.index[pos];
    nn[j] = static_cast<std::int32_t>(i);
    for (std::uint64_t a = 0; a < 3; ++a) flow1[3 * j + a] = -f0[3 * i + a];
  }
};

struct ToUnsigned {
  RVLOSS_HD std::uint32_t operator()(std::int32_t v) const { return static_cast<std::uint32_t>(v); }
};

}  // namespace detail

/// RVLoss of device inputs `in` (see DeviceInputs) into caller-owned `out`, ordered on
/// `ws.stream()`. Throws rvloss::invalid_argument on bad input (checked before any work).
inline void compute(const DeviceInputs& in, const DeviceOutputs& out, const Options& opt,
                    DeviceWorkspace& ws) {
  using namespace detail;
  check_inputs(ws, in, opt, opt.bidirectional);
  rvloss::detail::require(out.loss != nullptr, "loss", "is a null pointer");
  rvloss::detail::require(out.grad != nullptr, "grad", "is a null pointer");
  auto pol = policy(ws);
  const auto L0 = static_cast<std::uint32_t>(in.L0);
  const auto L1 = static_cast<std::uint32_t>(in.L1);
  const double step = opt.voting_step;
  const auto k = static_cast<std::uint32_t>(opt.k);
  const bool consistency = opt.selection == Selection::consistency;
  const thrust::counting_iterator<std::uint64_t> first(0);

  Buffer<float> hold_r0, hold_f0, hold_fl1, hold_r1, hold_f1;
  float* rigid0 = or_scratch(out.rigid0, ws, 3ull * L0, hold_r0);
  float* free0 = or_scratch(out.free0, ws, 3ull * L0, hold_f0);
  {
    const Grid g1(ws, in.P1, nullptr, L1);
    runoff(ws, in.P0, in.F0, in.c0, L0, g1.view(), step, k, rigid0, free0, consistency);
  }
  // With the terms wanted, each direction's per-point values are 3 arrays in one buffer (the
  // loss's, |F - T|, |F - FF|), summed by one block_sums() into 3 runs of partials.
  const std::uint64_t arrays = out.terms ? 3 : 1;
  Buffer<double> term0(ws, arrays * L0), grad0(ws, 3ull * L0),
      partial0(ws, arrays * sum_blocks(L0));
  thrust::for_each(pol, first, first + L0,
                   DirectionTerms{in.F0, rigid0, free0, opt.rigid_weight, opt.free_weight,
                                  1.0 / static_cast<double>(L0), term0.get(), grad0.get(),
                                  out.terms ? term0.get() + L0 : nullptr,
                                  out.terms ? term0.get() + 2ull * L0 : nullptr});
  block_sums(ws, term0.get(), L0, partial0.get(), arrays);

  Buffer<double> term1, grad1, partial1;
  Buffer<std::uint32_t> nn_sorted, j_sorted;
  Buffer<std::int32_t> hold_nn;
  if (opt.bidirectional) {
    std::int32_t* nn = out.nn;
    if (!nn) {
      hold_nn = Buffer<std::int32_t>(ws, L1);
      nn = hold_nn.get();
    }
    float* flow1 = or_scratch(out.flow1, ws, 3ull * L1, hold_fl1);
    float* rigid1 = or_scratch(out.rigid1, ws, 3ull * L1, hold_r1);
    float* free1 = or_scratch(out.free1, ws, 3ull * L1, hold_f1);
    {
      const Grid warped(ws, in.P0, in.F0, L0);
      RVLOSS_NN_STAGE("backward_nn");
      thrust::for_each(pol, first, first + L1, BackwardNN{warped.view(), in.P1, in.F0, nn, flow1});
    }
    {
      const Grid g0(ws, in.P0, nullptr, L0);
      runoff(ws, in.P1, flow1, in.c1, L1, g0.view(), step, k, rigid1, free1, consistency);
    }
    term1 = Buffer<double>(ws, arrays * L1);
    grad1 = Buffer<double>(ws, 3ull * L1);
    partial1 = Buffer<double>(ws, arrays * sum_blocks(L1));
    thrust::for_each(pol, first, first + L1,
                     DirectionTerms{flow1, rigid1, free1, opt.rigid_weight, opt.free_weight,
                                    1.0 / static_cast<double>(L1), term1.get(), grad1.get(),
                                    out.terms ? term1.get() + L1 : nullptr,
                                    out.terms ? term1.get() + 2ull * L1 : nullptr});
    block_sums(ws, term1.get(), L1, partial1.get(), arrays);
    nn_sorted = Buffer<std::uint32_t>(ws, L1);
    j_sorted = Buffer<std::uint32_t>(ws, L1);
    thrust::transform(pol, nn, nn + L1, nn_sorted.get(), ToUnsigned{});
    thrust::sequence(pol, j_sorted.get(), j_sorted.get() + L1);
    thrust::stable_sort_by_key(pol, nn_sorted.get(), nn_sorted.get() + L1, j_sorted.get());
  }
  const std::uint64_t l1 = opt.bidirectional ? L1 : 0;
  thrust::for_each(
      pol, first, first + L0,
      AssembleGradient{grad0.get(), nn_sorted.get(), j_sorted.get(), l1, grad1.get(), out.grad});
  thrust::for_each(
      pol, first, first + 1,
      FinishLoss{partial0.get(), sum_blocks(L0), 1.0 / static_cast<double>(L0), partial1.get(),
                 opt.bidirectional ? sum_blocks(L1) : 0, l1 ? 1.0 / static_cast<double>(L1) : 0.0,
                 out.loss, out.terms, static_cast<double>(L0), static_cast<double>(l1)});
}

/// As above, on `stream` with a DeviceWorkspace of its own (allocates on every call: keep a
/// DeviceWorkspace across calls instead in a training loop). Returns when the outputs are written.
inline void compute(const DeviceInputs& in, const DeviceOutputs& out, const Options& opt = {},
                    Stream stream = {}) {
  DeviceWorkspace ws(stream);
  compute(in, out, opt, ws);
  ws.synchronize();
}

/// RVLoss of device inputs `in` into device arrays owned by the result; returns when done.
inline DeviceResult compute(const DeviceInputs& in, const Options& opt, DeviceWorkspace& ws) {
  DeviceResult r;
  const auto L0 = static_cast<std::size_t>(in.L0 > 0 ? in.L0 : 0);
  const auto L1 = static_cast<std::size_t>(opt.bidirectional && in.L1 > 0 ? in.L1 : 0);
  DeviceArray<float> loss(1);
  detail::Buffer<double> terms(ws, 4);
  r.grad = DeviceArray<float>(3 * L0);
  r.rigid0 = DeviceArray<float>(3 * L0);
  r.free0 = DeviceArray<float>(3 * L0);
  r.flow1 = DeviceArray<float>(3 * L1);
  r.rigid1 = DeviceArray<float>(3 * L1);
  r.free1 = DeviceArray<float>(3 * L1);
  r.nn = DeviceArray<std::int32_t>(L1);
  DeviceOutputs out;
  out.loss = loss.data();
  out.grad = r.grad.data();
  out.terms = terms.get();
  out.rigid0 = r.rigid0.data();
  out.free0 = r.free0.data();
  out.flow1 = r.flow1.data();
  out.rigid1 = r.rigid1.data();
  out.free1 = r.free1.data();
  out.nn = r.nn.data();
  compute(in, out, opt, ws);
  r.loss = detail::read(ws, loss.data());
  double t[4];
  detail::to_host(ws, terms.get(), 4, t);
  r.terms = LossTerms{t[0], t[1], t[2], t[3]};
  return r;
}

/// As above with a DeviceWorkspace of its own on `stream`.
inline DeviceResult compute(const DeviceInputs& in, const Options& opt = {}, Stream stream = {}) {
  DeviceWorkspace ws(stream);
  return compute(in, opt, ws);
}

/// Runoff vote of device inputs `in` (c1 unused) into caller-owned `out`, ordered on
/// `ws.stream()`. Throws rvloss::invalid_argument on bad input.
inline void refine(const DeviceInputs& in, const DeviceRefineOutputs& out, const Options& opt,
                   DeviceWorkspace& ws) {
  using namespace detail;
  check_inputs(ws, in, opt, false);
  rvloss::detail::require(out.rigid != nullptr, "rigid", "is a null pointer");
  rvloss::detail::require(out.free != nullptr, "free", "is a null pointer");
  const Grid g1(ws, in.P1, nullptr, static_cast<std::uint64_t>(in.L1));
  runoff(ws, in.P0, in.F0, in.c0, static_cast<std::uint32_t>(in.L0), g1.view(), opt.voting_step,
         static_cast<std::uint32_t>(opt.k), out.rigid, out.free,
         opt.selection == Selection::consistency);
}

/// As above with a DeviceWorkspace of its own on `stream`; returns when the outputs are written.
inline void refine(const DeviceInputs& in, const DeviceRefineOutputs& out, const Options& opt = {},
                   Stream stream = {}) {
  DeviceWorkspace ws(stream);
  refine(in, out, opt, ws);
  ws.synchronize();
}

/// Runoff vote of device inputs `in` into device arrays owned by the result; returns when done.
inline DeviceRefineResult refine(const DeviceInputs& in, const Options& opt, DeviceWorkspace& ws) {
  DeviceRefineResult r;
  const auto L0 = static_cast<std::size_t>(in.L0 > 0 ? in.L0 : 0);
  r.rigid = DeviceArray<float>(3 * L0);
  r.free = DeviceArray<float>(3 * L0);
  refine(in, DeviceRefineOutputs{r.rigid.data(), r.free.data()}, opt, ws);
  ws.synchronize();
  return r;
}

/// As above with a DeviceWorkspace of its own on `stream`.
inline DeviceRefineResult refine(const DeviceInputs& in, const Options& opt = {},
                                 Stream stream = {}) {
  DeviceWorkspace ws(stream);
  return refine(in, opt, ws);
}

namespace detail {

/// Row-major float copy of a checked cloud.
template <class Cloud>
std::vector<float> pack_rows(const Cloud& cloud) {
  const Eigen::Index n = traits::size(cloud);
  std::vector<float> rows(static_cast<std::size_t>(3 * n));
  for (Eigen::Index i = 0; i < n; ++i) {
    const auto p = traits::point(cloud, i);
    for (Eigen::Index a = 0; a < 3; ++a) rows[static_cast<std::size_t>(3 * i + a)] = p[a];
  }
  return rows;
}

/// Uploads host data into a DeviceWorkspace buffer.
template <class T>
Buffer<T> upload(DeviceWorkspace& ws, const T* host, std::size_t n) {
  Buffer<T> b(ws, n);
  to_device(ws, host, n, b.get());
  return b;
}

/// Host clouds and labels copied into DeviceWorkspace buffers (with the host copies the transfers
/// read from), and the DeviceInputs that point at them.
struct Uploaded {
  std::vector<float> p0, p1, f0;
  std::vector<std::int32_t> l0, l1;
  Buffer<float> dp0, dp1, df0;
  Buffer<std::int32_t> dc0, dc1;
  DeviceInputs in;
};

/// Uploads `P0`, `P1`, `F0` (any float clouds with `traits`) and `c0`, `c1` (`c1` may be empty,
/// then `in.c1` is null, as refine() allows).
template <class CloudP0, class CloudP1, class CloudF0>
Uploaded upload_inputs(DeviceWorkspace& ws, const CloudP0& P0, const CloudP1& P1, const CloudF0& F0,
                       const Eigen::Ref<const Eigen::VectorXi>& c0,
                       const Eigen::Ref<const Eigen::VectorXi>& c1) {
  Uploaded u;
  u.p0 = pack_rows(P0);
  u.p1 = pack_rows(P1);
  u.f0 = pack_rows(F0);
  u.l0.assign(c0.data(), c0.data() + c0.size());
  u.l1.assign(c1.data(), c1.data() + c1.size());
  u.dp0 = upload(ws, u.p0.data(), u.p0.size());
  u.dp1 = upload(ws, u.p1.data(), u.p1.size());
  u.df0 = upload(ws, u.f0.data(), u.f0.size());
  u.dc0 = upload(ws, u.l0.data(), u.l0.size());
  u.dc1 = upload(ws, u.l1.data(), u.l1.size());
  u.in.P0 = u.dp0.get();
  u.in.L0 = traits::size(P0);
  u.in.P1 = u.dp1.get();
  u.in.L1 = traits::size(P1);
  u.in.F0 = u.df0.get();
  u.in.c0 = u.dc0.get();
  u.in.c1 = u.l1.empty() ? nullptr : u.dc1.get();
  return u;
}

/// Downloads a row-major n x 3 device array into an Eigen matrix.
inline Points<float> download_rows(DeviceWorkspace& ws, const float* device, std::size_t n) {
  Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> rows(static_cast<Eigen::Index>(n), 3);
  to_host(ws, device, 3 * n, rows.data());
  return rows;
}

template <class Cloud>
constexpr bool is_float_cloud() {
  return std::is_same<traits::scalar_t<Cloud>, float>::value;
}

}  // namespace detail

/// compute() with the CPU signature: host float clouds `P0` (#P0 x 3), `P1` (#P1 x 3), `F0`
/// (#P0 x 3) of any type with `traits`, labels `c0` and `c1`; copies in, runs on the device and
/// copies out. Same checks, messages and outputs as rvloss::compute().
template <class CloudP0, class CloudP1, class CloudF0>
Result<float> compute(const CloudP0& P0, const CloudP1& P1, const CloudF0& F0,
                      const Eigen::Ref<const Eigen::VectorXi>& c0,
                      const Eigen::Ref<const Eigen::VectorXi>& c1, const Options& opt = {},
                      Stream stream = {}) {
  static_assert(detail::is_float_cloud<CloudP0>() && detail::is_float_cloud<CloudP1>() &&
                    detail::is_float_cloud<CloudF0>(),
                "rvloss::cuda::compute: P0, P1 and F0 must be float clouds");
  const auto start = std::chrono::steady_clock::now();
  rvloss::detail::check_inputs(opt, P0, F0, c0, P1, c1);
  detail::check_rigid_model(opt);
  const auto L0 = static_cast<std::size_t>(traits::size(P0));
  const auto L1 = static_cast<std::size_t>(traits::size(P1));
  DeviceWorkspace ws(stream);
  const detail::Uploaded up = detail::upload_inputs(ws, P0, P1, F0, c0, c1);
  const DeviceResult d = compute(up.in, opt, ws);

  Result<float> r;
  r.loss = d.loss;
  r.terms = d.terms;
  r.grad = detail::download_rows(ws, d.grad.data(), L0);
  r.rigid0 = detail::download_rows(ws, d.rigid0.data(), L0);
  r.free0 = detail::download_rows(ws, d.free0.data(), L0);
  if (opt.bidirectional) {
    r.flow1 = detail::download_rows(ws, d.flow1.data(), L1);
    r.rigid1 = detail::download_rows(ws, d.rigid1.data(), L1);
    r.free1 = detail::download_rows(ws, d.free1.data(), L1);
    r.nn.resize(static_cast<Eigen::Index>(L1));
    std::vector<std::int32_t> nn(L1);
    detail::to_host(ws, d.nn.data(), L1, nn.data());
    for (std::size_t j = 0; j < L1; ++j) r.nn[static_cast<Eigen::Index>(j)] = nn[j];
  }
  r.timings.total = rvloss::detail::seconds_since(start);
  return r;
}

/// refine() with the CPU signature (host float clouds); copies in and out.
template <class CloudP0, class CloudP1, class CloudF0>
RefineResult<float> refine(const CloudP0& P0, const CloudP1& P1, const CloudF0& F0,
                           const Eigen::Ref<const Eigen::VectorXi>& c0, const Options& opt = {},
                           Stream stream = {}) {
  static_assert(detail::is_float_cloud<CloudP0>() && detail::is_float_cloud<CloudP1>() &&
                    detail::is_float_cloud<CloudF0>(),
                "rvloss::cuda::refine: P0, P1 and F0 must be float clouds");
  const auto start = std::chrono::steady_clock::now();
  rvloss::detail::check_inputs(opt, P0, F0, c0, P1);
  detail::check_rigid_model(opt);
  const auto L0 = static_cast<std::size_t>(traits::size(P0));
  DeviceWorkspace ws(stream);
  const detail::Uploaded up = detail::upload_inputs(ws, P0, P1, F0, c0, Eigen::VectorXi());
  const DeviceRefineResult d = refine(up.in, opt, ws);
  RefineResult<float> r;
  r.rigid = detail::download_rows(ws, d.rigid.data(), L0);
  r.free = detail::download_rows(ws, d.free.data(), L0);
  r.timings.total = rvloss::detail::seconds_since(start);
  return r;
}

}  // namespace cuda
}  // namespace rvloss
