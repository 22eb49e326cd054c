#include <doctest/doctest.h>

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <random>
#include <sstream>
#include <string>
#include <vector>

#include "rvloss/io/npy.hpp"

namespace {

namespace npy = rvloss::npy;
using npy::DType;
using MatrixXfR = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MatrixXdR = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using MatrixXiR = Eigen::Matrix<int, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;

template <std::size_t N>
std::string bytes(const char (&s)[N]) {
  return std::string(s, N - 1);
}

// Reference files: the exact bytes numpy 2.4 writes with np.save (np.lib.format.write_array).
// np.arange(6, dtype='<f4').reshape(2, 3)
const std::string kF32_2x3 = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"
    "                                                          "
    "\n"
    "\x00\x00\x00\x00\x00\x00\x80\x3f\x00\x00\x00\x40\x00\x00\x40\x40"
    "\x00\x00\x80\x40\x00\x00\xa0\x40");

// np.array([1.5, -2.25, 1e300])
const std::string kF64_1d = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '<f8', 'fortran_order': False, 'shape': (3,), }"
    "                                                            "
    "\n"
    "\x00\x00\x00\x00\x00\x00\xf8\x3f\x00\x00\x00\x00\x00\x00\x02\xc0"
    "\x9c\x75\x00\x88\x3c\xe4\x37\x7e");

// np.array([[1, -2], [2**31 - 1, -2**31]], dtype='<i4')
const std::string kI32_2x2 = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '<i4', 'fortran_order': False, 'shape': (2, 2), }"
    "                                                          "
    "\n"
    "\x01\x00\x00\x00\xfe\xff\xff\xff\xff\xff\xff\x7f\x00\x00\x00\x80");

// np.array([0, 1, 255], dtype='u1')
const std::string kU8_1d = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '|u1', 'fortran_order': False, 'shape': (3,), }"
    "                                                            "
    "\n"
    "\x00\x01\xff");

// np.array([True, False, True, True])
const std::string kB1_1d = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '|b1', 'fortran_order': False, 'shape': (4,), }"
    "                                                            "
    "\n"
    "\x01\x00\x01\x01");

// np.array(2.5)
const std::string kF64_scalar = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '<f8', 'fortran_order': False, 'shape': (), }"
    "                                                              "
    "\n"
    "\x00\x00\x00\x00\x00\x00\x04\x40");

// np.zeros((0, 3), dtype='<f4')
const std::string kF32_0x3 = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '<f4', 'fortran_order': False, 'shape': (0, 3), }"
    "                                                          "
    "\n");

// np.arange(3, dtype='<i4'), written with version=(2, 0)
const std::string kI32_v2 = bytes(
    "\x93NUMPY"
    "\x02\x00"
    "\x74\x00\x00\x00"
    "{'descr': '<i4', 'fortran_order': False, 'shape': (3,), }"
    "                                                          "
    "\n"
    "\x00\x00\x00\x00\x01\x00\x00\x00\x02\x00\x00\x00");

// np.arange(3, dtype='<i4'), written with version=(3, 0)
const std::string kI32_v3 = bytes(
    "\x93NUMPY"
    "\x03\x00"
    "\x74\x00\x00\x00"
    "{'descr': '<i4', 'fortran_order': False, 'shape': (3,), }"
    "                                                          "
    "\n"
    "\x00\x00\x00\x00\x01\x00\x00\x00\x02\x00\x00\x00");

// np.asfortranarray(np.arange(6, dtype='<f4').reshape(2, 3))
const std::string kF32_fortran = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }"
    "                                                           "
    "\n"
    "\x00\x00\x00\x00\x00\x00\x40\x40\x00\x00\x80\x3f\x00\x00\x80\x40"
    "\x00\x00\x00\x40\x00\x00\xa0\x40");

// np.arange(3, dtype='>f4')
const std::string kF32_big = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '>f4', 'fortran_order': False, 'shape': (3,), }"
    "                                                            "
    "\n"
    "\x00\x00\x00\x00\x3f\x80\x00\x00\x40\x00\x00\x00");

// np.arange(3, dtype='<i8')
const std::string kI64_1d = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\x76\x00"
    "{'descr': '<i8', 'fortran_order': False, 'shape': (3,), }"
    "                                                            "
    "\n"
    "\x00\x00\x00\x00\x00\x00\x00\x00\x01\x00\x00\x00\x00\x00\x00\x00"
    "\x02\x00\x00\x00\x00\x00\x00\x00");

// np.arange(3, dtype='u1').reshape((3,) + (1,) * 14); numpy's spare header room for growing
// axis 0 moves the data to offset 192
const std::string kU8_15d = bytes(
    "\x93NUMPY"
    "\x01\x00"
    "\xb6\x00"
    "{'descr': '|u1', 'fortran_order': False, 'shape': (3, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, "
    "1), }"
    "                                                            "
    "                       "
    "\n"
    "\x00\x01\x02");

/// Roots searched for `data/av2-demo`: RVLOSS_SHARED_DIR if defined, else ../shared, /work/shared.
std::vector<std::string> shared_roots() {
#ifdef RVLOSS_SHARED_DIR
  return {RVLOSS_SHARED_DIR};
#else
  return {"../shared", "/work/shared"};
#endif
}

