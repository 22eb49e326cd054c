#pragma once
/// \file io/png.hpp
/// A small PNG encoder for 8-bit RGB images: signature, IHDR, IDAT (a zlib stream of deflate
/// blocks, either stored or fixed-Huffman with greedy LZ77 matching), IEND. CRC-32 (PNG,
/// zlib) and Adler-32 (zlib) are computed here; no third-party code.

#include <array>
#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "rvloss/errors.hpp"

namespace rvloss {
namespace png {

/// CRC-32 of `n` bytes (ISO-HDLC, reflected polynomial 0xEDB88320), continuing from `crc`
/// (the CRC of the preceding bytes, 0 to start). crc32("123456789") = 0xCBF43926.
inline std::uint32_t crc32(const std::uint8_t* data, std::size_t n, std::uint32_t crc = 0) {
  static const std::array<std::uint32_t, 256> table = [] {
    std::array<std::uint32_t, 256> t{};
    for (std::uint32_t i = 0; i < 256; ++i) {
      std::uint32_t c = i;
      for (int b = 0; b < 8; ++b) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
      t[i] = c;
    }
    return t;
  }();
  crc = ~crc;
  for (std::size_t i = 0; i < n; ++i) crc = table[(crc ^ data[i]) & 0xFFu] ^ (crc >> 8);
  return ~crc;
}

/// Adler-32 of `n` bytes continuing from `adler` (1 to start). adler32("Wikipedia") = 0x11E60398.
inline std::uint32_t adler32(const std::uint8_t* data, std::size_t n, std::uint32_t adler = 1) {
  constexpr std::uint32_t kMod = 65521;
  std::uint32_t a = adler & 0xFFFFu, b = adler >> 16;
  while (n > 0) {
    const std::size_t chunk = n < 5552 ? n : 5552;  // largest run without 32-bit overflow
    for (std::size_t i = 0; i < chunk; ++i) {
      a += data[i];
      b += a;
    }
    a %= kMod;
    b %= kMod;
    data += chunk;
    n -= chunk;
  }
  return (b << 16) | a;
}

/// Deflate block type written by the encoder.
enum class Blocks {
  stored,  ///< uncompressed blocks of at most 65535 bytes
  fixed    ///< one block with the fixed Huffman code and LZ77 matches (32 KiB window)
};

/// Encoder settings.
struct EncodeOptions {
  Blocks blocks = Blocks::fixed;      ///< deflate block type
  std::size_t idat_bytes = 1u << 20;  ///< largest IDAT chunk payload (>= 1); longer streams split
};

namespace detail {

/// Bits written least-significant first, as deflate packs them.
class BitWriter {
 public:
  explicit BitWriter(std::vector<std::uint8_t>& out) : out_(out) {}
  /// Appends the low `n` (<= 32) bits of `v`, first bit first.
  void bits(std::uint32_t v, int n) {
    acc_ |= static_cast<std::uint64_t>(v) << count_;
    count_ += n;
    while (count_ >= 8) {
      out_.push_back(static_cast<std::uint8_t>(acc_ & 0xFFu));
      acc_ >>= 8;
      count_ -= 8;
    }
  }
  /// Appends a Huffman code of `n` bits, most-significant bit first.
  void code(std::uint32_t c, int n) {
    std::uint32_t r = 0;
    for (int i = 0; i < n; ++i) r |= ((c >> i) & 1u) << (n - 1 - i);
    bits(r, n);
  }
  /// Pads with zero bits to the next byte boundary.
  void align() {
    if (count_ > 0) bits(0, 8 - count_);
  }

