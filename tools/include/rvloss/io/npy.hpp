#pragma once
/// \file io/npy.hpp
/// Reading and writing NumPy `.npy` files (format versions 1.0, 2.0 and 3.0).
///
/// Supported element types: `<f4`, `<f8`, `<i4`, `|u1`, `|b1`. For multi-byte types the byte-order
/// character may be `<` or `=` (the host is little-endian); for single-byte types any of `|<=>` is
/// accepted. Big-endian data, Fortran order and other dtypes are rejected with `npy::error`.
/// Files written by `save` are byte-identical to what `numpy.save` writes for the same array.

#include <Eigen/Core>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>
#include <fstream>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <vector>

#if defined(__BYTE_ORDER__) && defined(__ORDER_LITTLE_ENDIAN__)
static_assert(__BYTE_ORDER__ == __ORDER_LITTLE_ENDIAN__,
              "rvloss/io/npy.hpp needs a little-endian host");
#endif

namespace rvloss {
namespace npy {

/// Raised for any failure to read or write a `.npy` file; the message names the path and reason.
class error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

/// Element type of an array: float32, float64, int32, uint8, bool.
enum class DType { f32, f64, i32, u8, b1 };

/// Size of one element in bytes.
inline std::size_t itemsize(DType t) {
  switch (t) {
    case DType::f32:
    case DType::i32:
      return 4;
    case DType::f64:
      return 8;
    case DType::u8:
    case DType::b1:
      return 1;
  }
  throw error("rvloss::npy: invalid DType");
}

/// NumPy name of a dtype ("float32", "float64", "int32", "uint8", "bool").
inline const char* dtype_name(DType t) {
  switch (t) {
    case DType::f32:
      return "float32";
    case DType::f64:
      return "float64";
    case DType::i32:
      return "int32";
    case DType::u8:
      return "uint8";
    case DType::b1:
      return "bool";
  }
  return "invalid";
}

/// NumPy `descr` string written to headers ("<f4", "<f8", "<i4", "|u1", "|b1").
inline const char* dtype_descr(DType t) {
  switch (t) {
    case DType::f32:
      return "<f4";
    case DType::f64:
      return "<f8";
    case DType::i32:
      return "<i4";
    case DType::u8:
      return "|u1";
    case DType::b1:
      return "|b1";
  }
  return "invalid";
}

namespace detail {

inline std::string where(const std::string& path) {
  return "rvloss::npy: " + path + ": ";
}

[[noreturn]] inline void fail(const std::string& path, const std::string& reason) {
  throw error(where(path) + reason);
}

inline void check_host_little_endian() {
  const std::uint16_t probe = 1;
  unsigned char first = 0;
  std::memcpy(&first, &probe, 1);
  if (first != 1) throw error("rvloss::npy: host is not little-endian");
}

/// Product of `shape`, or false on overflow.
inline bool element_count(const std::vector<std::size_t>& shape, std::size_t& count) {
  count = 1;
  for (std::size_t d : shape) {
    if (d != 0 && count > std::numeric_limits<std::size_t>::max() / d) return false;
    count *= d;
  }
  return true;
}

inline std::string shape_repr(const std::vector<std::size_t>& shape) {
  std::string s = "(";
  for (std::size_t i = 0; i < shape.size(); ++i) {
    if (i > 0) s += ", ";
    s += std::to_string(shape[i]);
  }
  if (shape.size() == 1) s += ",";
  return s + ")";
}

struct Header {
  DType dtype = DType::f32;
  std::vector<std::size_t> shape;
};

/// Parser for the header dict literal, e.g. `{'descr': '<f4', 'fortran_order': False,
/// 'shape': (2, 3), }`. Accepts keys in any order, either quote style, arbitrary whitespace
/// and trailing commas; rejects everything else.
class HeaderParser {
 public:
  HeaderParser(const std::string& text, const std::string& path) : s_(text), path_(path) {}