/// Folder of the shared AV2 demo frame, or "" when it is not available.
std::string av2_demo_dir() {
  for (const std::string& root : shared_roots()) {
    const std::string dir = root + "/data/av2-demo";
    if (std::ifstream(dir + "/pc0.npy").good()) return dir;
  }
  return "";
}

class TempDir {
 public:
  TempDir() {
    std::random_device rd;
    for (int attempt = 0;; ++attempt) {
      path_ = std::filesystem::temp_directory_path() /
              ("rvloss_npy_test_" + std::to_string(rd()) + "_" + std::to_string(attempt));
      if (std::filesystem::create_directory(path_)) break;
    }
  }
  ~TempDir() {
    std::error_code ec;
    std::filesystem::remove_all(path_, ec);
  }
  TempDir(const TempDir&) = delete;
  TempDir& operator=(const TempDir&) = delete;
  std::string file(const std::string& name) const { return (path_ / name).string(); }

 private:
  std::filesystem::path path_;
};

void write_file(const std::string& path, const std::string& content) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(content.data(), static_cast<std::streamsize>(content.size()));
  REQUIRE(out.good());
}

std::string read_file(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  REQUIRE(in.good());
  return std::string(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
}

/// Builds a version 1.0 (or 2.0) file from a header dict text, padded like numpy.
std::string make_npy(const std::string& dict, const std::string& data, int version = 1) {
  const std::size_t prefix = version == 1 ? 10 : 12;
  std::string header = dict;
  header.append(64 - (prefix + header.size() + 1) % 64, ' ');
  header += '\n';
  std::string out = "\x93NUMPY";
  out += static_cast<char>(version);
  out += '\0';
  for (std::size_t i = 0; i < prefix - 8; ++i) {
    out += static_cast<char>((header.size() >> (8 * i)) & 0xFF);
  }
  return out + header + data;
}

/// Header text of a `.npy` file: the bytes between the length field and the data.
std::string header_of(const std::string& file) {
  const std::size_t prefix = file[6] == 1 ? 10 : 12;
  std::size_t len = 0;
  for (std::size_t i = prefix; i-- > 8;) {
    len = len * 256 + static_cast<unsigned char>(file[i]);
  }
  return file.substr(prefix, len);
}

std::string data_of(const std::string& file) {
  const std::size_t prefix = file[6] == 1 ? 10 : 12;
  return file.substr(prefix + header_of(file).size());
}

std::string as_string(const std::vector<unsigned char>& v) {
  return std::string(v.begin(), v.end());
}

bool contains(const std::string& s, const std::string& needle) {
  return s.find(needle) != std::string::npos;
}

/// The message of the npy::error that `f` throws, or "" when it does not throw.
/// Other exception types propagate and fail the test.
template <class F>
std::string error_of(F&& f) {
  try {
    f();
  } catch (const npy::error& e) {
    return e.what();
  }
  return "";
}

/// Loads `content` from a file and checks that it fails with npy::error naming the path and
/// containing `needle`.
void check_load_error(const TempDir& dir, const std::string& content, const std::string& needle) {
  const std::string path = dir.file("bad.npy");
  write_file(path, content);
  const std::string msg = error_of([&] { npy::load(path); });
  INFO("expected error containing: " << needle);
  CHECK(contains(msg, needle));
  CHECK(contains(msg, path));
}

template <class T>
std::string raw(const std::vector<T>& values) {
  std::string s(values.size() * sizeof(T), '\0');
  if (!values.empty()) std::memcpy(&s[0], values.data(), s.size());
  return s;
}

enum class Outcome { loaded, npy_error, other_exception };

Outcome try_load(const std::string& path) {
  try {
    const npy::Array a = npy::load(path);
    if (a.bytes.size() != a.size() * npy::itemsize(a.dtype)) return Outcome::other_exception;
    return Outcome::loaded;
  } catch (const npy::error&) {
    return Outcome::npy_error;
  } catch (...) {
    return Outcome::other_exception;
  }
}

}  // namespace

