#pragma once
/// \file io/png.hpp
/// PNG files of 8-bit RGB images, encoded by stb_image_write (Debian: libstb-dev; the tools
/// target finds stb_image_write.h). Its implementation is compiled into every translation unit
/// that includes this header with internal linkage (STB_IMAGE_WRITE_STATIC), so no library is
/// linked; such a unit must not compile stb_image_write's implementation a second time.

#include <stdlib.h>    // mkstemp
#include <sys/stat.h>  // fchmod
#include <unistd.h>    // close, write

#include <cerrno>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <stdexcept>
#include <string>
#include <vector>

#include "rvloss/errors.hpp"

#ifndef INCLUDE_STB_IMAGE_WRITE_H
#define STB_IMAGE_WRITE_STATIC
#define STB_IMAGE_WRITE_IMPLEMENTATION
#define STBI_WRITE_NO_STDIO
#include <stb_image_write.h>
#undef STB_IMAGE_WRITE_IMPLEMENTATION
#undef STB_IMAGE_WRITE_STATIC
#undef STBI_WRITE_NO_STDIO
#else
#error "rvloss/io/png.hpp compiles stb_image_write itself: include it before stb_image_write.h"
#endif

namespace rvloss {
namespace png {

/// PNG file bytes of a `width` by `height` 8-bit RGB image; `rgb` is row-major, top row first,
/// 3 bytes per pixel (3 * width * height bytes). Throws rvloss::invalid_argument for a
/// non-positive size, an image of 2^28 pixels or more, or a wrong `rgb` length.
inline std::vector<std::uint8_t> encode(int width, int height,
                                        const std::vector<std::uint8_t>& rgb) {
  using rvloss::detail::require;
  require(width >= 1, "width", "must be >= 1, got ", width);
  require(height >= 1, "height", "must be >= 1, got ", height);
  const auto pixels = static_cast<std::uint64_t>(width) * static_cast<std::uint64_t>(height);
  require(pixels < (std::uint64_t{1} << 28), "width", "x height must be below 2^28 pixels, got ",
          width, " x ", height);  // stb_image_write counts bytes in int
  const std::size_t need = 3 * static_cast<std::size_t>(pixels);
  require(rgb.size() == need, "rgb", "has ", rgb.size(), " bytes but a ", width, " x ", height,
          " RGB image needs ", need);
  std::vector<std::uint8_t> out;
  const auto append = [](void* context, void* data, int size) {
    auto& bytes = *static_cast<std::vector<std::uint8_t>*>(context);
    const auto* p = static_cast<const std::uint8_t*>(data);
    bytes.insert(bytes.end(), p, p + size);
  };
  if (!stbi_write_png_to_func(append, &out, width, height, 3, rgb.data(), 3 * width))
    throw std::runtime_error("png: stb_image_write could not encode the image");
  return out;
}

/// Writes `bytes` to `path`, all or nothing: into a new file beside it, renamed over `path` once
/// complete (a reader or a crash sees the old file or the whole new one). Throws
/// std::runtime_error naming the path when that fails, leaving no temporary file.
inline void write_file(const std::string& path, const std::vector<std::uint8_t>& bytes) {
  std::string temp = path + ".tmp-rvloss-XXXXXX";
  const int fd = ::mkstemp(temp.data());
  if (fd < 0)
    throw std::runtime_error("png: cannot create a file beside '" + path +
                             "': " + std::strerror(errno));
  ::fchmod(fd, S_IRUSR | S_IWUSR | S_IRGRP | S_IROTH);  // mkstemp's 0600 would hide the picture
  std::size_t done = 0;
  while (done < bytes.size()) {
    const ::ssize_t n = ::write(fd, bytes.data() + done, bytes.size() - done);
    if (n < 0 && errno == EINTR) continue;
    if (n <= 0) break;
    done += static_cast<std::size_t>(n);
  }
  const int err = done == bytes.size() ? 0 : errno;
  if (::close(fd) != 0 || err != 0 || std::rename(temp.c_str(), path.c_str()) != 0) {
    const std::string why = std::strerror(err != 0 ? err : errno);
    std::remove(temp.c_str());
    throw std::runtime_error("png: cannot write '" + path + "': " + why);
  }
}

/// Writes the `width` by `height` RGB image `rgb` (see encode()) as a PNG file at `path`, all or
/// nothing (see write_file()). Throws rvloss::invalid_argument for bad sizes,
/// std::runtime_error when the file cannot be written.
inline void write(const std::string& path, int width, int height,
                  const std::vector<std::uint8_t>& rgb) {
  write_file(path, encode(width, height, rgb));
}

/// Writes any image with members `width`, `height` and `rgb` (e.g. rvloss::bev::Image).
template <class Image>
void write(const std::string& path, const Image& image) {
  write(path, image.width, image.height, image.rgb);
}

}  // namespace png
}  // namespace rvloss