  Header parse() {
    Header h;
    bool have_descr = false, have_order = false, have_shape = false;
    skip_ws();
    expect('{');
    skip_ws();
    while (peek() != '}') {
      const std::string key = parse_string();
      skip_ws();
      expect(':');
      skip_ws();
      if (key == "descr") {
        if (have_descr) bad("duplicate key 'descr'");
        have_descr = true;
        if (peek() == '[') fail(path_, "unsupported dtype: structured arrays are not supported");
        h.dtype = parse_descr(parse_string());
      } else if (key == "fortran_order") {
        if (have_order) bad("duplicate key 'fortran_order'");
        have_order = true;
        if (parse_bool()) fail(path_, "fortran_order=True is not supported (save in C order)");
      } else if (key == "shape") {
        if (have_shape) bad("duplicate key 'shape'");
        have_shape = true;
        h.shape = parse_shape();
      } else {
        bad("unexpected key '" + key + "'");
      }
      skip_ws();
      if (peek() == ',') {
        ++pos_;
        skip_ws();
      } else if (peek() != '}') {
        bad("expected ',' or '}'");
      }
    }
    ++pos_;
    skip_ws();
    if (pos_ != s_.size()) bad("unexpected text after '}'");
    if (!have_descr) bad("missing key 'descr'");
    if (!have_order) bad("missing key 'fortran_order'");
    if (!have_shape) bad("missing key 'shape'");
    return h;
  }

 private:
  [[noreturn]] void bad(const std::string& what) const {
    fail(path_, "malformed header (" + what + " at offset " + std::to_string(pos_) + ")");
  }

  int peek() const { return pos_ < s_.size() ? static_cast<unsigned char>(s_[pos_]) : -1; }

  void skip_ws() {
    while (pos_ < s_.size() &&
           (s_[pos_] == ' ' || s_[pos_] == '\t' || s_[pos_] == '\n' || s_[pos_] == '\r')) {
      ++pos_;
    }
  }

  void expect(char c) {
    if (peek() != static_cast<unsigned char>(c)) bad(std::string("expected '") + c + "'");
    ++pos_;
  }

  std::string parse_string() {
    const int q = peek();
    if (q != '\'' && q != '"') bad("expected a string");
    ++pos_;
    const std::size_t start = pos_;
    while (pos_ < s_.size() && static_cast<unsigned char>(s_[pos_]) != q) {
      if (s_[pos_] == '\\' || s_[pos_] == '\n') bad("unsupported character in string");
      ++pos_;
    }
    if (pos_ >= s_.size()) bad("unterminated string");
    return s_.substr(start, pos_++ - start);
  }

  bool parse_bool() {
    if (s_.compare(pos_, 4, "True") == 0) {
      pos_ += 4;
      return true;
    }
    if (s_.compare(pos_, 5, "False") == 0) {
      pos_ += 5;
      return false;
    }
    bad("expected True or False");
  }

  std::size_t parse_dim() {
    if (peek() < '0' || peek() > '9') bad("expected a non-negative integer");
    std::size_t v = 0;
    while (peek() >= '0' && peek() <= '9') {
      const auto digit = static_cast<std::size_t>(peek() - '0');
      if (v > (std::numeric_limits<std::size_t>::max() - digit) / 10) {
        fail(path_, "element count overflow (dimension too large)");
      }
      v = v * 10 + digit;
      ++pos_;
    }
    if (peek() == 'L' || peek() == 'l') ++pos_;  // Python 2 long suffix
    return v;
  }

  std::vector<std::size_t> parse_shape() {
    std::vector<std::size_t> shape;
    expect('(');
    skip_ws();
    bool comma_after_last = false;
    while (peek() != ')') {
      shape.push_back(parse_dim());
      skip_ws();
      comma_after_last = false;
      if (peek() == ',') {
        ++pos_;
        skip_ws();
        comma_after_last = true;
      } else if (peek() != ')') {
        bad("expected ',' or ')' in shape");
      }
    }
    if (shape.size() == 1 && !comma_after_last) bad("shape '(n)' is not a tuple, use '(n,)'");
    ++pos_;
    return shape;
  }

