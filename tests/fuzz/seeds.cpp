// fuzz_seeds DIR: writes the seed corpora of the fuzz targets to DIR/<target>/, encoded with the
// targets' own decoders (fuzz.hpp): .npy files of every dtype, version and a few broken ones;
// small scenes for compute (a moving box, duplicates, extreme magnitudes);
// clusters for hdbscan/dbscan. Generated at build time rather than committed (scripts/fuzz.sh,
// ctest fuzz_seeds).

#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <rvloss/io/npy.hpp>
#include <stdexcept>
#include <string>
#include <vector>

#include "fuzz.hpp"

namespace {

namespace fs = std::filesystem;
using rvloss_fuzz::grid_code;
using rvloss_fuzz::special_code;
using rvloss_fuzz::Writer;

void write(const fs::path& dir, const std::string& name, const std::vector<std::uint8_t>& bytes) {
  fs::create_directories(dir);
  std::ofstream out(dir / name, std::ios::binary);
  out.write(reinterpret_cast<const char*>(bytes.data()),
            static_cast<std::streamsize>(bytes.size()));
  if (!out) throw std::runtime_error("cannot write " + (dir / name).string());
}

std::vector<std::uint8_t> read(const fs::path& p) {
  std::ifstream in(p, std::ios::binary);
  return {std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>()};
}

/// A .npy file with header dict `dict` (version 1.0) followed by `data`.
std::vector<std::uint8_t> npy_bytes(const std::string& dict, const std::vector<std::uint8_t>& data,
                                    int major = 1) {
  std::string h = dict;
  const std::size_t pre = major == 1 ? 10 : 12;
  while ((pre + h.size() + 1) % 64) h += ' ';
  h += '\n';
  std::vector<std::uint8_t> b = {0x93, 'N', 'U', 'M', 'P', 'Y', static_cast<std::uint8_t>(major),
                                 0};
  const std::size_t len = h.size();
  for (std::size_t i = 0; i < (major == 1 ? 2u : 4u); ++i)
    b.push_back(static_cast<std::uint8_t>((len >> (8 * i)) & 0xff));
  b.insert(b.end(), h.begin(), h.end());
  b.insert(b.end(), data.begin(), data.end());
  return b;
}

void npy_seeds(const fs::path& dir) {
  namespace npy = rvloss::npy;
  fs::create_directories(dir);
  Eigen::Matrix<float, 5, 3> f;
  f << 0, 1, 2, -1.5f, 2.25f, 1e30f, 3, 4, 5, 0.1f, 0.2f, 0.3f, -0.f, 7, 8;
  npy::save_matrix((dir / "f32_5x3").string(), f);
  Eigen::Matrix<double, 4, 3> d;
  d << 1, 2, 3, std::numeric_limits<double>::quiet_NaN(), std::numeric_limits<double>::infinity(),
      -1e300, 5e-324, 0, -0.0, 1e6, 8000, 2.5;
  npy::save_matrix((dir / "f64_4x3").string(), d);
  Eigen::VectorXi l(6);
  l << -1, 0, 1, 2147483647, -2147483647 - 1, 3;
  npy::save_matrix((dir / "i32_6").string(), l);
  Eigen::Matrix<std::uint8_t, 4, 1> u;
  u << 0, 1, 2, 255;
  npy::save_matrix((dir / "u8_4").string(), u);
  npy::Array b;
  b.dtype = npy::DType::b1;
  b.shape = {2, 2};
  b.bytes = {0, 1, 1, 0};
  npy::save((dir / "b1_2x2").string(), b);
  npy::Array s;
  s.dtype = npy::DType::f64;
  s.bytes.assign(8, 0);
  npy::save((dir / "f64_scalar").string(), s);
  npy::save_matrix((dir / "f32_0x3").string(), Eigen::Matrix<float, Eigen::Dynamic, 3>(0, 3));
  const std::vector<std::uint8_t> six(24, 0x3f);
  write(dir, "v2_f32",
        npy_bytes("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }", six, 2));
  write(dir, "v3_i32_n1",
        npy_bytes("{\"shape\": (6, 1), \"descr\": \"=i4\", \"fortran_order\": False}", six, 3));
  write(dir, "fortran",
        npy_bytes("{'descr': '<f4', 'fortran_order': True, 'shape': (2, 3), }", six));
  write(dir, "big_endian",
        npy_bytes("{'descr': '>f4', 'fortran_order': False, 'shape': (6,), }", six));
  write(dir, "i8", npy_bytes("{'descr': '<i8', 'fortran_order': False, 'shape': (3,), }", six));
  write(dir, "huge_shape",
        npy_bytes("{'descr': '<f8', 'fortran_order': False, 'shape': (4294967296, 4294967296), }",
                  six));
  write(dir, "zero_dim",
        npy_bytes("{'descr': '|u1', 'fortran_order': False, 'shape': (0, 18446744073709551615), }",
                  {}));
  std::vector<std::uint8_t> t = read(dir / "f64_4x3");
  t.resize(t.size() - 5);
  write(dir, "truncated_data", t);
  t.resize(20);
  write(dir, "truncated_header", t);
  write(dir, "not_npy", {'h', 'e', 'l', 'l', 'o'});
}

/// One compute() problem in the encoding of fuzz_compute.cpp's decode().
struct Scene {
  std::vector<std::array<double, 3>> P0, P1, F0;  // grid values or special values
  std::vector<int> c0, c1;
  std::uint8_t offset = 0;  // 0 = none, else special_code() of the offset
  std::uint8_t step = 0, k = 3, bidi = 0, wr = 0, wf = 0, votes = 0, policy = 0, threads = 0;
};

std::uint8_t coord_code(double v) {
  return std::abs(v) <= 3 && v * 4 == std::round(v * 4) && !(v == 0 && std::signbit(v))
             ? grid_code(v)
             : special_code(v);
}

std::uint8_t label_code(int v) {
  return rvloss_fuzz::pick_code(rvloss_fuzz::label_values(), v);
}

void encode(Writer& w, const Scene& s) {
  w.byte(static_cast<std::uint8_t>(s.P0.size() - 1))
      .byte(static_cast<std::uint8_t>(s.P1.size() - 1));
  w.byte(0);
  if (s.offset)
    w.byte(255 - 50).byte(s.offset);  // 205 >= 200: an offset follows
  else
    w.byte(0);
  for (const auto* cloud : {&s.P0, &s.P1, &s.F0})
    for (const auto& p : *cloud)
      for (double v : p) w.byte(coord_code(v));
  for (int l : s.c0) w.byte(label_code(l));
  for (int l : s.c1) w.byte(label_code(l));
  w.byte(s.step).byte(s.k).byte(s.bidi).byte(s.wr).byte(s.wf).byte(s.votes).byte(0);
  w.byte(s.policy).byte(s.threads);
}

/// A 3 x 3 lattice moving by (dx, dy), guided by (gx, gy).
Scene lattice(double dx, double dy, double gx, double gy) {
  Scene s;
  for (int i = 0; i < 9; ++i) {
    const double x = (i % 3) * 0.5 - 1, y = (i / 3) * 0.5 - 1;
    s.P0.push_back({x, y, 0.25});
    s.P1.push_back({x + dx, y + dy, 0.25});
    s.F0.push_back({gx, gy, 0});
    s.c0.push_back(i < 6 ? 0 : -1);
    s.c1.push_back(i < 6 ? 1 : -1);
  }
  return s;
}

void compute_seeds(const fs::path& dir) {
  int n = 0;
  auto emit = [&](bool is_float, const std::vector<Scene>& scenes) {
    Writer w;
    w.byte(is_float ? 1 : 0);
    for (const Scene& s : scenes) encode(w, s);
    write(dir, "seed_" + std::to_string(n++), w.bytes);
  };
  const Scene box = lattice(0.5, 0.25, 0.5, 0.0);
  emit(false, {box});
  emit(true, {box});
  Scene dup = lattice(0, 0, 0.25, -0.25);
  for (auto& p : dup.P1) p = {0.5, 0.5, 0};  // every target point the same
  dup.step = 2;                              // step 1
  emit(false, {dup, box});
  Scene tie = lattice(0.25, 0, 0, 0);
  tie.k = 0;  // k = 1
  tie.policy = 1;
  emit(false, {tie});
  tie.policy = 2;
  emit(false, {tie, dup});
  Scene far = box;  // finding 5: float clouds at 1e6 m with the default step
  far.offset = special_code(1e6);
  far.step = 3;  // 0.01
  emit(true, {far});
  Scene huge = box;  // finding 2: float clouds near 3e38, a large step
  huge.offset = special_code(3e38);
  huge.step = 12;  // 1e30
  emit(true, {huge});
  Scene z = box;  // finding 3: z = +-1e308
  z.P0[1][2] = 1e308;
  z.P0[2][2] = -1e308;
  emit(false, {z});
  Scene many = box;  // finding 4: k = 1e6 with a small vote budget
  many.k = 5;        // 1e6
  many.votes = 5;    // 10
  emit(false, {many});
  Scene bad = box;
  bad.step = 10;  // NaN
  bad.wr = 6;     // 1e300
  emit(true, {bad, box});
}

void cluster_seeds(const fs::path& dir) {
  int n = 0;
  auto emit = [&](bool is_float, const std::vector<std::array<double, 3>>& pts,
                  std::vector<std::uint8_t> params) {
    Writer w;
    w.byte(is_float ? 1 : 0).byte(static_cast<std::uint8_t>(pts.size()));
    for (const auto& p : pts)
      for (double v : p) w.byte(coord_code(v));
    for (std::uint8_t b : params) w.byte(b);
    write(dir, "seed_" + std::to_string(n++), w.bytes);
  };
  std::vector<std::array<double, 3>> blobs;
  for (int i = 0; i < 12; ++i) blobs.push_back({-2 + 0.25 * (i % 3), -2 + 0.25 * (i / 3), 0});
  for (int i = 0; i < 12; ++i) blobs.push_back({2 - 0.25 * (i % 4), 1 + 0.25 * (i / 4), 0.5});
  // dbscan eps 0.5 min_points 3; hdbscan min_cluster_size 5, min_samples 0, eps 0, alpha 1, eom.
  emit(false, blobs, {1, 2, 4, 1, 0, 0, 0, 0});
  emit(true, blobs, {0, 3, 1, 2, 1, 1, 1, 1});
  emit(false, {{0, 0, 0}, {2e154, 0, 0}}, {2, 0, 1, 0, 0, 0, 0, 0});  // finding 1
  emit(true, {{1, 1, 1}, {1, 1, 1}, {1, 1, 1}, {1, 1, 1}}, {0, 1, 0, 5, 2, 3, 0, 1});
  emit(false, {{0, 0, 0}, {1e-300, 0, 0}, {0, 0, 0.25}}, {6, 7, 0, 0, 4, 8, 251, 0});
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: fuzz_seeds DIR\n");
    return 2;
  }
  const fs::path dir = argv[1];
  npy_seeds(dir / "npy");
  compute_seeds(dir / "compute");
  cluster_seeds(dir / "cluster");
  std::printf("fuzz_seeds: wrote the seed corpora to %s\n", dir.string().c_str());
  return 0;
}
