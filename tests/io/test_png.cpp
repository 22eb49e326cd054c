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

namespace {

namespace png = rvloss::png;
using Bytes = std::vector<std::uint8_t>;

Bytes text(const std::string& s) {
  return Bytes(s.begin(), s.end());
}

std::uint32_t be32(const Bytes& b, std::size_t at) {
  return (std::uint32_t{b[at]} << 24) | (std::uint32_t{b[at + 1]} << 16) |
         (std::uint32_t{b[at + 2]} << 8) | std::uint32_t{b[at + 3]};
}

/// Bitwise CRC-32 without a table: the oracle of png::crc32.
std::uint32_t crc32_bitwise(const Bytes& b) {
  std::uint32_t c = 0xFFFFFFFFu;
  for (std::uint8_t v : b) {
    c ^= v;
    for (int k = 0; k < 8; ++k) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
  }
  return ~c;
}

/// Adler-32 reducing after every byte: the oracle of png::adler32.
std::uint32_t adler32_slow(const Bytes& b) {
  std::uint32_t a = 1, s = 0;
  for (std::uint8_t v : b) {
    a = (a + v) % 65521u;
    s = (s + a) % 65521u;
  }
  return (s << 16) | a;
}

/// Minimal inflater of stored and fixed-Huffman blocks (RFC 1951); fails on anything else.
class Inflater {
 public:
  explicit Inflater(const Bytes& in) : in_(in) {}

  Bytes run() {
    Bytes out;
    bool last = false;
    while (!last) {
      last = bits(1) == 1;
      const std::uint32_t type = bits(2);
      if (type == 0) {
        if (bit_ != 0) bit_ = 0, ++pos_;  // skip to the byte boundary
        REQUIRE(pos_ + 4 <= in_.size());
        const std::uint32_t len = in_[pos_] | (std::uint32_t{in_[pos_ + 1]} << 8);
        const std::uint32_t nlen = in_[pos_ + 2] | (std::uint32_t{in_[pos_ + 3]} << 8);
        REQUIRE(len == (~nlen & 0xFFFFu));
        pos_ += 4;
        REQUIRE(pos_ + len <= in_.size());
        out.insert(out.end(), in_.begin() + static_cast<std::ptrdiff_t>(pos_),
                   in_.begin() + static_cast<std::ptrdiff_t>(pos_ + len));
        pos_ += len;
      } else {
        REQUIRE(type == 1);
        for (;;) {
          const int sym = literal();
          if (sym < 256) {
            out.push_back(static_cast<std::uint8_t>(sym));
            continue;
          }
          if (sym == 256) break;
          static const int lbase[] = {3,  4,  5,  6,   7,   8,   9,   10,  11, 13,
                                      15, 17, 19, 23,  27,  31,  35,  43,  51, 59,
                                      67, 83, 99, 115, 131, 163, 195, 227, 258};
          static const int lextra[] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2,
                                       2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
          REQUIRE(sym <= 285);
          const int li = sym - 257;
          const std::size_t len = static_cast<std::size_t>(lbase[li]) + bits(lextra[li]);
          std::uint32_t dcode = 0;
          for (int k = 0; k < 5; ++k) dcode = (dcode << 1) | bits(1);
          REQUIRE(dcode < 30);
          const std::uint32_t dextra = dcode < 4 ? 0 : dcode / 2 - 1;
          const std::uint32_t dbase = dcode < 4 ? dcode + 1 : ((2u + (dcode & 1u)) << dextra) + 1u;
          const std::size_t dist = dbase + bits(static_cast<int>(dextra));
          REQUIRE(dist >= 1);
          REQUIRE(dist <= 32768);
          REQUIRE(dist <= out.size());
          for (std::size_t k = 0; k < len; ++k) out.push_back(out[out.size() - dist]);
        }
      }
    }
    return out;
  }
  std::size_t consumed() const { return pos_ + (bit_ > 0 ? 1 : 0); }