  DType parse_descr(const std::string& d) const {
    const std::string quoted = "'" + d + "'";
    std::string order = "=", code = d;
    if (!d.empty() && (d[0] == '<' || d[0] == '>' || d[0] == '=' || d[0] == '|')) {
      order = d.substr(0, 1);
      code = d.substr(1);
    }
    DType t;
    if (code == "f4") {
      t = DType::f32;
    } else if (code == "f8") {
      t = DType::f64;
    } else if (code == "i4") {
      t = DType::i32;
    } else if (code == "u1" || code == "B") {
      t = DType::u8;
    } else if (code == "b1" || code == "?") {
      t = DType::b1;
    } else {
      fail(path_,
           "unsupported dtype " + quoted + " (supported: '<f4', '<f8', '<i4', '|u1', '|b1')");
    }
    if (itemsize(t) > 1) {
      if (order == ">") fail(path_, "big-endian not supported (dtype " + quoted + ")");
      if (order == "|") fail(path_, "unsupported dtype " + quoted + " (byte order '|' is invalid)");
    }
    return t;
  }

  const std::string& s_;
  const std::string& path_;
  std::size_t pos_ = 0;
};

inline std::uint32_t read_u32le(const unsigned char* p) {
  return static_cast<std::uint32_t>(p[0]) | (static_cast<std::uint32_t>(p[1]) << 8) |
         (static_cast<std::uint32_t>(p[2]) << 16) | (static_cast<std::uint32_t>(p[3]) << 24);
}

template <class T>
struct dtype_of {
  static constexpr bool supported = false;
};
template <DType T>
struct dtype_is {
  static constexpr bool supported = true;
  static constexpr DType value = T;
};
template <>
struct dtype_of<float> : dtype_is<DType::f32> {};
template <>
struct dtype_of<double> : dtype_is<DType::f64> {};
template <>
struct dtype_of<std::int32_t> : dtype_is<DType::i32> {};
template <>
struct dtype_of<std::uint8_t> : dtype_is<DType::u8> {};
template <>
struct dtype_of<bool> : dtype_is<DType::b1> {};

template <class T>
T read_raw(const unsigned char* p) {
  T v;
  std::memcpy(&v, p, sizeof(T));
  return v;
}

/// Converts `v` to `To`; integer targets accept only exactly representable values, floating
/// targets any value within their range (NaN and infinities included).
template <class To, class From>
To convert_value(From v, std::size_t index, const std::string& path) {
  if constexpr (std::is_floating_point<To>::value) {
    if constexpr (std::is_floating_point<From>::value && sizeof(From) > sizeof(To)) {
      if (std::isfinite(v) && std::abs(v) > static_cast<From>(std::numeric_limits<To>::max()))
        fail(path, "value " + std::to_string(v) + " at element " + std::to_string(index) +
                       " is out of the range of the requested floating-point type");
    }
    return static_cast<To>(v);
  } else {
    bool ok;
    if constexpr (std::is_floating_point<From>::value) {
      const double x = static_cast<double>(v);
      const int digits = std::numeric_limits<To>::digits;
      const double hi = std::ldexp(1.0, digits);
      const double lo = std::numeric_limits<To>::is_signed ? -hi : 0.0;
      ok = std::isfinite(x) && x == std::trunc(x) && x >= lo && x < hi;
    } else {
      const auto x = static_cast<long long>(v);
      if (x < 0) {
        ok = std::numeric_limits<To>::is_signed &&
             x >= static_cast<long long>(std::numeric_limits<To>::min());
      } else {
        ok = static_cast<unsigned long long>(x) <=
             static_cast<unsigned long long>(std::numeric_limits<To>::max());
      }
    }
    if (!ok) {
      fail(path, "value " + std::to_string(v) + " at element " + std::to_string(index) +
                     " is not exactly representable in the requested integer type");
    }
    return static_cast<To>(v);
  }
}

/// Converts the `n` elements in `bytes` (of dtype `t`) to `To`, writing them to `out`.
template <class To>
void convert_all(const std::vector<unsigned char>& bytes, DType t, std::size_t n, To* out,
                 const std::string& path) {
  const unsigned char* p = bytes.data();
  switch (t) {
    case DType::f32:
      for (std::size_t i = 0; i < n; ++i) {
        out[i] = convert_value<To>(read_raw<float>(p + 4 * i), i, path);
      }
      return;
    case DType::f64:
      for (std::size_t i = 0; i < n; ++i) {
        out[i] = convert_value<To>(read_raw<double>(p + 8 * i), i, path);
      }
      return;
    case DType::i32:
      for (std::size_t i = 0; i < n; ++i) {
        out[i] = convert_value<To>(read_raw<std::int32_t>(p + 4 * i), i, path);
      }
      return;
    case DType::u8:
      for (std::size_t i = 0; i < n; ++i) out[i] = convert_value<To>(p[i], i, path);
      return;
    case DType::b1:
      for (std::size_t i = 0; i < n; ++i) {
        out[i] = convert_value<To>(static_cast<int>(p[i] != 0), i, path);
      }
      return;
  }
}

inline Eigen::Index to_index(std::size_t v, const std::string& path) {
  if (v > static_cast<std::size_t>(std::numeric_limits<Eigen::Index>::max())) {
    fail(path, "element count overflow (dimension exceeds Eigen::Index)");
  }
  return static_cast<Eigen::Index>(v);
}

}  // namespace detail

/// A loaded array: dtype, shape and raw little-endian element bytes in C order.
/// An empty `shape` is a scalar (one element).
struct Array {
  DType dtype = DType::f32;
  std::vector<std::size_t> shape;
  std::vector<unsigned char> bytes;