TEST_CASE("npy: load reads files written by numpy") {
  TempDir dir;
  const std::string path = dir.file("ref.npy");

  SUBCASE("float32 (2, 3)") {
    write_file(path, kF32_2x3);
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == DType::f32);
    CHECK(a.shape == std::vector<std::size_t>{2, 3});
    CHECK(a.size() == 6);
    CHECK(as_string(a.bytes) == raw(std::vector<float>{0, 1, 2, 3, 4, 5}));
    const MatrixXfR m = npy::load_matrix<float>(path, 3);
    REQUIRE(m.rows() == 2);
    REQUIRE(m.cols() == 3);
    for (int i = 0; i < 6; ++i) CHECK(m(i / 3, i % 3) == static_cast<float>(i));
  }
  SUBCASE("float64 (3,)") {
    write_file(path, kF64_1d);
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == DType::f64);
    CHECK(a.shape == std::vector<std::size_t>{3});
    CHECK(as_string(a.bytes) == raw(std::vector<double>{1.5, -2.25, 1e300}));
  }
  SUBCASE("int32 (2, 2)") {
    write_file(path, kI32_2x2);
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == DType::i32);
    CHECK(a.shape == std::vector<std::size_t>{2, 2});
    const MatrixXiR m = npy::load_matrix<int>(path, 2);
    CHECK(m(0, 0) == 1);
    CHECK(m(0, 1) == -2);
    CHECK(m(1, 0) == std::numeric_limits<std::int32_t>::max());
    CHECK(m(1, 1) == std::numeric_limits<std::int32_t>::min());
  }
  SUBCASE("uint8 (3,)") {
    write_file(path, kU8_1d);
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == DType::u8);
    CHECK(a.shape == std::vector<std::size_t>{3});
    CHECK(a.bytes == std::vector<unsigned char>{0, 1, 255});
  }
  SUBCASE("bool (4,)") {
    write_file(path, kB1_1d);
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == DType::b1);
    CHECK(a.shape == std::vector<std::size_t>{4});
    CHECK(a.bytes == std::vector<unsigned char>{1, 0, 1, 1});
  }
  SUBCASE("float64 scalar ()") {
    write_file(path, kF64_scalar);
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == DType::f64);
    CHECK(a.shape.empty());
    CHECK(a.size() == 1);
    CHECK(as_string(a.bytes) == raw(std::vector<double>{2.5}));
  }
  SUBCASE("float32 (0, 3)") {
    write_file(path, kF32_0x3);
    const npy::Array a = npy::load(path);
    CHECK(a.shape == std::vector<std::size_t>{0, 3});
    CHECK(a.size() == 0);
    CHECK(a.bytes.empty());
    const MatrixXfR m = npy::load_matrix<float>(path, 3);
    CHECK(m.rows() == 0);
    CHECK(m.cols() == 3);
  }
  SUBCASE("data bytes are passed through unchanged") {
    for (const std::string* ref : {&kF32_2x3, &kF64_1d, &kI32_2x2, &kU8_1d, &kB1_1d, &kF64_scalar,
                                   &kF32_0x3, &kI32_v2, &kI32_v3, &kU8_15d}) {
      write_file(path, *ref);
      CHECK(as_string(npy::load(path).bytes) == data_of(*ref));
    }
  }
  SUBCASE("format versions 2.0 and 3.0") {
    for (const std::string* ref : {&kI32_v2, &kI32_v3}) {
      write_file(path, *ref);
      const npy::Array a = npy::load(path);
      CHECK(a.dtype == DType::i32);
      CHECK(a.shape == std::vector<std::size_t>{3});
      CHECK(as_string(a.bytes) == raw(std::vector<std::int32_t>{0, 1, 2}));
    }
  }
}

TEST_CASE("npy: save writes exactly what numpy writes") {
  TempDir dir;
  const std::string in = dir.file("in.npy");
  const std::string out = dir.file("out.npy");
  for (const std::string* ref :
       {&kF32_2x3, &kF64_1d, &kI32_2x2, &kU8_1d, &kB1_1d, &kF64_scalar, &kF32_0x3, &kU8_15d}) {
    write_file(in, *ref);
    npy::save(out, npy::load(in));
    CHECK(read_file(out) == *ref);
  }

  MatrixXfR f(2, 3);
  f << 0, 1, 2, 3, 4, 5;
  npy::save_matrix(out, f);
  CHECK(read_file(out) == kF32_2x3);
  const Eigen::MatrixXf f_col_major = f;  // storage order must not matter
  npy::save_matrix(out, f_col_major);
  CHECK(read_file(out) == kF32_2x3);

  npy::save_matrix(out, Eigen::Vector3d(1.5, -2.25, 1e300));
  CHECK(read_file(out) == kF64_1d);

  Eigen::Matrix2i i32;
  i32 << 1, -2, std::numeric_limits<int>::max(), std::numeric_limits<int>::min();
  npy::save_matrix(out, i32);
  CHECK(read_file(out) == kI32_2x2);

  npy::save_matrix(out, Eigen::Matrix<std::uint8_t, 3, 1>(0, 1, 255));
  CHECK(read_file(out) == kU8_1d);

  npy::save_matrix(out, Eigen::Matrix<bool, 4, 1>(true, false, true, true));
  CHECK(read_file(out) == kB1_1d);

  npy::save_matrix(out, MatrixXfR(0, 3));
  CHECK(read_file(out) == kF32_0x3);
}

TEST_CASE("npy: saved headers are 64-byte aligned and end with a newline") {
  TempDir dir;
  const std::string path = dir.file("a.npy");
  const std::vector<std::vector<std::size_t>> shapes = {
      {}, {0}, {1}, {7}, {3, 0}, {12345678901234567ull, 0}, {2, 3, 4, 5}, {1, 1, 1, 1, 1, 1, 1, 1}};
  for (const auto& shape : shapes) {
    npy::Array a;
    a.dtype = DType::u8;
    for (const std::size_t d : shape) a.shape.push_back(d);
    a.bytes.assign(a.size(), 7);
    npy::save(path, a);
    const std::string file = read_file(path);
    const std::size_t data_start = file.size() - a.bytes.size();
    CHECK(data_start % 64 == 0);
    CHECK(file[data_start - 1] == '\n');
    CHECK(file[6] == 1);
    CHECK(header_of(file).size() + 10 == data_start);
  }
}

