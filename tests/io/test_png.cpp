#include <doctest/doctest.h>

#include <cstdint>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <stdexcept>
#include <string>
#include <vector>

#include "rvloss/io/png.hpp"
#include "rvloss/synthetic/scene.hpp"

#define STB_IMAGE_STATIC
#define STB_IMAGE_IMPLEMENTATION
#define STBI_ONLY_PNG
#include <stb_image.h>

namespace {

namespace png = rvloss::png;
namespace fs = std::filesystem;
using Bytes = std::vector<std::uint8_t>;

/// The RGB bytes of a PNG file (stb_image), with its size; empty when it does not decode.
Bytes decode(const Bytes& file, int& w, int& h) {
  int channels = 0;
  unsigned char* p =
      stbi_load_from_memory(file.data(), static_cast<int>(file.size()), &w, &h, &channels, 3);
  if (!p || channels != 3) return {};
  Bytes out(p, p + 3 * static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
  stbi_image_free(p);
  return out;
}

Bytes read(const fs::path& path) {
  std::ifstream in(path, std::ios::binary);
  return Bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

/// Files in `dir` whose name starts with `prefix`.
int files_starting(const fs::path& dir, const std::string& prefix) {
  int n = 0;
  for (const auto& e : fs::directory_iterator(dir))
    n += e.path().filename().string().rfind(prefix, 0) == 0;
  return n;
}

}  // namespace

TEST_CASE("png: images of any size decode to their pixels") {
  rvloss::SplitMix64 rng(3);
  const std::pair<int, int> sizes[] = {{1, 1}, {2, 3}, {64, 48}, {300, 7}, {5000, 1}, {1, 3000}};
  for (const auto& [w, h] : sizes) {
    CAPTURE(w);
    CAPTURE(h);
    for (const unsigned colours : {2u, 256u}) {
      Bytes rgb(3 * static_cast<std::size_t>(w) * static_cast<std::size_t>(h));
      for (auto& b : rgb)
        b = static_cast<std::uint8_t>(rng.next() % colours * (255 / (colours - 1)));
      const Bytes file = png::encode(w, h, rgb);
      REQUIRE(file.size() > 8u);
      CHECK(Bytes(file.begin(), file.begin() + 8) ==
            Bytes{0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'});
      int dw = 0, dh = 0;
      CHECK(decode(file, dw, dh) == rgb);
      CHECK(dw == w);
      CHECK(dh == h);
      CHECK(png::encode(w, h, rgb) == file);  // deterministic
    }
  }
  const Bytes flat(3 * 400 * 300, 16);
  CHECK(png::encode(400, 300, flat).size() < flat.size() / 50);  // compressed
}

TEST_CASE("png: bad sizes name their argument") {
  const Bytes rgb(12, 0);
  auto arg = [&](auto&& f) {
    try {
      f();
    } catch (const rvloss::invalid_argument& e) {
      return e.argument();
    }
    return std::string("(no exception)");
  };
  CHECK(arg([&] { png::encode(0, 4, rgb); }) == "width");
  CHECK(arg([&] { png::encode(4, -1, rgb); }) == "height");
  CHECK(arg([&] { png::encode(2, 3, rgb); }) == "rgb");
  CHECK(arg([&] { png::encode(1 << 14, 1 << 14, rgb); }) == "width");
}

TEST_CASE("png: write() replaces a file whole and leaves nothing behind when it fails") {
  const fs::path dir = fs::temp_directory_path() / "rvloss_test_png_write";
  fs::remove_all(dir);
  fs::create_directories(dir);
  const fs::path path = dir / "picture.png";
  struct Img {
    int width = 2, height = 2;
    Bytes rgb = Bytes(12, 200);
  } img;
  png::write(path.string(), img);
  CHECK(read(path) == png::encode(2, 2, img.rgb));
  img.rgb.assign(12, 7);
  png::write(path.string(), img);
  CHECK(read(path) == png::encode(2, 2, img.rgb));
  CHECK((fs::status(path).permissions() & fs::perms::others_read) != fs::perms::none);
  CHECK(files_starting(dir, "picture.png") == 1);

  CHECK_THROWS_WITH_AS(png::write("/nonexistent-rvloss-dir/picture.png", img),
                       doctest::Contains("/nonexistent-rvloss-dir/picture.png"),
                       std::runtime_error);
  const fs::path sub = dir / "a_folder";  // rename over a folder fails after the data is written
  fs::create_directories(sub / "inside");
  CHECK_THROWS_WITH_AS(png::write(sub.string(), img), doctest::Contains("a_folder"),
                       std::runtime_error);
  CHECK(fs::is_directory(sub / "inside"));
  CHECK(files_starting(dir, "a_folder") == 1);
  CHECK_THROWS_AS(png::write((dir / "x.png").string(), 2, 3, img.rgb), rvloss::invalid_argument);
  CHECK(!fs::exists(dir / "x.png"));
  CHECK(files_starting(dir, "x.png") == 0);
  fs::remove_all(dir);
}