  /// Number of elements (product of `shape`; 1 for a scalar). Throws `npy::error` on overflow.
  std::size_t size() const {
    std::size_t n = 0;
    if (!detail::element_count(shape, n)) throw error("rvloss::npy: element count overflow");
    return n;
  }
};

/// Reads a `.npy` file. Throws `npy::error` naming `path` and the reason on any problem:
/// missing file, bad magic, unsupported version, truncated or malformed header, unsupported
/// dtype, big-endian data, Fortran order, element count overflow or truncated data.
inline Array load(const std::string& path) {
  detail::check_host_little_endian();
  std::ifstream in(path, std::ios::binary);
  if (!in) detail::fail(path, "cannot open file for reading");
  in.seekg(0, std::ios::end);
  const std::streamoff end = in.tellg();
  in.seekg(0, std::ios::beg);
  if (end < 0 || !in) detail::fail(path, "cannot determine file size");
  const auto file_size = static_cast<std::uint64_t>(end);

  unsigned char pre[12] = {};
  const std::size_t pre_have = file_size < 12 ? static_cast<std::size_t>(file_size) : 12;
  in.read(reinterpret_cast<char*>(pre), static_cast<std::streamsize>(pre_have));
  if (static_cast<std::size_t>(in.gcount()) != pre_have)
    detail::fail(path, "cannot read file (not a regular file?)");
  static const unsigned char magic[6] = {0x93, 'N', 'U', 'M', 'P', 'Y'};
  if (pre_have < 6 || std::memcmp(pre, magic, 6) != 0) {
    detail::fail(path, "bad magic (not a .npy file)");
  }
  if (pre_have < 8) detail::fail(path, "truncated header");
  const unsigned major = pre[6], minor = pre[7];
  std::size_t len_bytes;
  if (major == 1 && minor == 0) {
    len_bytes = 2;
  } else if ((major == 2 || major == 3) && minor == 0) {
    len_bytes = 4;
  } else {
    detail::fail(
        path, "unsupported format version " + std::to_string(major) + "." + std::to_string(minor));
  }
  if (pre_have < 8 + len_bytes) detail::fail(path, "truncated header");
  const std::uint64_t header_len = len_bytes == 2
                                       ? static_cast<std::uint64_t>(pre[8] | (pre[9] << 8))
                                       : static_cast<std::uint64_t>(detail::read_u32le(pre + 8));
  const std::uint64_t data_offset = 8 + len_bytes + header_len;
  if (data_offset > file_size) detail::fail(path, "truncated header");

  std::string text(static_cast<std::size_t>(header_len), '\0');
  in.seekg(static_cast<std::streamoff>(8 + len_bytes), std::ios::beg);
  in.read(&text[0], static_cast<std::streamsize>(header_len));
  if (!in || static_cast<std::uint64_t>(in.gcount()) != header_len) {
    detail::fail(path, "truncated header");
  }
  const detail::Header h = detail::HeaderParser(text, path).parse();

  Array a;
  a.dtype = h.dtype;
  a.shape = h.shape;
  std::size_t count = 0;
  if (!detail::element_count(a.shape, count) ||
      count > std::numeric_limits<std::size_t>::max() / itemsize(a.dtype)) {
    detail::fail(path, "element count overflow for shape " + detail::shape_repr(a.shape));
  }
  const std::size_t nbytes = count * itemsize(a.dtype);
  const std::uint64_t available = file_size - data_offset;
  if (static_cast<std::uint64_t>(nbytes) > available) {
    detail::fail(path, "truncated data (shape " + detail::shape_repr(a.shape) + " needs " +
                           std::to_string(nbytes) + " bytes, file has " +
                           std::to_string(available) + ")");
  }
  a.bytes.resize(nbytes);
  if (nbytes > 0) {
    in.read(reinterpret_cast<char*>(a.bytes.data()), static_cast<std::streamsize>(nbytes));
    if (static_cast<std::size_t>(in.gcount()) != nbytes) detail::fail(path, "truncated data");
  }
  return a;
}

/// Writes `a` as a `.npy` file, byte-identical to `numpy.save` (version 1.0, or 2.0 when the
/// header needs more than 64 KiB; data starts at a multiple of 64 bytes). Throws `npy::error`
/// when `a.bytes.size()` does not match the shape and dtype, or when the file cannot be written.
inline void save(const std::string& path, const Array& a) {
  detail::check_host_little_endian();
  std::size_t count = 0;
  if (!detail::element_count(a.shape, count) ||
      count > std::numeric_limits<std::size_t>::max() / itemsize(a.dtype)) {
    detail::fail(path, "element count overflow for shape " + detail::shape_repr(a.shape));
  }
  if (a.bytes.size() != count * itemsize(a.dtype)) {
    detail::fail(path, "Array has " + std::to_string(a.bytes.size()) + " bytes but shape " +
                           detail::shape_repr(a.shape) + " of " + dtype_name(a.dtype) + " needs " +
                           std::to_string(count * itemsize(a.dtype)));
  }
  std::string dict = std::string("{'descr': '") + dtype_descr(a.dtype) +
                     "', 'fortran_order': False, 'shape': " + detail::shape_repr(a.shape) + ", }";
  if (!a.shape.empty()) {  // numpy's spare room for growing the first axis in place
    const std::size_t digits = std::to_string(a.shape[0]).size();
    if (digits < 21) dict.append(21 - digits, ' ');
  }
  std::string prefix = "\x93NUMPY";
  std::size_t len_bytes = 2;
  std::size_t total = 6 + 2 + len_bytes + dict.size() + 1;
  std::size_t pad = 64 - total % 64;
  if (dict.size() + 1 + pad > 0xFFFF) {
    len_bytes = 4;
    total = 6 + 2 + len_bytes + dict.size() + 1;
    pad = 64 - total % 64;
  }
  const std::size_t header_len = dict.size() + pad + 1;
  if (header_len > 0xFFFFFFFFu) detail::fail(path, "header too large");
  prefix += len_bytes == 2 ? '\x01' : '\x02';
  prefix += '\0';
  for (std::size_t i = 0; i < len_bytes; ++i) {
    prefix += static_cast<char>((header_len >> (8 * i)) & 0xFF);
  }
  dict.append(pad, ' ');
  dict += '\n';

  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) detail::fail(path, "cannot open file for writing");
  out.write(prefix.data(), static_cast<std::streamsize>(prefix.size()));
  out.write(dict.data(), static_cast<std::streamsize>(dict.size()));
  if (!a.bytes.empty()) {
    out.write(reinterpret_cast<const char*>(a.bytes.data()),
              static_cast<std::streamsize>(a.bytes.size()));
  }
  out.close();
  if (!out) detail::fail(path, "write failed");
}

/// Loads a 2-D array as a row-major `(N, cols)` matrix, converting any supported dtype to
/// `Scalar`. A 1-D array of length N loads as `(N, 1)`. `cols >= 0` requires exactly that many
/// columns; `cols == -1` accepts any. Integer `Scalar`s accept only exactly representable values;
/// float64 values beyond the float range are an error for `float` (NaN and infinities pass).
template <class Scalar>
Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> load_matrix(
    const std::string& path, Eigen::Index cols = -1) {
  static_assert(std::is_arithmetic<Scalar>::value && !std::is_same<Scalar, bool>::value,
                "load_matrix needs a non-bool arithmetic Scalar");
  if (cols < -1) detail::fail(path, "invalid cols " + std::to_string(cols) + " (use -1 for any)");
  const Array a = load(path);
  if (a.shape.size() != 1 && a.shape.size() != 2) {
    detail::fail(path, "expected a 2-D array, got shape " + detail::shape_repr(a.shape));
  }
  const Eigen::Index r = detail::to_index(a.shape[0], path);
  const Eigen::Index c = a.shape.size() == 2 ? detail::to_index(a.shape[1], path) : 1;
  if (cols >= 0 && c != cols) {
    detail::fail(path, "shape mismatch: expected (N, " + std::to_string(cols) + "), got " +
                           detail::shape_repr(a.shape));
  }
  Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> m(r, c);
  detail::convert_all(a.bytes, a.dtype, a.size(), m.data(), path);
  return m;
}

/// Loads per-point labels from a 1-D (or `(N, 1)`) int32, uint8 or bool array.
inline Eigen::VectorXi load_labels(const std::string& path) {
  static_assert(sizeof(int) >= 4, "int must hold int32 labels");
  const Array a = load(path);
  if (a.dtype != DType::i32 && a.dtype != DType::u8 && a.dtype != DType::b1) {
    detail::fail(path,
                 std::string("labels must be int32, uint8 or bool, got ") + dtype_name(a.dtype));
  }
  if (!(a.shape.size() == 1 || (a.shape.size() == 2 && a.shape[1] == 1))) {
    detail::fail(path, "labels must have shape (N,) or (N, 1), got " + detail::shape_repr(a.shape));
  }
  Eigen::VectorXi v(detail::to_index(a.shape[0], path));
  detail::convert_all(a.bytes, a.dtype, a.size(), v.data(), path);
  return v;
}

/// Saves a matrix expression: float -> `<f4`, double -> `<f8`, int32 -> `<i4`, uint8 -> `|u1`,
/// bool -> `|b1`. Shape is `(rows, cols)`, or `(rows,)` for a compile-time column vector.
template <class Derived>
void save_matrix(const std::string& path, const Eigen::MatrixBase<Derived>& m) {
  using Scalar = typename Derived::Scalar;
  static_assert(detail::dtype_of<Scalar>::supported,
                "save_matrix supports float, double, int32, uint8 and bool scalars");
  constexpr DType t = detail::dtype_of<Scalar>::value;
  const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> rm = m;
  Array a;
  a.dtype = t;
  a.shape.push_back(static_cast<std::size_t>(rm.rows()));
  if (Derived::ColsAtCompileTime != 1) a.shape.push_back(static_cast<std::size_t>(rm.cols()));
  a.bytes.resize(static_cast<std::size_t>(rm.size()) * sizeof(Scalar));
  if (!a.bytes.empty()) std::memcpy(a.bytes.data(), rm.data(), a.bytes.size());
  save(path, a);
}

}  // namespace npy
}  // namespace rvloss