TEST_CASE("npy: round trip of every dtype and shape") {
  TempDir dir;
  const std::string path = dir.file("rt.npy");
  const std::vector<std::vector<std::size_t>> shapes = {
      {}, {0}, {0, 3}, {1, 3}, {5, 3}, {17}, {1}, {2, 3, 4}, {3, 1}, {1, 0, 2}, {4, 1, 2, 1, 3}};
  std::mt19937 rng(7);
  for (DType t : {DType::f32, DType::f64, DType::i32, DType::u8, DType::b1}) {
    for (const auto& shape : shapes) {
      CAPTURE(npy::dtype_name(t));
      CAPTURE(shape.size());
      npy::Array a;
      a.dtype = t;
      for (const std::size_t d : shape) a.shape.push_back(d);
      a.bytes.resize(a.size() * npy::itemsize(t));
      for (auto& b : a.bytes) {
        b = static_cast<unsigned char>(t == DType::b1 ? rng() % 2 : rng() % 256);
      }
      npy::save(path, a);
      const npy::Array back = npy::load(path);
      CHECK(back.dtype == a.dtype);
      CHECK(back.shape == a.shape);
      CHECK(back.bytes == a.bytes);
    }
  }
}

TEST_CASE("npy: save_matrix / load_matrix round trips") {
  TempDir dir;
  const std::string path = dir.file("m.npy");

  for (Eigen::Index rows : {0, 1, 2, 1000}) {
    CAPTURE(rows);
    const Eigen::MatrixXf f = Eigen::MatrixXf::Random(rows, 3);
    npy::save_matrix(path, f);
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == DType::f32);
    CHECK(a.shape == std::vector<std::size_t>{static_cast<std::size_t>(rows), 3});
    const MatrixXfR back = npy::load_matrix<float>(path, 3);
    CHECK(back.rows() == rows);
    CHECK(back.cols() == 3);
    CHECK(back == f);

    const MatrixXdR d = MatrixXdR::Random(rows, 3);
    npy::save_matrix(path, d);
    CHECK(npy::load(path).dtype == DType::f64);
    CHECK(npy::load_matrix<double>(path, 3) == d);

    const MatrixXiR i = (d * 1000.0).cast<int>();
    npy::save_matrix(path, i);
    CHECK(npy::load(path).dtype == DType::i32);
    CHECK(npy::load_matrix<int>(path, 3) == i);
  }

  SUBCASE("column vectors are saved 1-D and load as (N, 1)") {
    const Eigen::VectorXf v = Eigen::VectorXf::LinSpaced(5, -1.0f, 1.0f);
    npy::save_matrix(path, v);
    CHECK(npy::load(path).shape == std::vector<std::size_t>{5});
    const MatrixXfR back = npy::load_matrix<float>(path, 1);
    CHECK(back.rows() == 5);
    CHECK(back.cols() == 1);
    CHECK(back.col(0) == v);
  }
  SUBCASE("dynamic one-column matrices and row vectors stay 2-D") {
    npy::save_matrix(path, Eigen::MatrixXd::Ones(4, 1));
    CHECK(npy::load(path).shape == std::vector<std::size_t>{4, 1});
    npy::save_matrix(path, Eigen::RowVector3f(1, 2, 3));
    CHECK(npy::load(path).shape == std::vector<std::size_t>{1, 3});
  }
  SUBCASE("expressions are evaluated") {
    const Eigen::Matrix3d m = Eigen::Matrix3d::Random();
    npy::save_matrix(path, (m * m.transpose()).block(0, 0, 2, 3));
    const MatrixXdR back = npy::load_matrix<double>(path, 3);
    CHECK(back == (m * m.transpose()).block(0, 0, 2, 3));
  }
}

TEST_CASE("npy: headers above 64 KiB are written as version 2.0") {
  TempDir dir;
  const std::string path = dir.file("v2.npy");
  npy::Array a;
  a.dtype = DType::f64;
  a.shape.assign(22000, 1);
  a.bytes = {0, 0, 0, 0, 0, 0, 0x04, 0x40};
  npy::save(path, a);
  const std::string file = read_file(path);
  CHECK(file[6] == 2);
  CHECK((file.size() - 8) % 64 == 0);
  CHECK(header_of(file).size() + 12 + 8 == file.size());
  const npy::Array back = npy::load(path);
  CHECK(back.shape == a.shape);
  CHECK(back.bytes == a.bytes);
}

