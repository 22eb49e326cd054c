#pragma once
/// \file cuda/detail/loss.cuh
/// Loss, its unweighted terms and its gradient on the device, as loss.hpp and compute.hpp
/// compute them: per point in double, summed in fixed blocks in index order (the same value for
/// any thread count or schedule), and the backward gradient gathered per source point over its nn_j
/// = i in j order after a stable sort by nn (a deterministic scatter-add: no atomics).

#include <thrust/binary_search.h>
#include <thrust/execution_policy.h>
#include <thrust/for_each.h>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/sequence.h>
#include <thrust/sort.h>

#include <cmath>
#include <cstdint>

#include "rvloss/cuda/detail/config.cuh"
#include "rvloss/cuda/detail/keys.cuh"
#include "rvloss/cuda/detail/memory.cuh"

namespace rvloss {
namespace cuda {
namespace detail {

/// Values per block of the deterministic sums.
constexpr std::uint64_t kSumBlock = 2048;

/// Per point i of one direction: term[i] = w_r |F_i - T_i| + w_f |F_i - FF_i| and
/// grad[3 i ..] = inv_n (w_r u(F_i - T_i) + w_f u(F_i - FF_i)), in double; where `rigid_norm`
/// and `free_norm` are given (null = not wanted), also rigid_norm[i] = |F_i - T_i| and
/// free_norm[i] = |F_i - FF_i| (metres).
struct DirectionTerms {
  const float* f;
  const float* t;
  const float* ff;
  double w_r, w_f, inv_n;
  double* term;
  double* grad;
  double* rigid_norm;
  double* free_norm;
  RVLOSS_HD void operator()(std::uint64_t i) const {
    double dr[3], df[3];
    for (int a = 0; a < 3; ++a) {
      const double v = static_cast<double>(f[3 * i + static_cast<std::uint64_t>(a)]);
      dr[a] = dsub(v, static_cast<double>(t[3 * i + static_cast<std::uint64_t>(a)]));
      df[a] = dsub(v, static_cast<double>(ff[3 * i + static_cast<std::uint64_t>(a)]));
    }
    const double nr =
        ::sqrt(dadd(dadd(dmul(dr[0], dr[0]), dmul(dr[1], dr[1])), dmul(dr[2], dr[2])));
    const double nf =
        ::sqrt(dadd(dadd(dmul(df[0], df[0]), dmul(df[1], df[1])), dmul(df[2], df[2])));
    term[i] = dadd(dmul(w_r, nr), dmul(w_f, nf));
    if (rigid_norm) {
      rigid_norm[i] = nr;
      free_norm[i] = nf;
    }
    double g[3] = {0.0, 0.0, 0.0};
    if (nr > 0) {
      const double s = w_r / nr;
      for (int a = 0; a < 3; ++a) g[a] = dadd(g[a], dmul(s, dr[a]));
    }
    if (nf > 0) {
      const double s = w_f / nf;
      for (int a = 0; a < 3; ++a) g[a] = dadd(g[a], dmul(s, df[a]));
    }
    for (int a = 0; a < 3; ++a) grad[3 * i + static_cast<std::uint64_t>(a)] = dmul(inv_n, g[a]);
  }
};

inline std::uint64_t sum_blocks(std::uint64_t n) {
  return (n + kSumBlock - 1) / kSumBlock;
}

/// Block sums of `arrays` arrays of `n` values each, stored one after another in `v`:
/// partial[a * sum_blocks(n) + b] = sum of v[a * n + b * kSumBlock ..) in index order, within
/// array a.
struct BlockSum {
  const double* v;
  std::uint64_t n;
  std::uint64_t blocks;  ///< sum_blocks(n)
  double* partial;
  RVLOSS_HD void operator()(std::uint64_t t) const {
    const std::uint64_t a = t / blocks, b = t % blocks;
    const double* x = v + a * n;
    double s = 0;
    const std::uint64_t end = (b + 1) * kSumBlock < n ? (b + 1) * kSumBlock : n;
    for (std::uint64_t i = b * kSumBlock; i < end; ++i) s = dadd(s, x[i]);
    partial[t] = s;
  }
};

/// Sum of the block sums partial[0 .. blocks) in order.
RVLOSS_HD inline double sum_partials(const double* partial, std::uint64_t blocks) {
  double s = 0;
  for (std::uint64_t b = 0; b < blocks; ++b) s = dadd(s, partial[b]);
  return s;
}

/// loss = inv0 * sum(partial0) [+ inv1 * sum(partial1)], as float. Where `terms` is given, the
/// partials of each direction are those of block_sums() over 3 arrays (the per-point loss terms,
/// then |F - T|, then |F - FF|) and terms[0 .. 4) receives the unweighted means rigid0, free0,
/// rigid1, free1 (metres, double; sum / count, as the CPU's means; the backward ones 0 without
/// partial1).
struct FinishLoss {
  const double* partial0;
  std::uint64_t blocks0;
  double inv0;
  const double* partial1;
  std::uint64_t blocks1;
  double inv1;
  float* loss;
  double* terms;
  double count0, count1;  ///< rows of each direction (L0, L1), for `terms`
  RVLOSS_HD void operator()(std::uint64_t) const {
    double l = dmul(sum_partials(partial0, blocks0), inv0);
    if (blocks1 > 0) l = dadd(l, dmul(sum_partials(partial1, blocks1), inv1));
    *loss = static_cast<float>(l);
    if (!terms) return;
    terms[0] = sum_partials(partial0 + blocks0, blocks0) / count0;
    terms[1] = sum_partials(partial0 + 2 * blocks0, blocks0) / count0;
    terms[2] = blocks1 > 0 ? sum_partials(partial1 + blocks1, blocks1) / count1 : 0.0;
    terms[3] = blocks1 > 0 ? sum_partials(partial1 + 2 * blocks1, blocks1) / count1 : 0.0;
  }
};

/// Sums `arrays` arrays of `n` values each, stored one after another from `v`, into
/// arrays * sum_blocks(n) partial sums (see BlockSum).
inline void block_sums(DeviceWorkspace& ws, const double* v, std::uint64_t n, double* partial,
                       std::uint64_t arrays = 1) {
  const std::uint64_t blocks = sum_blocks(n);
  thrust::for_each(policy(ws), thrust::counting_iterator<std::uint64_t>(0),
                   thrust::counting_iterator<std::uint64_t>(arrays * blocks),
                   BlockSum{v, n, blocks, partial});
}

/// grad_i = g0_i - sum_{j : nn_j = i, in j order} g1_j, as float (row-major L0 x 3).
struct AssembleGradient {
  const double* g0;
  const std::uint32_t* nn_sorted;  ///< nn sorted ascending (stable), L1 entries
  const std::uint32_t* j_sorted;   ///< the j of each sorted entry
  std::uint64_t l1;                ///< 0 when not bidirectional
  const double* g1;
  float* grad;
  RVLOSS_HD void operator()(std::uint64_t i) const {
    double g[3] = {g0[3 * i], g0[3 * i + 1], g0[3 * i + 2]};
    const auto self = static_cast<std::uint32_t>(i);
    for (std::uint64_t s = lower_bound(nn_sorted, l1, self); s < l1 && nn_sorted[s] == self; ++s) {
      const std::uint64_t j = j_sorted[s];
      for (int a = 0; a < 3; ++a) g[a] = dsub(g[a], g1[3 * j + static_cast<std::uint64_t>(a)]);
    }
    for (int a = 0; a < 3; ++a)
      grad[3 * i + static_cast<std::uint64_t>(a)] = static_cast<float>(g[a]);
  }
};

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