 private:
  std::uint32_t bits(int n) {
    std::uint32_t v = 0;
    for (int k = 0; k < n; ++k) {
      if (pos_ >= in_.size()) throw std::runtime_error("deflate stream truncated");
      v |= std::uint32_t{(in_[pos_] >> bit_) & 1u} << k;
      if (++bit_ == 8) bit_ = 0, ++pos_;
    }
    return v;
  }
  int literal() {
    std::uint32_t c = 0;
    for (int k = 0; k < 7; ++k) c = (c << 1) | bits(1);
    if (c <= 23) return 256 + static_cast<int>(c);
    c = (c << 1) | bits(1);
    if (c >= 0x30 && c <= 0xBF) return static_cast<int>(c - 0x30);
    if (c >= 0xC0 && c <= 0xC7) return 280 + static_cast<int>(c - 0xC0);
    c = (c << 1) | bits(1);
    REQUIRE(c >= 0x190);
    return 144 + static_cast<int>(c - 0x190);
  }
  const Bytes& in_;
  std::size_t pos_ = 0;
  int bit_ = 0;
};

Bytes zlib_inflate(const Bytes& z) {
  REQUIRE(z.size() >= 6);
  CHECK(z[0] == 0x78);
  CHECK((z[0] * 256 + z[1]) % 31 == 0);
  CHECK((z[1] & 0x20) == 0);  // no preset dictionary
  const Bytes body(z.begin() + 2, z.end() - 4);
  Inflater inf(body);
  Bytes out = inf.run();
  CHECK(inf.consumed() == body.size());
  CHECK(be32(z, z.size() - 4) == adler32_slow(out));
  return out;
}

struct Chunk {
  std::string type;
  Bytes data;
};

/// Chunks of a PNG file, checking the signature and every CRC.
std::vector<Chunk> chunks(const Bytes& file) {
  const Bytes sig{0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  REQUIRE(file.size() >= 8);
  REQUIRE(Bytes(file.begin(), file.begin() + 8) == sig);
  std::vector<Chunk> out;
  std::size_t at = 8;
  while (at < file.size()) {
    REQUIRE(at + 12 <= file.size());
    const std::size_t len = be32(file, at);
    REQUIRE(at + 12 + len <= file.size());
    const Bytes typed(file.begin() + static_cast<std::ptrdiff_t>(at + 4),
                      file.begin() + static_cast<std::ptrdiff_t>(at + 8 + len));
    CHECK(be32(file, at + 8 + len) == crc32_bitwise(typed));
    out.push_back(
        {std::string(typed.begin(), typed.begin() + 4), Bytes(typed.begin() + 4, typed.end())});
    at += 12 + len;
  }
  return out;
}

/// Decodes a file written by png::encode: 8-bit RGB, filter 0 rows.
Bytes decode(const Bytes& file, int& width, int& height, std::size_t* idat_count = nullptr) {
  const std::vector<Chunk> cs = chunks(file);
  REQUIRE(cs.size() >= 3);
  REQUIRE(cs.front().type == "IHDR");
  REQUIRE(cs.front().data.size() == 13);
  CHECK(cs.back().type == "IEND");
  CHECK(cs.back().data.empty());
  width = static_cast<int>(be32(cs.front().data, 0));
  height = static_cast<int>(be32(cs.front().data, 4));
  CHECK(Bytes(cs.front().data.begin() + 8, cs.front().data.end()) == Bytes{8, 2, 0, 0, 0});
  Bytes z;
  std::size_t n = 0;
  for (std::size_t i = 1; i + 1 < cs.size(); ++i) {
    CHECK(cs[i].type == "IDAT");
    z.insert(z.end(), cs[i].data.begin(), cs[i].data.end());
    ++n;
  }
  if (idat_count) *idat_count = n;
  const Bytes raw = zlib_inflate(z);
  const std::size_t row = 3 * static_cast<std::size_t>(width);
  REQUIRE(raw.size() == (row + 1) * static_cast<std::size_t>(height));
  Bytes rgb;
  for (int y = 0; y < height; ++y) {
    const std::size_t at = (row + 1) * static_cast<std::size_t>(y);
    CHECK(raw[at] == 0);
    rgb.insert(rgb.end(), raw.begin() + static_cast<std::ptrdiff_t>(at + 1),
               raw.begin() + static_cast<std::ptrdiff_t>(at + 1 + row));
  }
  return rgb;
}

Bytes random_bytes(std::size_t n, std::uint64_t seed, int alphabet = 256) {
  rvloss::SplitMix64 rng(seed);
  Bytes b(n);
  for (auto& v : b)
    v = static_cast<std::uint8_t>(rng.next() % static_cast<std::uint64_t>(alphabet));
  return b;
}

}  // namespace

TEST_CASE("png: crc32 and adler32 match known values") {
  CHECK(png::crc32(nullptr, 0) == 0u);
  const Bytes digits = text("123456789");
  CHECK(png::crc32(digits.data(), digits.size()) == 0xCBF43926u);
  const Bytes fox = text("The quick brown fox jumps over the lazy dog");
  CHECK(png::crc32(fox.data(), fox.size()) == 0x414FA339u);
  const Bytes iend = text("IEND");
  CHECK(png::crc32(iend.data(), iend.size()) == 0xAE426082u);
  // continuing a CRC over a split buffer gives the CRC of the whole
  CHECK(png::crc32(fox.data() + 10, fox.size() - 10, png::crc32(fox.data(), 10)) == 0x414FA339u);

  CHECK(png::adler32(nullptr, 0) == 1u);
  const Bytes wiki = text("Wikipedia");
  CHECK(png::adler32(wiki.data(), wiki.size()) == 0x11E60398u);
  CHECK(png::adler32(fox.data(), fox.size()) == 0x5BDC0FDAu);

  // long inputs against the bitwise / per-byte oracles (0xFF runs stress the modulo reduction)
  for (const Bytes& b : {Bytes(100000, 0xFF), random_bytes(70001, 3)}) {
    CHECK(png::crc32(b.data(), b.size()) == crc32_bitwise(b));
    CHECK(png::adler32(b.data(), b.size()) == adler32_slow(b));
    CHECK(png::adler32(b.data() + 6000, b.size() - 6000, png::adler32(b.data(), 6000)) ==
          adler32_slow(b));
  }
}

TEST_CASE("png: deflate round trips through an independent inflater") {
  std::vector<Bytes> inputs = {
      Bytes{},        Bytes{42},       Bytes{1, 2},           text("abcabcabcabcabcabc"),
      Bytes(1000, 7), Bytes(70000, 0), random_bytes(5000, 1), random_bytes(100000, 2, 3)};
  // lengths 3..258 and distances up to the 32 KiB window: a random block repeated at a gap
  Bytes far = random_bytes(40000, 9);
  for (std::size_t i = 32768; i < far.size(); ++i) far[i] = far[i - 32768];
  inputs.push_back(far);
  Bytes varied;
  for (int len = 1; len <= 300; ++len) {
    const Bytes piece =
        random_bytes(static_cast<std::size_t>(len), static_cast<std::uint64_t>(len));
    varied.insert(varied.end(), piece.begin(), piece.end());
    varied.insert(varied.end(), piece.begin(), piece.end());
  }
  inputs.push_back(varied);
  for (const Bytes& in : inputs) {
    for (png::Blocks blocks : {png::Blocks::stored, png::Blocks::fixed}) {
      CAPTURE(in.size());
      CAPTURE(blocks == png::Blocks::stored);
      const Bytes z = png::zlib_compress(in.data(), in.size(), blocks);
      CHECK(zlib_inflate(z) == in);
    }
  }
  // stored blocks hold at most 65535 bytes: 70000 bytes need two, 5 bytes of header each
  CHECK(png::deflate(inputs[5].data(), inputs[5].size(), png::Blocks::stored).size() ==
        70000u + 10u);
  // runs compress: a 70000-byte run is 272 matches of 13 bits
  CHECK(png::deflate(inputs[5].data(), inputs[5].size()).size() < 460u);
}

TEST_CASE("png: encode writes signature, IHDR, IDAT, IEND and decodes to the pixels") {
  for (png::Blocks blocks : {png::Blocks::fixed, png::Blocks::stored}) {
    for (auto wh : {std::pair<int, int>{1, 1}, {3, 2}, {17, 5}, {200, 130}}) {
      const Bytes rgb = random_bytes(3 * static_cast<std::size_t>(wh.first * wh.second),
                                     static_cast<std::uint64_t>(wh.first), 4);
      png::EncodeOptions o;
      o.blocks = blocks;
      const Bytes file = png::encode(wh.first, wh.second, rgb, o);
      int w = 0, h = 0;
      std::size_t idats = 0;
      CHECK(decode(file, w, h, &idats) == rgb);
      CHECK(w == wh.first);
      CHECK(h == wh.second);
      CHECK(idats == 1u);
      // the first chunk is IHDR at offset 8 with length 13
      CHECK(be32(file, 8) == 13u);
      CHECK(std::string(file.begin() + 12, file.begin() + 16) == "IHDR");
      // the file ends with the fixed IEND chunk
      const Bytes tail(file.end() - 12, file.end());
      CHECK(tail == Bytes{0, 0, 0, 0, 'I', 'E', 'N', 'D', 0xAE, 0x42, 0x60, 0x82});
    }
  }
  SUBCASE("a long stream is split over several IDAT chunks") {
    const Bytes rgb = random_bytes(3 * 64 * 64, 5);
    png::EncodeOptions o;
    o.idat_bytes = 1000;
    const Bytes file = png::encode(64, 64, rgb, o);
    int w = 0, h = 0;
    std::size_t idats = 0;
    CHECK(decode(file, w, h, &idats) == rgb);
    CHECK(idats > 5u);
  }
}

TEST_CASE("png: bad sizes and unwritable files") {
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
  CHECK(arg([&] {
          png::encode(2, 2, rgb, png::EncodeOptions{png::Blocks::fixed, 0});
        }) == "options.idat_bytes");

  const std::string bad = "/nonexistent-rvloss-dir/picture.png";
  CHECK_THROWS_WITH_AS(png::write(bad, 2, 2, rgb),
                       doctest::Contains("/nonexistent-rvloss-dir/picture.png"),
                       std::runtime_error);

  const auto path = std::filesystem::temp_directory_path() / "rvloss_test_png_write.png";
  struct Img {
    int width = 2, height = 2;
    Bytes rgb = Bytes(12, 200);
  } img;
  png::write(path.string(), img);
  std::ifstream in(path, std::ios::binary);
  const Bytes file((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  CHECK(file == png::encode(2, 2, img.rgb));
  std::filesystem::remove(path);
}