TEST_CASE("npy: load_matrix converts between scalar types") {
  TempDir dir;
  const std::string path = dir.file("c.npy");

  SUBCASE("float32 -> double is exact") {
    write_file(path, kF32_2x3);
    const MatrixXdR d = npy::load_matrix<double>(path, 3);
    for (int i = 0; i < 6; ++i) CHECK(d(i / 3, i % 3) == static_cast<double>(i));
    const Eigen::MatrixXf f = Eigen::MatrixXf::Random(50, 3);
    npy::save_matrix(path, f);
    CHECK(npy::load_matrix<double>(path, 3) == f.cast<double>());
  }
  SUBCASE("float64 -> float rounds to nearest") {
    const Eigen::Vector3d v(0.1, -1e-3, 1.5);
    npy::save_matrix(path, v);
    const MatrixXfR f = npy::load_matrix<float>(path);
    REQUIRE(f.rows() == 3);
    CHECK(f(0, 0) == 0.1f);
    CHECK(f(1, 0) == -1e-3f);
    CHECK(f(2, 0) == 1.5f);
  }
  SUBCASE("integer data -> floating point") {
    write_file(path, kI32_2x2);
    const MatrixXdR d = npy::load_matrix<double>(path, 2);
    CHECK(d(0, 1) == -2.0);
    CHECK(d(1, 1) == -2147483648.0);
    write_file(path, kU8_1d);
    CHECK(npy::load_matrix<float>(path, 1)(2, 0) == 255.0f);
    write_file(path, kB1_1d);
    CHECK(npy::load_matrix<float>(path, 1)(1, 0) == 0.0f);
    CHECK(npy::load_matrix<float>(path, 1)(3, 0) == 1.0f);
  }
  SUBCASE("floating point -> int only when exact") {
    npy::save_matrix(path, Eigen::Vector3f(3.0f, -7.0f, 0.0f));
    const MatrixXiR i = npy::load_matrix<int>(path, 1);
    CHECK(i(0, 0) == 3);
    CHECK(i(1, 0) == -7);
    for (double bad : {1.5, 1e300, -3e9, std::nan(""), std::numeric_limits<double>::infinity()}) {
      CAPTURE(bad);
      npy::save_matrix(path, Eigen::Vector2d(1.0, bad));
      const std::string msg = error_of([&] { npy::load_matrix<int>(path); });
      CHECK(contains(msg, "not exactly representable"));
      CHECK(contains(msg, "element 1"));
    }
    npy::save_matrix(path, Eigen::Vector2d(-2147483648.0, 2147483647.0));
    CHECK(npy::load_matrix<int>(path)(0, 0) == std::numeric_limits<int>::min());
    npy::save_matrix(path, Eigen::Vector2d(0.0, 2147483648.0));
    CHECK(contains(error_of([&] { npy::load_matrix<int>(path); }), "not exactly representable"));
  }
  SUBCASE("integer narrowing is range checked") {
    write_file(path, kI32_2x2);
    CHECK(contains(error_of([&] { npy::load_matrix<std::uint8_t>(path); }),
                   "not exactly representable"));
    write_file(path, kU8_1d);
    CHECK(npy::load_matrix<std::uint8_t>(path, 1)(2, 0) == 255);
    CHECK(contains(error_of([&] { npy::load_matrix<std::int8_t>(path); }),
                   "not exactly representable"));
  }
}

TEST_CASE("npy: load_labels") {
  TempDir dir;
  const std::string path = dir.file("l.npy");

  write_file(path, kU8_1d);
  CHECK(npy::load_labels(path) == Eigen::Vector3i(0, 1, 255));
  write_file(path, kB1_1d);
  CHECK(npy::load_labels(path) == Eigen::Vector4i(1, 0, 1, 1));
  write_file(path, kI32_v2);
  CHECK(npy::load_labels(path) == Eigen::Vector3i(0, 1, 2));

  npy::save_matrix(path, Eigen::MatrixXi::Constant(4, 1, -1));
  CHECK(npy::load(path).shape == std::vector<std::size_t>{4, 1});
  CHECK(npy::load_labels(path) == Eigen::Vector4i::Constant(-1));

  npy::save_matrix(path, Eigen::VectorXi(0));
  CHECK(npy::load_labels(path).size() == 0);

  write_file(path, kF32_2x3);
  std::string msg = error_of([&] { npy::load_labels(path); });
  CHECK(contains(msg, "float32"));
  CHECK(contains(msg, path));
  write_file(path, kI32_2x2);
  CHECK(contains(error_of([&] { npy::load_labels(path); }), "(2, 2)"));
  npy::save(path, npy::Array{DType::i32, {}, {1, 0, 0, 0}});
  CHECK(contains(error_of([&] { npy::load_labels(path); }), "got ()"));
}

TEST_CASE("npy: accepted header variants") {
  TempDir dir;
  const std::string path = dir.file("h.npy");
  const std::string f32x2 = raw(std::vector<float>{1.0f, -2.0f});
  struct Case {
    const char* dict;
    DType dtype;
    std::vector<std::size_t> shape;
  };
  const std::vector<Case> cases = {
      {"{'shape': (2,), 'fortran_order': False, 'descr': '<f4'}", DType::f32, {2}},
      {"{\"descr\": \"<f4\", \"fortran_order\": False, \"shape\": (2,)}", DType::f32, {2}},
      {"  {  'descr'  :  '=f4' ,'fortran_order':False,'shape':( 2 , ) , }  ", DType::f32, {2}},
      {"{'descr': 'f4', 'fortran_order': False, 'shape': (1, 2)}", DType::f32, {1, 2}},
      {"{'descr': '<f4', 'fortran_order': False, 'shape': (2L,), }", DType::f32, {2}},
      {"{'descr':'<f4','fortran_order':False,'shape':(\n1,\t2,),}\r\n", DType::f32, {1, 2}},
      {"{'descr': '|u1', 'fortran_order': False, 'shape': (8,), }", DType::u8, {8}},
      {"{'descr': '<u1', 'fortran_order': False, 'shape': (8,), }", DType::u8, {8}},
      {"{'descr': '>u1', 'fortran_order': False, 'shape': (2, 4), }", DType::u8, {2, 4}},
      {"{'descr': '|b1', 'fortran_order': False, 'shape': (8,), }", DType::b1, {8}},
      {"{'descr': '<i4', 'fortran_order': False, 'shape': (2,), }", DType::i32, {2}},
      {"{'descr': '=f8', 'fortran_order': False, 'shape': (), }", DType::f64, {}},
  };
  for (const Case& c : cases) {
    CAPTURE(c.dict);
    write_file(path, make_npy(c.dict, f32x2));
    const npy::Array a = npy::load(path);
    CHECK(a.dtype == c.dtype);
    CHECK(a.shape == c.shape);
    CHECK(as_string(a.bytes) == f32x2.substr(0, a.bytes.size()));
  }
  // Unaligned header (older writers) and trailing bytes after the data are tolerated.
  std::string file = kF32_2x3;
  file.replace(10, 118, "{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3)}\n");
  file[8] = static_cast<char>(58);
  write_file(path, file + "extra");
  CHECK(npy::load_matrix<float>(path, 3)(1, 2) == 5.0f);
}

