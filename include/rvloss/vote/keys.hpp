#pragma once
/// \file vote/keys.hpp
/// Vote keys, one definition for the CPU backend and the CUDA backend's kernels: a quantized
/// (dx, dy) motion packed into a `Key` whose unsigned order equals the lexicographic order of
/// the signed pair (ix, iy).

#include <cstdint>
#include <limits>

#include "rvloss/util/host_device.hpp"

namespace rvloss {

using Key = std::uint64_t;

/// Packs bin indices (ix, iy) into a key ordered like (ix, iy) lexicographically.
RVLOSS_HD constexpr Key make_key(std::int32_t ix, std::int32_t iy) {
  return (Key{static_cast<std::uint32_t>(ix) ^ 0x80000000u} << 32) |
         Key{static_cast<std::uint32_t>(iy) ^ 0x80000000u};
}
RVLOSS_HD constexpr std::int32_t key_x(Key k) {
  return static_cast<std::int32_t>(static_cast<std::uint32_t>(k >> 32) ^ 0x80000000u);
}
RVLOSS_HD constexpr std::int32_t key_y(Key k) {
  return static_cast<std::int32_t>(static_cast<std::uint32_t>(k) ^ 0x80000000u);
}
/// The key of the bin (ix + dx, iy + dy); the caller keeps indices inside the key range.
RVLOSS_HD constexpr Key shift_key(Key k, std::int32_t dx, std::int32_t dy) {
  return make_key(key_x(k) + dx, key_y(k) + dy);
}

/// Largest |bin index| allowed, so that bins two cells away (3 x 3 windows of 3 x 3 windows)
/// are keys too.
constexpr double max_bin_index = static_cast<double>(std::numeric_limits<std::int32_t>::max() - 2);

/// Bin index of a motion component `d` (metres) for bin size `step`: floor(d / step + 0.5).
/// The caller keeps |d / step| inside the key range (see make_plan).
RVLOSS_HD inline std::int32_t quantize(double d, double step) {
  const double v = d / step + 0.5;
  const auto i = static_cast<std::int64_t>(v);  // truncation; floor is one less below zero
  return static_cast<std::int32_t>(static_cast<double>(i) > v ? i - 1 : i);
}

}  // namespace rvloss