 private:
  std::vector<std::uint8_t>& out_;
  std::uint64_t acc_ = 0;
  int count_ = 0;
};

/// Fixed-Huffman literal/length symbol `s` (0..287).
inline void fixed_symbol(BitWriter& w, int s) {
  const auto u = static_cast<std::uint32_t>(s);
  if (s < 144)
    w.code(0x30u + u, 8);
  else if (s < 256)
    w.code(0x190u + (u - 144u), 9);
  else if (s < 280)
    w.code(u - 256u, 7);
  else
    w.code(0xC0u + (u - 280u), 8);
}

constexpr int kLengthBase[29] = {3,  4,  5,  6,  7,  8,  9,  10, 11,  13,  15,  17,  19,  23, 27,
                                 31, 35, 43, 51, 59, 67, 83, 99, 115, 131, 163, 195, 227, 258};
constexpr int kLengthExtra[29] = {0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1, 2, 2, 2,
                                  2, 3, 3, 3, 3, 4, 4, 4, 4, 5, 5, 5, 5, 0};
constexpr int kDistBase[30] = {1,    2,    3,    4,    5,    7,    9,    13,    17,    25,
                               33,   49,   65,   97,   129,  193,  257,  385,   513,   769,
                               1025, 1537, 2049, 3073, 4097, 6145, 8193, 12289, 16385, 24577};
constexpr int kDistExtra[30] = {0, 0, 0, 0, 1, 1, 2, 2,  3,  3,  4,  4,  5,  5,  6,
                                6, 7, 7, 8, 8, 9, 9, 10, 10, 11, 11, 12, 12, 13, 13};

inline void fixed_match(BitWriter& w, int length, int distance) {
  int lc = 28;
  while (kLengthBase[lc] > length) --lc;
  fixed_symbol(w, 257 + lc);
  if (kLengthExtra[lc] > 0)
    w.bits(static_cast<std::uint32_t>(length - kLengthBase[lc]), kLengthExtra[lc]);
  int dc = 29;
  while (kDistBase[dc] > distance) --dc;
  w.code(static_cast<std::uint32_t>(dc), 5);
  if (kDistExtra[dc] > 0)
    w.bits(static_cast<std::uint32_t>(distance - kDistBase[dc]), kDistExtra[dc]);
}

inline void deflate_stored(const std::uint8_t* data, std::size_t n,
                           std::vector<std::uint8_t>& out) {
  std::size_t pos = 0;
  do {
    const std::size_t len = n - pos < 65535 ? n - pos : 65535;
    const bool last = pos + len == n;
    out.push_back(last ? 1 : 0);  // BFINAL, BTYPE = 00, then padding to the byte boundary
    out.push_back(static_cast<std::uint8_t>(len & 0xFFu));
    out.push_back(static_cast<std::uint8_t>(len >> 8));
    out.push_back(static_cast<std::uint8_t>(~len & 0xFFu));
    out.push_back(static_cast<std::uint8_t>((~len >> 8) & 0xFFu));
    out.insert(out.end(), data + pos, data + pos + len);
    pos += len;
  } while (pos < n);
}

/// One final fixed-Huffman block; greedy LZ77 over hash chains of 3-byte prefixes.
inline void deflate_fixed(const std::uint8_t* data, std::size_t n, std::vector<std::uint8_t>& out) {
  constexpr std::size_t kWindow = 32768, kMinMatch = 3, kMaxMatch = 258;
  constexpr int kHashBits = 15, kMaxChain = 64;
  constexpr std::size_t kNone = ~std::size_t{0};
  BitWriter w(out);
  w.bits(1, 1);  // BFINAL
  w.bits(1, 2);  // BTYPE = 01, fixed Huffman
  std::vector<std::size_t> head(std::size_t{1} << kHashBits, kNone), prev(kWindow, kNone);
  auto hash = [&](std::size_t i) {
    const std::uint32_t v = (std::uint32_t{data[i]} << 16) | (std::uint32_t{data[i + 1]} << 8) |
                            std::uint32_t{data[i + 2]};
    return static_cast<std::size_t>((v * 2654435761u) >> (32 - kHashBits));
  };
  auto insert = [&](std::size_t i) {
    if (i + kMinMatch > n) return;
    const std::size_t h = hash(i);
    prev[i % kWindow] = head[h];
    head[h] = i;
  };
  std::size_t i = 0;
  while (i < n) {
    std::size_t best_len = 0, best_dist = 0;
    if (i + kMinMatch <= n) {
      const std::size_t limit = n - i < kMaxMatch ? n - i : kMaxMatch;
      std::size_t cand = head[hash(i)];
      for (int chain = 0; chain < kMaxChain && cand != kNone && i - cand <= kWindow; ++chain) {
        std::size_t len = 0;
        while (len < limit && data[cand + len] == data[i + len]) ++len;
        if (len > best_len) {
          best_len = len;
          best_dist = i - cand;
          if (len == limit) break;
        }
        const std::size_t next = prev[cand % kWindow];
        if (next == kNone || next >= cand) break;
        cand = next;
      }
    }
    if (best_len >= kMinMatch) {
      fixed_match(w, static_cast<int>(best_len), static_cast<int>(best_dist));
      for (std::size_t k = 0; k < best_len; ++k) insert(i + k);
      i += best_len;
    } else {
      fixed_symbol(w, data[i]);
      insert(i);
      ++i;
    }
  }
  fixed_symbol(w, 256);
  w.align();
}

inline void put_u32be(std::vector<std::uint8_t>& out, std::uint32_t v) {
  for (int s = 24; s >= 0; s -= 8) out.push_back(static_cast<std::uint8_t>((v >> s) & 0xFFu));
}

inline void put_chunk(std::vector<std::uint8_t>& out, const char type[4], const std::uint8_t* data,
                      std::size_t n) {
  put_u32be(out, static_cast<std::uint32_t>(n));
  const std::size_t start = out.size();
  out.insert(out.end(), type, type + 4);
  if (n > 0) out.insert(out.end(), data, data + n);
  put_u32be(out, crc32(out.data() + start, n + 4));
}

}  // namespace detail

/// Raw deflate stream (RFC 1951) of `n` bytes.
inline std::vector<std::uint8_t> deflate(const std::uint8_t* data, std::size_t n,
                                         Blocks blocks = Blocks::fixed) {
  std::vector<std::uint8_t> out;
  if (blocks == Blocks::stored)
    detail::deflate_stored(data, n, out);
  else
    detail::deflate_fixed(data, n, out);
  return out;
}

/// zlib stream (RFC 1950): header 0x78 0x01 (deflate, 32 KiB window), deflate blocks, Adler-32.
inline std::vector<std::uint8_t> zlib_compress(const std::uint8_t* data, std::size_t n,
                                               Blocks blocks = Blocks::fixed) {
  std::vector<std::uint8_t> out{0x78, 0x01};
  const std::vector<std::uint8_t> body = deflate(data, n, blocks);
  out.insert(out.end(), body.begin(), body.end());
  detail::put_u32be(out, adler32(data, n));
  return out;
}

/// PNG file bytes of a `width` by `height` 8-bit RGB image; `rgb` is row-major, top row first,
/// 3 bytes per pixel (3 * width * height bytes). Every row uses filter type 0 (none).
/// Throws rvloss::invalid_argument for a non-positive or too large size, a wrong `rgb` length
/// or `options.idat_bytes` = 0.
inline std::vector<std::uint8_t> encode(int width, int height, const std::vector<std::uint8_t>& rgb,
                                        const EncodeOptions& options = {}) {
  using rvloss::detail::require;
  require(width >= 1 && width <= (1 << 24), "width", "must be in [1, 2^24], got ", width);
  require(height >= 1 && height <= (1 << 24), "height", "must be in [1, 2^24], got ", height);
  const std::size_t row = 3 * static_cast<std::size_t>(width);
  require(rgb.size() == row * static_cast<std::size_t>(height), "rgb", "has ", rgb.size(),
          " bytes but a ", width, " x ", height, " RGB image needs ", row * std::size_t(height));
  require(options.idat_bytes >= 1 && options.idat_bytes <= 0x7FFFFFFFu, "options.idat_bytes",
          "must be in [1, 2^31 - 1], got ", options.idat_bytes);
  std::vector<std::uint8_t> raw;
  raw.reserve((row + 1) * static_cast<std::size_t>(height));
  for (int y = 0; y < height; ++y) {
    raw.push_back(0);
    const auto* src = rgb.data() + row * static_cast<std::size_t>(y);
    raw.insert(raw.end(), src, src + row);
  }
  const std::vector<std::uint8_t> z = zlib_compress(raw.data(), raw.size(), options.blocks);

  std::vector<std::uint8_t> out{0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  std::vector<std::uint8_t> ihdr;
  detail::put_u32be(ihdr, static_cast<std::uint32_t>(width));
  detail::put_u32be(ihdr, static_cast<std::uint32_t>(height));
  ihdr.insert(ihdr.end(),
              {8, 2, 0, 0, 0});  // bit depth 8, truecolour, deflate, filter 0, no interlace
  detail::put_chunk(out, "IHDR", ihdr.data(), ihdr.size());
  for (std::size_t pos = 0; pos < z.size(); pos += options.idat_bytes) {
    const std::size_t len =
        z.size() - pos < options.idat_bytes ? z.size() - pos : options.idat_bytes;
    detail::put_chunk(out, "IDAT", z.data() + pos, len);
  }
  detail::put_chunk(out, "IEND", nullptr, 0);
  return out;
}

/// Writes `bytes` to `path`; throws std::runtime_error naming the path when that fails.
inline void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  std::FILE* f = std::fopen(path.c_str(), "wb");
  if (!f)
    throw std::runtime_error("png: cannot open '" + path +
                             "' for writing: " + std::strerror(errno));
  const bool wrote = std::fwrite(bytes.data(), 1, bytes.size(), f) == bytes.size();
  const bool closed = std::fclose(f) == 0;
  if (!wrote || !closed) throw std::runtime_error("png: cannot write '" + path + "'");
}

/// Writes the `width` by `height` RGB image `rgb` (see encode()) as a PNG file at `path`.
/// Throws rvloss::invalid_argument for bad sizes, std::runtime_error when the file cannot be
/// written.
inline void write(const std::string& path, int width, int height,
                  const std::vector<std::uint8_t>& rgb, const EncodeOptions& options = {}) {
  write_file(path, encode(width, height, rgb, options));
}

/// Writes any image with members `width`, `height` and `rgb` (e.g. rvloss::bev::Image).
template <class Image>
void write(const std::string& path, const Image& image, const EncodeOptions& options = {}) {
  write(path, image.width, image.height, image.rgb, options);
}

}  // namespace png
}  // namespace rvloss