TEST_CASE("npy: errors") {
  TempDir dir;

  SUBCASE("missing file") {
    const std::string path = dir.file("does_not_exist.npy");
    const std::string msg = error_of([&] { npy::load(path); });
    CHECK(contains(msg, path));
    CHECK(contains(msg, "cannot open"));
    CHECK(contains(error_of([&] { npy::load_matrix<float>(path); }), path));
    CHECK(contains(error_of([&] { npy::load_labels(path); }), path));
  }
  SUBCASE("directory") {
    CHECK(!error_of([&] { npy::load(dir.file("")); }).empty());
  }
  SUBCASE("bad magic") {
    check_load_error(dir, "", "bad magic");
    check_load_error(dir, "\x93NUM", "bad magic");
    check_load_error(dir, "hello world, this is not an npy file", "bad magic");
    std::string wrong = kF32_2x3;
    wrong[1] = 'n';
    check_load_error(dir, wrong, "bad magic");
  }
  SUBCASE("unsupported version") {
    std::string v4 = kI32_v2;
    v4[6] = 4;
    check_load_error(dir, v4, "unsupported format version 4.0");
    std::string v11 = kF32_2x3;
    v11[7] = 1;
    check_load_error(dir, v11, "unsupported format version 1.1");
  }
  SUBCASE("truncated header") {
    for (std::size_t n : {6, 7, 8, 9, 10, 11, 64, 127}) {
      CAPTURE(n);
      check_load_error(dir, kF32_2x3.substr(0, n), "truncated header");
    }
    check_load_error(dir, kI32_v2.substr(0, 11), "truncated header");
    std::string huge = kI32_v2;
    huge[11] = '\x7f';  // header length ~2 GiB
    check_load_error(dir, huge, "truncated header");
  }
  SUBCASE("malformed header") {
    const std::string d = raw(std::vector<float>{1, 2});
    const char* dicts[] = {
        "",
        "not a dict",
        "{'descr': '<f4', 'fortran_order': False}",
        "{'descr': '<f4', 'shape': (2,)}",
        "{'fortran_order': False, 'shape': (2,)}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'extra': 1}",
        "{'descr': '<f4', 'descr': '<f4', 'fortran_order': False, 'shape': (2,)}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2)}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (-2,)}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2.0,)}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': [2]}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2,,)}",
        "{'descr': '<f4', 'fortran_order': false, 'shape': (2,)}",
        "{'descr': '<f4' 'fortran_order': False, 'shape': (2,)}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2,)} junk",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'unterminated}",
        "{'descr': '<f4', 'fortran_order': False, 'shape': (2,)",
        "{'descr': <f4, 'fortran_order': False, 'shape': (2,)}",
        "{'descr\\'': '<f4', 'fortran_order': False, 'shape': (2,)}",
    };
    for (const std::string dict : dicts) {
      CAPTURE(dict);
      check_load_error(dir, make_npy(dict, d), "malformed header");
    }
  }
  SUBCASE("truncated data") {
    check_load_error(dir, kF32_2x3.substr(0, kF32_2x3.size() - 1), "truncated data");
    check_load_error(dir, kF32_2x3.substr(0, 128), "truncated data");
    check_load_error(dir, kF64_scalar.substr(0, 130), "truncated data");
    check_load_error(
        dir, make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (1000000000000,)}", ""),
        "truncated data");
  }
  SUBCASE("unsupported dtype") {
    check_load_error(dir, kI64_1d, "unsupported dtype '<i8'");
    for (const char* descr : {"<f2", "<u4", "<i2", "<c8", "|S3", "<U3", "|O", "|f4", ""}) {
      CAPTURE(descr);
      const std::string dict =
          std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': (1,)}";
      check_load_error(dir, make_npy(dict, std::string(16, '\0')),
                       std::string("unsupported dtype '") + descr + "'");
    }
    check_load_error(dir,
                     make_npy("{'descr': [('x', '<f4')], 'fortran_order': False, 'shape': (1,)}",
                              std::string(4, '\0')),
                     "structured");
  }
  SUBCASE("big-endian") {
    check_load_error(dir, kF32_big, "big-endian not supported");
    for (const char* descr : {">f8", ">i4"}) {
      const std::string dict =
          std::string("{'descr': '") + descr + "', 'fortran_order': False, 'shape': (1,)}";
      check_load_error(dir, make_npy(dict, std::string(8, '\0')), "big-endian not supported");
    }
  }
  SUBCASE("fortran order") {
    check_load_error(dir, kF32_fortran, "fortran_order=True");
  }
  SUBCASE("element count overflow") {
    check_load_error(
        dir,
        make_npy("{'descr': '<f4', 'fortran_order': False, 'shape': (4294967296, 4294967296, 16)}",
                 ""),
        "overflow");
    check_load_error(
        dir,
        make_npy("{'descr': '<f8', 'fortran_order': False, 'shape': (4611686018427387904,)}", ""),
        "overflow");
    check_load_error(dir,
                     make_npy("{'descr': '|u1', 'fortran_order': False, 'shape': "
                              "(100000000000000000000000000000,)}",
                              ""),
                     "overflow");
    npy::Array a{DType::u8, {1ull << 32, 1ull << 32, 2}, {}};
    CHECK(contains(error_of([&] { (void)a.size(); }), "overflow"));
    CHECK(contains(error_of([&] { npy::save(dir.file("o.npy"), a); }), "overflow"));
  }
  SUBCASE("shape mismatch in load_matrix") {
    const std::string path = dir.file("m.npy");
    write_file(path, kF32_2x3);
    std::string msg = error_of([&] { npy::load_matrix<float>(path, 4); });
    CHECK(contains(msg, "shape mismatch"));
    CHECK(contains(msg, "(2, 3)"));
    CHECK(contains(msg, path));
    CHECK(contains(error_of([&] { npy::load_matrix<double>(path, 2); }), "shape mismatch"));
    CHECK(contains(error_of([&] { npy::load_matrix<double>(path, -2); }), "invalid cols"));
    write_file(path, kF64_scalar);
    CHECK(contains(error_of([&] { npy::load_matrix<double>(path); }), "expected a 2-D array"));
    npy::save(path, npy::Array{DType::u8, {1, 2, 3}, std::vector<unsigned char>(6)});
    CHECK(contains(error_of([&] { npy::load_matrix<double>(path); }), "(1, 2, 3)"));
    write_file(path, kF64_1d);
    CHECK(contains(error_of([&] { npy::load_matrix<double>(path, 3); }), "shape mismatch"));
  }
  SUBCASE("save errors") {
    const std::string path = dir.file("s.npy");
    std::string msg = error_of([&] { npy::save(path, npy::Array{DType::f32, {2, 3}, {0, 0}}); });
    CHECK(contains(msg, "needs 24"));
    CHECK(contains(msg, path));
    const std::string no_dir = dir.file("missing/dir/s.npy");
    msg = error_of([&] { npy::save_matrix(no_dir, Eigen::Vector3f::Zero()); });
    CHECK(contains(msg, "cannot open file for writing"));
    CHECK(contains(msg, no_dir));
  }
}

