#pragma once
// Shared pieces of the fuzz targets (tests/fuzz/README.md): a reader that decodes values from
// the fuzzer's bytes, the matching writer that fuzz_seeds uses to encode seed inputs, and the
// entry function of every target. Each target is one entry function; built with libFuzzer
// (RVLOSS_LIBFUZZER) it becomes LLVMFuzzerTestOneInput, otherwise fuzz_replay runs it over the
// seed and regression corpora.

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

namespace rvloss_fuzz {

/// The entry functions, one per target (fuzz_<name>.cpp); each returns 0.
int npy_one(const std::uint8_t* data, std::size_t size);
int compute_one(const std::uint8_t* data, std::size_t size);
int cluster_one(const std::uint8_t* data, std::size_t size);

/// A broken invariant: prints it and aborts (a finding for libFuzzer, a failure for the replay).
[[noreturn]] inline void fail(const char* what, const std::string& detail = "") {
  std::fprintf(stderr, "rvloss fuzz: invariant broken: %s %s\n", what, detail.c_str());
  std::abort();
}

inline void expect(bool ok, const char* what, const std::string& detail = "") {
  if (!ok) fail(what, detail);
}

/// Values read one after another from the input; reads past the end give zeros.
class Reader {
 public:
  Reader(const std::uint8_t* data, std::size_t size) : data_(data), size_(size) {}
  bool empty() const { return pos_ >= size_; }
  std::uint8_t byte() { return pos_ < size_ ? data_[pos_++] : std::uint8_t{0}; }
  template <class T>
  T raw() {
    static_assert(std::is_trivially_copyable<T>::value, "raw() copies bytes");
    unsigned char b[sizeof(T)] = {};
    for (unsigned char& c : b) c = byte();
    T v;
    std::memcpy(&v, b, sizeof(T));
    return v;
  }
  /// A value in [0, n) (n >= 1) from one byte.
  std::size_t below(std::size_t n) { return byte() % n; }
  bool flag() { return byte() & 1u; }
  /// The bytes not read yet.
  std::string rest() {
    std::string s(reinterpret_cast<const char*>(data_) + std::min(pos_, size_),
                  size_ - std::min(pos_, size_));
    pos_ = size_;
    return s;
  }

 private:
  const std::uint8_t* data_;
  std::size_t size_;
  std::size_t pos_ = 0;
};

/// The encoder of Reader: fuzz_seeds writes seed inputs with it.
class Writer {
 public:
  Writer& byte(std::uint8_t b) {
    bytes.push_back(b);
    return *this;
  }
  template <class T>
  Writer& raw(const T& v) {
    unsigned char b[sizeof(T)];
    std::memcpy(b, &v, sizeof(T));
    for (unsigned char c : b) bytes.push_back(c);
    return *this;
  }
  std::vector<std::uint8_t> bytes;
};

/// `v` in `Scalar`, +-inf beyond its range (a plain cast would be undefined behaviour).
template <class Scalar>
Scalar to_scalar(double v) {
  const double m = static_cast<double>(std::numeric_limits<Scalar>::max());
  if (v > m) return std::numeric_limits<Scalar>::infinity();
  if (v < -m) return -std::numeric_limits<Scalar>::infinity();
  return static_cast<Scalar>(v);
}

/// Special values a coordinate can take: zeros, non-finite, the extremes of both types, the
/// library's limits (2^60 for float, 2^508 for double) and magnitudes of the findings.
inline const std::vector<double>& special_values() {
  static const std::vector<double> v = {
      0.0,
      -0.0,
      std::numeric_limits<double>::quiet_NaN(),
      std::numeric_limits<double>::infinity(),
      -std::numeric_limits<double>::infinity(),
      std::numeric_limits<double>::max(),
      -std::numeric_limits<double>::max(),
      std::numeric_limits<double>::denorm_min(),
      static_cast<double>(std::numeric_limits<float>::max()),
      static_cast<double>(std::numeric_limits<float>::denorm_min()),
      3e38,
      -3e38,
      std::ldexp(1.0, 60),
      std::ldexp(1.0, 61),
      std::ldexp(1.0, 508),
      std::ldexp(1.0, 509),
      2e154,
      1e308,
      -1e308,
      1e300,
      1e30,
      1e6,
      -1e6,
      8000.0,
      1e-30,
      0.005,
      0.01,
      1e-300};
  return v;
}

/// Byte code of a coordinate: 0..199 a grid value (c % 25 - 12) / 4 in [-3, 3] (exact in float,
/// so duplicates and ties are common), 200..227 the special value c - 200, 228..255 a raw
/// `Scalar` from the next bytes.
template <class Scalar>
Scalar coordinate(Reader& r) {
  const std::uint8_t c = r.byte();
  if (c < 200) return static_cast<Scalar>((c % 25) - 12) / 4;
  const auto& sp = special_values();
  if (static_cast<std::size_t>(c - 200) < sp.size()) return to_scalar<Scalar>(sp[c - 200u]);
  return r.raw<Scalar>();
}

/// The byte of grid value `v` (a multiple of 1/4 in [-3, 3]).
inline std::uint8_t grid_code(double v) {
  return static_cast<std::uint8_t>(std::lround(v * 4) + 12);
}

/// The byte of special value `v` (an entry of special_values()).
inline std::uint8_t special_code(double v) {
  const auto& sp = special_values();
  for (std::size_t i = 0; i < sp.size(); ++i)
    if (sp[i] == v || (std::isnan(v) && std::isnan(sp[i])))
      return static_cast<std::uint8_t>(200 + i);
  std::abort();
}

/// One entry of `table`, chosen by a byte.
template <class T>
T pick(Reader& r, const std::vector<T>& table) {
  return table[r.below(table.size())];
}

/// The byte that picks entry `v` of `table`.
template <class T>
std::uint8_t pick_code(const std::vector<T>& table, const T& v) {
  for (std::size_t i = 0; i < table.size(); ++i)
    if (table[i] == v) return static_cast<std::uint8_t>(i);
  std::abort();
}

/// Labels: mostly small (noise -1, -2 and clusters 0..4), sometimes the int extremes.
inline const std::vector<int>& label_values() {
  static const std::vector<int> v = {-1,
                                     0,
                                     1,
                                     2,
                                     3,
                                     4,
                                     -2,
                                     0,
                                     1,
                                     -1,
                                     2,
                                     7,
                                     std::numeric_limits<int>::max(),
                                     std::numeric_limits<int>::min(),
                                     std::numeric_limits<int>::max() - 1,
                                     1000000000};
  return v;
}

}  // namespace rvloss_fuzz
