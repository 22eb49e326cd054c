// Fuzz target: the .npy reader. The input is written to a file and read with every load
// function (load, load_matrix of each element type with and without a column count,
// load_labels). Checks: only npy::error escapes; a loaded array is consistent (bytes = elements
// x itemsize); what load() reads, save() writes back and load() reads again identically; what
// load_matrix<double>() reads survives save_matrix() and load_matrix() bit for bit, and agrees
// with load_matrix<float>() wherever that succeeds.

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <cstring>
#include <exception>
#include <rvloss/io/npy.hpp>
#include <string>

#include "fuzz.hpp"

namespace rvloss_fuzz {
namespace {

namespace npy = rvloss::npy;

/// A file of this process's own in the temporary folder.
std::string scratch_path(const char* what) {
  const char* dir = std::getenv("TMPDIR");
  return std::string(dir && *dir ? dir : "/tmp") + "/rvloss_fuzz_" + what + "_" +
         std::to_string(static_cast<long>(getpid())) + ".npy";
}

void write_file(const std::string& path, const std::uint8_t* data, std::size_t size) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  expect(f != nullptr, "cannot create the fuzz input file", path);
  if (size > 0) expect(std::fwrite(data, 1, size, f) == size, "cannot write the fuzz input file");
  expect(std::fclose(f) == 0, "cannot write the fuzz input file");
}

/// Runs `fn`; true if it returned, false if it threw npy::error (anything else is a finding).
template <class Fn>
bool loads(Fn&& fn) {
  try {
    fn();
    return true;
  } catch (const npy::error& e) {
    expect(std::strstr(e.what(), "rvloss::npy") != nullptr, "npy::error names the reader",
           e.what());
    return false;
  } catch (const std::exception& e) {
    fail("unexpected exception from the .npy reader", e.what());
  }
}

template <class Scalar>
void load_each(const std::string& path) {
  for (const Eigen::Index cols : {Eigen::Index{-1}, Eigen::Index{3}, Eigen::Index{1}}) {
    Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor> m;
    if (loads([&] { m = npy::load_matrix<Scalar>(path, cols); }))
      expect(cols < 0 || m.cols() == cols, "load_matrix honours cols");
  }
}

template <class A, class B>
bool same_bits(const A& a, const B& b) {
  return a.rows() == b.rows() && a.cols() == b.cols() &&
         (a.size() == 0 ||
          std::memcmp(a.data(), b.data(), sizeof(typename A::Scalar) * std::size_t(a.size())) == 0);
}

}  // namespace

int npy_one(const std::uint8_t* data, std::size_t size) {
  static const std::string in = scratch_path("in"), out = scratch_path("out");
  write_file(in, data, size);

  npy::Array a;
  if (loads([&] { a = npy::load(in); })) {
    std::size_t count = 0;
    expect(loads([&] { count = a.size(); }), "a loaded array has an element count");
    expect(a.bytes.size() == count * npy::itemsize(a.dtype), "bytes = elements x itemsize");
    expect(loads([&] { npy::save(out, a); }), "save() writes what load() read");
    npy::Array b;
    expect(loads([&] { b = npy::load(out); }), "load() reads what save() wrote");
    expect(b.dtype == a.dtype && b.shape == a.shape && b.bytes == a.bytes,
           "save/load round trip is identical");
  }
  load_each<float>(in);
  load_each<double>(in);
  load_each<std::int32_t>(in);
  load_each<std::uint8_t>(in);
  Eigen::VectorXi labels;
  loads([&] { labels = npy::load_labels(in); });

  using MatD = Eigen::Matrix<double, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using MatF = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  MatD d;
  if (loads([&] { d = npy::load_matrix<double>(in); })) {
    expect(loads([&] { npy::save_matrix(out, d); }), "save_matrix() writes a loaded matrix");
    MatD e;
    expect(loads([&] { e = npy::load_matrix<double>(out); }), "load_matrix() reads it back");
    expect(same_bits(d, e), "save_matrix/load_matrix round trip is bit-identical");
    MatF f;
    if (loads([&] { f = npy::load_matrix<float>(in); })) {
      expect(f.rows() == d.rows() && f.cols() == d.cols(), "float and double shapes agree");
      for (Eigen::Index i = 0; i < d.size(); ++i) {
        const float want = to_scalar<float>(d.data()[i]);
        expect(f.data()[i] == want || (std::isnan(f.data()[i]) && std::isnan(want)),
               "load_matrix<float> = float(load_matrix<double>)");
      }
    }
  }
  return 0;
}

}  // namespace rvloss_fuzz

#ifdef RVLOSS_LIBFUZZER
extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return rvloss_fuzz::npy_one(data, size);
}
#endif