TEST_CASE("npy: garbage never crashes the reader") {
  TempDir dir;
  const std::string path = dir.file("fuzz.npy");
  std::mt19937 rng(12345);
  int loaded = 0, rejected = 0;
  auto run = [&](const std::string& content) {
    write_file(path, content);
    const Outcome o = try_load(path);
    CHECK(o != Outcome::other_exception);
    (o == Outcome::loaded ? loaded : rejected)++;
    return o;
  };

  SUBCASE("every strict prefix of a valid file is rejected") {
    for (const std::string* ref :
         {&kF32_2x3, &kF64_1d, &kB1_1d, &kF64_scalar, &kF32_0x3, &kI32_v2, &kI32_v3}) {
      for (std::size_t n = 0; n < ref->size(); ++n) {
        CHECK(run(ref->substr(0, n)) == Outcome::npy_error);
      }
      CHECK(run(*ref) == Outcome::loaded);
    }
  }
  SUBCASE("random bytes") {
    for (int it = 0; it < 2000; ++it) {
      std::string s(rng() % 300, '\0');
      for (char& c : s) c = static_cast<char>(rng() % 256);
      if (it % 2 == 0 && s.size() >= 12) {
        s.replace(0, 6, "\x93NUMPY");
        s[6] = static_cast<char>(1 + rng() % 3);
        s[7] = 0;
      }
      run(s);
    }
  }
  SUBCASE("random mutations of valid files") {
    const std::vector<const std::string*> refs = {&kF32_2x3, &kI32_2x2, &kU8_1d, &kF64_scalar,
                                                  &kI32_v2};
    for (int it = 0; it < 3000; ++it) {
      std::string s = *refs[static_cast<std::size_t>(it) % refs.size()];
      const int edits = 1 + static_cast<int>(rng() % 4);
      for (int e = 0; e < edits; ++e) {
        const std::size_t at = rng() % std::min<std::size_t>(s.size(), 80);
        const char printable[] = "{}()[]',:\"0123456789 TrueFalse<>|=fiub\n\\L-";
        s[at] =
            rng() % 2 ? static_cast<char>(rng() % 256) : printable[rng() % (sizeof(printable) - 1)];
      }
      if (rng() % 4 == 0) s.resize(rng() % (s.size() + 1));
      run(s);
    }
  }
  SUBCASE("randomly assembled and corrupted headers") {
    const std::vector<std::string> descrs = {"'<f4'", "'<f8'", "'|u1'", "'|b1'", "'<i4'",
                                             "'>f4'", "'<i8'", "'f4'",  "'<f4",  "<f4"};
    const std::vector<std::string> orders = {"False", "False", "True", "false", "0"};
    const std::vector<std::string> junk = {"{",  "}",   "(",  ")", ",", ":",
                                           "'",  "\"",  "\\", "L", "-", "99999999999999999999",
                                           "\n", "\x80"};
    auto pick = [&](const std::vector<std::string>& v) { return v[rng() % v.size()]; };
    auto ws = [&] { return std::string(rng() % 3, rng() % 4 == 0 ? '\n' : ' '); };
    for (int it = 0; it < 3000; ++it) {
      std::string shape = "(";
      const std::size_t ndim = rng() % 4;
      for (std::size_t d = 0; d < ndim; ++d) {
        if (d > 0) shape += "," + ws();
        shape += ws() + std::to_string(rng() % 4 == 0 ? 4294967296ull : rng() % 4) + ws();
      }
      if (ndim == 1 || rng() % 2 == 0) shape += ",";
      shape += ")";
      std::vector<std::string> entries = {"'descr':" + ws() + pick(descrs),
                                          "'fortran_order':" + ws() + pick(orders),
                                          "'shape':" + ws() + shape};
      if (rng() % 10 == 0) entries.erase(entries.begin() + static_cast<long>(rng() % 3));
      if (rng() % 10 == 0) entries.push_back(entries[rng() % entries.size()]);
      std::shuffle(entries.begin(), entries.end(), rng);
      std::string dict = "{" + ws();
      for (std::size_t k = 0; k < entries.size(); ++k) {
        dict += (k > 0 ? "," + ws() : "") + entries[k];
      }
      dict += (rng() % 2 ? ", " : "") + ws() + "}";
      if (rng() % 3 == 0) dict.insert(rng() % (dict.size() + 1), pick(junk));
      run(make_npy(dict, std::string(rng() % 64, '\x01'), 1 + it % 2));
    }
    CHECK(loaded > 100);
    CHECK(rejected > 100);
  }
}

