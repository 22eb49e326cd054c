#pragma once
/// \file viz/bev.hpp
/// Bird's-eye-view pictures of scene flow: one panel per flow, coloured the usual way (hue =
/// direction of (fx, fy), saturation = magnitude / max_magnitude, value 1; static points grey),
/// panels side by side under titles in a built-in 5 x 7 bitmap font, with a colour-wheel legend.
///
/// Orientation: +x to the right, +y up; the panel's centre is the origin. Hue 0 deg (red) is
/// +x, 90 deg (yellow-green) +y, 180 deg (cyan) -x, 270 deg (violet) -y.

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <string>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/io/png.hpp"
#include "rvloss/points/checks.hpp"
#include "rvloss/points/traits.hpp"

namespace rvloss {
namespace bev {

/// Rendering options. Units: metres, metres per frame.
struct Options {
  double half_extent = 51.2;       ///< panel covers |x|, |y| <= half_extent around the origin (m)
  double resolution = 0.1;         ///< metres per pixel
  double max_magnitude = 2.0;      ///< flow magnitude (m/frame) at full saturation
  double static_threshold = 0.05;  ///< below this magnitude a point is drawn grey (m/frame)
  int point_radius = 0;            ///< 0 = one pixel per point, 1 = 3x3 dot, ...
};

/// An 8-bit RGB image, row-major, 3 bytes per pixel.
struct Image {
  int width = 0, height = 0;
  std::vector<std::uint8_t> rgb;
};

using Color = std::array<std::uint8_t, 3>;

constexpr Color kBackground = {16, 16, 16};  ///< panel background
constexpr Color kStatic = {128, 128, 128};   ///< points with magnitude < static_threshold
constexpr Color kPaper = {255, 255, 255};    ///< figure background around the panels
constexpr Color kInk = {0, 0, 0};            ///< title and legend text
constexpr int kMaxPanelSide = 16384;         ///< largest panel width/height in pixels

namespace detail {

inline void check_options(const Options& o) {
  using rvloss::detail::require;
  require(std::isfinite(o.half_extent) && o.half_extent > 0, "opt.half_extent",
          "must be finite and > 0, got ", o.half_extent);
  require(std::isfinite(o.resolution) && o.resolution > 0, "opt.resolution",
          "must be finite and > 0, got ", o.resolution);
  require(std::isfinite(o.max_magnitude) && o.max_magnitude > 0, "opt.max_magnitude",
          "must be finite and > 0, got ", o.max_magnitude);
  require(std::isfinite(o.static_threshold) && o.static_threshold >= 0, "opt.static_threshold",
          "must be finite and >= 0, got ", o.static_threshold);
  require(o.point_radius >= 0 && o.point_radius <= 64, "opt.point_radius",
          "must be in [0, 64], got ", o.point_radius);
  require(2 * o.half_extent / o.resolution <= kMaxPanelSide, "opt.resolution",
          "gives a panel wider than ", kMaxPanelSide, " pixels");
}

/// Panel side in pixels: ceil(2 half_extent / resolution), tolerant to rounding (51.2 / 0.1).
inline int panel_side(const Options& o) {
  const double s = 2 * o.half_extent / o.resolution;
  return std::max(1, static_cast<int>(std::ceil(s - 1e-9 * std::max(1.0, s))));
}

/// RGB of hue `h` (degrees, any value) at saturation `s` in [0, 1] and value 1.
inline Color hsv(double h, double s) {
  h = std::fmod(h, 360.0);
  if (h < 0) h += 360.0;
  const double hp = h / 60.0;
  const double x = 1.0 - std::abs(std::fmod(hp, 2.0) - 1.0);
  double c[3];
  switch (std::min(5, static_cast<int>(hp))) {
    case 0:
      c[0] = 1, c[1] = x, c[2] = 0;
      break;
    case 1:
      c[0] = x, c[1] = 1, c[2] = 0;
      break;
    case 2:
      c[0] = 0, c[1] = 1, c[2] = x;
      break;
    case 3:
      c[0] = 0, c[1] = x, c[2] = 1;
      break;
    case 4:
      c[0] = x, c[1] = 0, c[2] = 1;
      break;
    default:
      c[0] = 1, c[1] = 0, c[2] = x;
      break;
  }
  Color out{};
  for (int k = 0; k < 3; ++k)
    out[static_cast<std::size_t>(k)] =
        static_cast<std::uint8_t>(std::lround(255.0 * (1.0 - s + s * c[k])));
  return out;
}

inline void fill(Image& img, Color c) {
  img.rgb.resize(3 * static_cast<std::size_t>(img.width) * static_cast<std::size_t>(img.height));
  for (std::size_t i = 0; i < img.rgb.size(); i += 3) {
    img.rgb[i] = c[0];
    img.rgb[i + 1] = c[1];
    img.rgb[i + 2] = c[2];
  }
}

inline void put(Image& img, int x, int y, Color c) {
  if (x < 0 || y < 0 || x >= img.width || y >= img.height) return;
  const std::size_t i = 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(img.width) +
                             static_cast<std::size_t>(x));
  img.rgb[i] = c[0];
  img.rgb[i + 1] = c[1];
  img.rgb[i + 2] = c[2];
}

/// flow_color() without the checks (render() validates once).
inline Color flow_color_unchecked(double fx, double fy, const Options& opt) {
  const double m = std::hypot(fx, fy);
  if (m < opt.static_threshold) return kStatic;
  const double hue = m > 0 ? std::atan2(fy, fx) * (180.0 / 3.14159265358979323846) : 0.0;
  return hsv(hue, std::min(1.0, m / opt.max_magnitude));
}

/// Rows of a glyph of the 5 x 7 font: 35 characters, '#' = ink, row by row from the top.
struct Glyph {
  char c;
  const char* rows;
};

// clang-format off
constexpr Glyph kFont[] = {
  {' ', "..................................."},
  {'A', ".###.#...##...#######...##...##...#"},
  {'B', "####.#...##...#####.#...##...#####."},
  {'C', ".###.#...##....#....#....#...#.###."},
  {'D', "####.#...##...##...##...##...#####."},
  {'E', "######....#....####.#....#....#####"},
  {'F', "######....#....####.#....#....#...."},
  {'G', ".###.#...##....#.####...##...#.####"},
  {'H', "#...##...##...#######...##...##...#"},
  {'I', ".###...#....#....#....#....#...###."},
  {'J', "..###...#....#....#....#.#..#..##.."},
  {'K', "#...##..#.#.#..##...#.#..#..#.#...#"},
  {'L', "#....#....#....#....#....#....#####"},
  {'M', "#...###.###.#.##.#.##...##...##...#"},
  {'N', "#...##...###..##.#.##..###...##...#"},
  {'O', ".###.#...##...##...##...##...#.###."},
  {'P', "####.#...##...#####.#....#....#...."},
  {'Q', ".###.#...##...##...##.#.##..#..##.#"},
  {'R', "####.#...##...#####.#.#..#..#.#...#"},
  {'S', ".#####....#.....###.....#....#####."},
  {'T', "#####..#....#....#....#....#....#.."},
  {'U', "#...##...##...##...##...##...#.###."},
  {'V', "#...##...##...##...##...#.#.#...#.."},
  {'W', "#...##...##...##.#.##.#.##.#.#.#.#."},
  {'X', "#...##...#.#.#...#...#.#.#...##...#"},
  {'Y', "#...##...#.#.#...#....#....#....#.."},
  {'Z', "#####....#...#...#...#...#....#####"},
  {'0', ".###.#...##..###.#.###..##...#.###."},
  {'1', "..#...##....#....#....#....#...###."},
  {'2', ".###.#...#....#...#...#...#...#####"},
  {'3', "#####...#...#.....#.....##...#.###."},
  {'4', "...#...##..#.#.#..#.#####...#....#."},
  {'5', "######....####.....#....##...#.###."},
  {'6', "..##..#...#....####.#...##...#.###."},
  {'7', "#####....#...#...#...#....#....#..."},
  {'8', ".###.#...##...#.###.#...##...#.###."},
  {'9', ".###.#...##...#.####....#...#..##.."},
  {'-', "...............#####..............."},
  {'/', ".........#...#...#...#...#........."},
  {'.', "..........................##...##.."},
  {'+', ".......#....#..#####..#....#......."},
  {':', "......##...##........##...##......."},
  {'=', "..........#####.....#####.........."},
  {'(', "...#...#...#....#....#.....#.....#."},
  {')', ".#.....#.....#....#....#...#...#..."},
  {',', ".....................##....#...#..."},
  {'_', "..............................#####"},
  {'%', "##...##..#...#...#...#...#..##...##"},
  {'?', ".###.#...#....#...#...#.........#.."},
  {'|', "..#....#....#....#....#....#....#.."},
  {'\'', "..#....#..........................."},
  {'<', "...#...#...#...#.....#.....#.....#."},
  {'>', ".#.....#.....#.....#...#...#...#..."},
  {'*', ".......#..#.#.#.###.#.#.#..#......."},
};
// clang-format on

/// Glyph of `c`; lower case maps to upper case, anything else missing to '?'.
inline const char* glyph(char c) {
  if (c >= 'a' && c <= 'z') c = static_cast<char>(c - 'a' + 'A');
  for (const Glyph& g : kFont)
    if (g.c == c) return g.rows;
  return glyph('?');
}

}  // namespace detail

/// Width in pixels of `text` in the built-in font at integer `scale` (6 * scale per character,
/// less the trailing gap); 0 for empty text.
inline int text_width(const std::string& text, int scale) {
  return text.empty() ? 0 : (6 * static_cast<int>(text.size()) - 1) * scale;
}

/// Height in pixels of one line of text at `scale`.
inline int text_height(int scale) {
  return 7 * scale;
}

/// Draws `text` with its top-left corner at pixel (x, y), each font pixel a `scale` x `scale`
/// square, clipped to the image. Lower case is drawn as upper case; characters outside the
/// font (A-Z, 0-9, space and - / . + : = ( ) , _ % ? | ' < > *) are drawn as '?'.
inline void draw_text(Image& img, int x, int y, const std::string& text, int scale, Color c) {
  for (std::size_t k = 0; k < text.size(); ++k) {
    const char* rows = detail::glyph(text[k]);
    const int x0 = x + 6 * scale * static_cast<int>(k);
    for (int r = 0; r < 7; ++r)
      for (int col = 0; col < 5; ++col)
        if (rows[5 * r + col] == '#')
          for (int dy = 0; dy < scale; ++dy)
            for (int dx = 0; dx < scale; ++dx)
              detail::put(img, x0 + col * scale + dx, y + r * scale + dy, c);
  }
}

/// Colour of one flow vector (hue = direction of (fx, fy), saturation = magnitude / max_magnitude,
/// grey when static). Magnitude = |(fx, fy)| (m/frame), saturation clamped to 1. Throws
/// rvloss::invalid_argument for non-finite `fx`/`fy` or bad options.
inline std::array<std::uint8_t, 3> flow_color(double fx, double fy, const Options& opt) {
  detail::check_options(opt);
  rvloss::detail::require(std::isfinite(fx), "fx", "is not finite");
  rvloss::detail::require(std::isfinite(fy), "fy", "is not finite");
  return detail::flow_color_unchecked(fx, fy, opt);
}

/// Bird's-eye view of the flow `F` (#P by 3) of cloud `P` (#P by 3), any cloud type of points.hpp.
/// The panel is ceil(2 half_extent / resolution) pixels square on kBackground; point (x, y)
/// falls in column floor((x + half_extent) / resolution) and row floor((half_extent - y) /
/// resolution) (the edge |x| = half_extent goes to the outermost pixel); points with |x| or |y|
/// beyond half_extent are skipped, z is ignored. Static points are drawn first, then moving ones,
/// each in index order. Throws rvloss::invalid_argument naming "P", "F" or the option.
template <class CloudP, class CloudF>
Image render(const CloudP& P, const CloudF& F, const Options& opt = {}) {
  detail::check_options(opt);
  rvloss::detail::check_cloud(P, "P");
  rvloss::detail::check_cloud(F, "F", traits::size(P), "P");
  Image img;
  img.width = img.height = detail::panel_side(opt);
  detail::fill(img, kBackground);
  const Eigen::Index n = traits::size(P);
  const int r = opt.point_radius;
  for (int pass = 0; pass < 2; ++pass) {
    for (Eigen::Index i = 0; i < n; ++i) {
      const Eigen::Vector3d p = traits::point(P, i).template cast<double>();
      const Eigen::Vector3d f = traits::point(F, i).template cast<double>();
      const bool moving = std::hypot(f.x(), f.y()) >= opt.static_threshold;
      if (moving != (pass == 1)) continue;
      if (!(std::abs(p.x()) <= opt.half_extent && std::abs(p.y()) <= opt.half_extent)) continue;
      const int cx = std::min(
          img.width - 1, static_cast<int>(std::floor((p.x() + opt.half_extent) / opt.resolution)));
      const int cy = std::min(
          img.height - 1, static_cast<int>(std::floor((opt.half_extent - p.y()) / opt.resolution)));
      const Color c = detail::flow_color_unchecked(f.x(), f.y(), opt);
      for (int dy = -r; dy <= r; ++dy)
        for (int dx = -r; dx <= r; ++dx) detail::put(img, cx + dx, cy + dy, c);
    }
  }
  return img;
}

/// Colour wheel of `diameter` pixels on kBackground: the colour at offset (dx, dy) from the
/// centre (+y up) is flow_color of (dx, dy) / radius at full-scale magnitude 1, no static grey.
inline Image color_wheel(int diameter) {
  rvloss::detail::require(diameter >= 1 && diameter <= kMaxPanelSide, "diameter", "must be in [1, ",
                          kMaxPanelSide, "], got ", diameter);
  Image img;
  img.width = img.height = diameter;
  detail::fill(img, kBackground);
  Options unit;
  unit.max_magnitude = 1.0;
  unit.static_threshold = 0.0;
  const double radius = 0.5 * diameter;
  for (int y = 0; y < diameter; ++y)
    for (int x = 0; x < diameter; ++x) {
      const double dx = (x + 0.5 - radius) / radius, dy = (radius - y - 0.5) / radius;
      if (dx * dx + dy * dy <= 1.0)
        detail::put(img, x, y, detail::flow_color_unchecked(dx, dy, unit));
    }
  return img;
}

/// Panels side by side with a title above each (built-in bitmap font) and a colour-wheel
/// legend on the right, captioned with `legend_caption` lines (may be empty). Panels are
/// top-aligned on kPaper, titles in kInk; the font scale grows with the tallest panel
/// (max(1, height / 256)). `titles` is empty (no titles) or one per panel. Throws
/// rvloss::invalid_argument naming "panels" (empty, a bad size) or "titles" (count).
inline Image side_by_side(const std::vector<Image>& panels, const std::vector<std::string>& titles,
                          const std::vector<std::string>& legend_caption) {
  using rvloss::detail::require;
  require(!panels.empty(), "panels", "is empty");
  require(titles.empty() || titles.size() == panels.size(), "titles", "has ", titles.size(),
          " entries but there are ", panels.size(), " panels");
  int max_h = 0;
  long long total_w = 0;
  for (std::size_t i = 0; i < panels.size(); ++i) {
    const Image& p = panels[i];
    require(
        p.width >= 1 && p.height >= 1 && p.width <= kMaxPanelSide && p.height <= kMaxPanelSide &&
            p.rgb.size() ==
                3 * static_cast<std::size_t>(p.width) * static_cast<std::size_t>(p.height),
        "panels", "panel ", i, " is ", p.width, " x ", p.height, " with ", p.rgb.size(), " bytes");
    max_h = std::max(max_h, p.height);
    total_w += p.width;
  }
  const int scale = std::max(1, max_h / 256);
  const int margin = 6 * scale;
  const int band = titles.empty() ? 0 : text_height(scale) + margin;
  const int wheel = std::max(16, std::min(256, max_h / 4));
  const int small = std::max(1, scale - 1);
  int legend_w = wheel + margin + text_width("+X", small);
  for (const std::string& line : legend_caption)
    legend_w = std::max(legend_w, text_width(line, small));
  const long long width =
      total_w + static_cast<long long>(margin) * static_cast<long long>(panels.size() + 2) +
      legend_w;
  require(width <= 8 * kMaxPanelSide, "panels", "are too wide together (", width, " pixels)");
  Image out;
  out.width = static_cast<int>(width);
  const int caption_h = static_cast<int>(legend_caption.size()) * (text_height(small) + margin / 2);
  const int legend_h =
      text_height(small) + margin / 2 + wheel + (caption_h > 0 ? margin + caption_h : 0);
  out.height = margin + band + std::max(max_h, legend_h) + margin;
  detail::fill(out, kPaper);
  int x = margin;
  const int top = margin + band;
  for (std::size_t i = 0; i < panels.size(); ++i) {
    const Image& p = panels[i];
    for (int y = 0; y < p.height; ++y)
      std::copy_n(p.rgb.begin() + 3 * static_cast<std::ptrdiff_t>(y) * p.width, 3 * p.width,
                  out.rgb.begin() + 3 * (static_cast<std::ptrdiff_t>(top + y) * out.width + x));
    if (!titles.empty()) draw_text(out, x, margin, titles[i], scale, kInk);
    x += p.width + margin;
  }
  const int legend_top = top + text_height(small) + margin / 2;
  draw_text(out, x + (wheel - text_width("+Y", small)) / 2, top, "+Y", small, kInk);
  const Image w = color_wheel(wheel);
  for (int y = 0; y < wheel; ++y)
    std::copy_n(
        w.rgb.begin() + 3 * static_cast<std::ptrdiff_t>(y) * wheel, 3 * wheel,
        out.rgb.begin() + 3 * (static_cast<std::ptrdiff_t>(legend_top + y) * out.width + x));
  draw_text(out, x + wheel + margin / 2, legend_top + (wheel - text_height(small)) / 2, "+X", small,
            kInk);
  int y = legend_top + wheel + margin;
  for (const std::string& line : legend_caption) {
    draw_text(out, x, y, line, small, kInk);
    y += text_height(small) + margin / 2;
  }
  return out;
}

/// Panels side by side with a title above each (built-in bitmap font) and a colour-wheel legend.
inline Image side_by_side(const std::vector<Image>& panels,
                          const std::vector<std::string>& titles) {
  return side_by_side(panels, titles, {});
}

/// Legend caption of write_figure(): full saturation and static threshold of `opt`.
inline std::vector<std::string> legend_caption(const Options& opt) {
  char full[64], grey[64];
  std::snprintf(full, sizeof full, "full colour: %.2f m", opt.max_magnitude);
  std::snprintf(grey, sizeof grey, "grey: < %.2f m", opt.static_threshold);
  return {"flow per frame", full, grey};
}

/// Convenience: renders every flow of `flows` over `P` and writes the side-by-side PNG to `path`.
/// Throws rvloss::invalid_argument when sizes mismatch (naming the argument), std::runtime_error
/// when the file cannot be written. Also rejects an empty `flows` and non-finite values ("P",
/// "flows").
inline void write_figure(const std::string& path, const rvloss::Points<float>& P,
                         const std::vector<rvloss::Points<float>>& flows,
                         const std::vector<std::string>& titles, const Options& opt = {}) {
  using rvloss::detail::require;
  detail::check_options(opt);
  rvloss::detail::check_cloud(P, "P");
  require(!flows.empty(), "flows", "is empty");
  require(titles.size() == flows.size(), "titles", "has ", titles.size(), " entries but flows has ",
          flows.size());
  for (std::size_t k = 0; k < flows.size(); ++k) {
    require(flows[k].rows() == P.rows(), "flows", "entry ", k, " has ", flows[k].rows(),
            " rows but P has ", P.rows());
    require(flows[k].allFinite(), "flows", "entry ", k, " has a non-finite value");
  }
  std::vector<Image> panels;
  panels.reserve(flows.size());
  for (const auto& F : flows) panels.push_back(render(P, F, opt));
  png::write(path, side_by_side(panels, titles, legend_caption(opt)));
}

}  // namespace bev
}  // namespace rvloss
