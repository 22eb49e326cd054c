#pragma once
/// \file cuda/detail/keys.cuh
/// Vote keys on the device: the packing and quantization of vote/keys.hpp (one definition for
/// both backends) and the ranking and binary searches of votes.hpp, callable from kernels.

#include <cstdint>

#include "rvloss/cuda/detail/config.cuh"
#include "rvloss/vote/keys.hpp"

namespace rvloss {
namespace cuda {
namespace detail {

// The packing and quantization of the CPU backend (vote/keys.hpp), callable from kernels.
using rvloss::Key;
using rvloss::key_x;
using rvloss::key_y;
using rvloss::make_key;
using rvloss::quantize;

/// Quantized xy motion from source point (px, py) to target point (qx, qy).
RVLOSS_HD inline Key motion_key(float qx, float qy, float px, float py, double step) {
  return make_key(quantize(static_cast<double>(qx) - static_cast<double>(px), step),
                  quantize(static_cast<double>(qy) - static_cast<double>(py), step));
}

/// A bin's flow component ix * step in metres, as the CPU backend rounds it to float.
RVLOSS_HD inline float bin_flow(std::int32_t i, double step) {
  return static_cast<float>(static_cast<double>(i) * step);
}

/// True when bin (ka, ca) ranks before bin (kb, cb): more votes, then smaller key.
RVLOSS_HD inline bool ranks_before(Key ka, std::uint32_t ca, Key kb, std::uint32_t cb) {
  return ca != cb ? ca > cb : ka < kb;
}

/// First position in sorted [first, first + n) whose value is not below `v`.
template <class T>
RVLOSS_HD std::uint64_t lower_bound(const T* first, std::uint64_t n, T v) {
  std::uint64_t lo = 0;
  while (n > 0) {
    const std::uint64_t half = n / 2;
    if (first[lo + half] < v) {
      lo += half + 1;
      n -= half + 1;
    } else {
      n = half;
    }
  }
  return lo;
}

/// First position in sorted [first, first + n) whose value is above `v`.
template <class T>
RVLOSS_HD std::uint64_t upper_bound(const T* first, std::uint64_t n, T v) {
  std::uint64_t lo = 0;
  while (n > 0) {
    const std::uint64_t half = n / 2;
    if (!(v < first[lo + half])) {
      lo += half + 1;
      n -= half + 1;
    } else {
      n = half;
    }
  }
  return lo;
}

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