TEST_CASE("npy: real AV2 demo files") {
  const std::string dir = av2_demo_dir();
  if (dir.empty()) {
    std::string searched;
    for (const std::string& root : shared_roots()) searched += " " + root + "/data/av2-demo";
    MESSAGE("skipping: av2-demo data not found in" << searched);
    return;
  }
  const MatrixXfR pc = npy::load_matrix<float>(dir + "/pc0.npy", 3);
  REQUIRE(pc.rows() == 63276);
  REQUIRE(pc.cols() == 3);
  CHECK(pc.row(0) == Eigen::RowVector3f(-14.3125f, 17.265625f, 0.95947265625f));
  CHECK(pc.row(63275) == Eigen::RowVector3f(6.0234375f, -6.00390625f, 1.712890625f));
  const MatrixXdR pcd = npy::load_matrix<double>(dir + "/pc0.npy", 3);
  CHECK(pcd == pc.cast<double>());
  const Eigen::RowVector3d sums = pcd.colwise().sum();
  CHECK(sums(0) == doctest::Approx(214710.69797277).epsilon(1e-9));
  CHECK(sums(1) == doctest::Approx(165270.71777344).epsilon(1e-9));
  CHECK(sums(2) == doctest::Approx(92552.04246008).epsilon(1e-9));
  CHECK(
      contains(error_of([&] { npy::load_matrix<float>(dir + "/pc0.npy", 4); }), "shape mismatch"));

  const Eigen::VectorXi ground = npy::load_labels(dir + "/ground0.npy");
  REQUIRE(ground.size() == 63276);
  CHECK(npy::load(dir + "/ground0.npy").dtype == DType::u8);
  CHECK(ground.minCoeff() == 0);
  CHECK(ground.maxCoeff() == 1);
  CHECK(ground.sum() == 10276);

  const npy::Array cls_raw = npy::load(dir + "/class0.npy");
  CHECK(cls_raw.dtype == DType::i32);
  CHECK(cls_raw.shape == std::vector<std::size_t>{63276});
  const Eigen::VectorXi cls = npy::load_labels(dir + "/class0.npy");
  REQUIRE(cls.size() == 63276);
  CHECK(cls.minCoeff() == -1);
  CHECK(cls.maxCoeff() == 28);
  CHECK((cls.array() == -1).count() == 58451);
  CHECK((cls.array() == 18).count() == 2888);
  Eigen::VectorXi first(10);
  first << -1, -1, -1, 18, -1, -1, 18, -1, -1, -1;
  CHECK(cls.head(10) == first);

  // Re-saving reproduces numpy's file byte for byte.
  TempDir tmp;
  npy::save_matrix(tmp.file("pc0.npy"), pc);
  CHECK(read_file(tmp.file("pc0.npy")) == read_file(dir + "/pc0.npy"));
  npy::save(tmp.file("class0.npy"), cls_raw);
  CHECK(read_file(tmp.file("class0.npy")) == read_file(dir + "/class0.npy"));
}
