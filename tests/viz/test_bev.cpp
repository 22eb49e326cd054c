#include <doctest/doctest.h>

#include <Eigen/Core>
#include <array>
#include <cmath>
#include <filesystem>
#include <limits>
#include <string>
#include <vector>

#include "rvloss/viz/bev.hpp"

namespace {

namespace bev = rvloss::bev;
using Color = bev::Color;
using Cloud = rvloss::Points<float>;

Color pixel(const bev::Image& img, int x, int y) {
  const std::size_t i = 3 * (static_cast<std::size_t>(y) * static_cast<std::size_t>(img.width) +
                             static_cast<std::size_t>(x));
  return {img.rgb[i], img.rgb[i + 1], img.rgb[i + 2]};
}

int count(const bev::Image& img, Color c) {
  int n = 0;
  for (int y = 0; y < img.height; ++y)
    for (int x = 0; x < img.width; ++x) n += pixel(img, x, y) == c;
  return n;
}

template <class F>
std::string argument_of(F&& f) {
  try {
    f();
  } catch (const rvloss::invalid_argument& e) {
    return e.argument();
  }
  return "(no exception)";
}

bev::Options small() {
  bev::Options o;
  o.half_extent = 1.0;
  o.resolution = 0.1;
  return o;
}

}  // namespace

TEST_CASE("bev: flow_color of known directions, static grey, saturation monotone") {
  const bev::Options o;                                    // max_magnitude 2, static_threshold 0.05
  CHECK(bev::flow_color(2, 0, o) == Color{255, 0, 0});     // +x: red
  CHECK(bev::flow_color(0, 2, o) == Color{128, 255, 0});   // +y: hue 90
  CHECK(bev::flow_color(-2, 0, o) == Color{0, 255, 255});  // -x: cyan
  CHECK(bev::flow_color(0, -2, o) == Color{128, 0, 255});  // -y: hue 270
  CHECK(bev::flow_color(1.5, 1.5 * std::sqrt(3.0), o) == Color{255, 255, 0});  // 60 deg: yellow
  CHECK(bev::flow_color(9, 0, o) == Color{255, 0, 0});      // beyond max_magnitude: clamped
  CHECK(bev::flow_color(1, 0, o) == Color{255, 128, 128});  // half saturation
  CHECK(bev::flow_color(0, 0, o) == bev::kStatic);
  CHECK(bev::flow_color(0.03, -0.03, o) == bev::kStatic);  // |f| = 0.042 < 0.05
  CHECK(bev::flow_color(0.05, 0, o) != bev::kStatic);      // the threshold itself moves

  // along +x the green and blue channels fall with the magnitude, strictly until full saturation
  int last = 256;
  for (int k = 3; k <= 24; ++k) {
    const double m = 0.1 * k;
    const Color c = bev::flow_color(m, 0, o);
    CHECK(c[0] == 255);
    CHECK(c[1] == c[2]);
    if (m < o.max_magnitude - 1e-12)
      CHECK(c[1] < last);
    else
      CHECK(c[1] == 0);
    last = c[1];
  }
  // hue depends on the direction only
  CHECK(bev::flow_color(0.3, 0.4, o) != bev::flow_color(0.4, 0.3, o));
  const Color a = bev::flow_color(0.6, 0.8, o), b = bev::flow_color(1.2, 1.6, o);
  CHECK(a[2] > b[2]);  // same hue, less saturated

  CHECK(argument_of([&] { bev::flow_color(std::nan(""), 0, o); }) == "fx");
  CHECK(argument_of([&] { bev::flow_color(0, std::numeric_limits<double>::infinity(), o); }) ==
        "fy");
  bev::Options bad = o;
  bad.max_magnitude = 0;
  CHECK(argument_of([&] { bev::flow_color(1, 0, bad); }) == "opt.max_magnitude");
}

TEST_CASE("bev: render places points on the expected pixels") {
  const bev::Options o = small();  // 20 x 20 pixels, 0.1 m each
  Cloud P(6, 3), F(6, 3);
  P << 0.05f, 0.95f, 3.0f,   // column 10, row 0
      -0.95f, -0.95f, 0.0f,  // column 0, row 19
      0.55f, -0.25f, 0.0f,   // column 15, row 12
      1.5f, 0.0f, 0.0f,      // outside |x| <= 1: skipped
      0.0f, -1.01f, 0.0f,    // outside |y| <= 1: skipped
      1.0f, 1.0f, 0.0f;      // on the edge: the corner pixel (19, 0)
  F << 2, 0, 0,              //
      0, 0, 0,               //
      -2, 0, 1,              //
      2, 0, 0,               //
      2, 0, 0,               //
      0, -2, 0;
  const bev::Image img = bev::render(P, F, o);
  REQUIRE(img.width == 20);
  REQUIRE(img.height == 20);
  REQUIRE(img.rgb.size() == 20u * 20u * 3u);
  CHECK(pixel(img, 10, 0) == Color{255, 0, 0});
  CHECK(pixel(img, 0, 19) == bev::kStatic);
  CHECK(pixel(img, 15, 12) == Color{0, 255, 255});
  CHECK(pixel(img, 19, 0) == Color{128, 0, 255});
  CHECK(count(img, bev::kBackground) == 400 - 4);

  SUBCASE("point_radius 1 draws 3 x 3 dots, clipped at the border") {
    bev::Options o1 = o;
    o1.point_radius = 1;
    const bev::Image dots = bev::render(P, F, o1);
    CHECK(count(dots, Color{0, 255, 255}) == 9);
    CHECK(count(dots, bev::kStatic) == 4);  // corner dot: 2 x 2 inside
    CHECK(pixel(dots, 14, 11) == Color{0, 255, 255});
    CHECK(pixel(dots, 16, 13) == Color{0, 255, 255});
  }
  SUBCASE("moving points are drawn over static ones") {
    Cloud Q(2, 3), G(2, 3);
    Q << 0.01f, 0.01f, 0.f, 0.02f, 0.02f, 0.f;  // same pixel
    G << 2, 0, 0, 0, 0, 0;                      // moving first, static second
    CHECK(pixel(bev::render(Q, G, o), 10, 9) == Color{255, 0, 0});
  }
  SUBCASE("the default options give a 1024-pixel panel") {
    const bev::Image big = bev::render(Cloud(0, 3), Cloud(0, 3));
    CHECK(big.width == 1024);
    CHECK(big.height == 1024);
  }
  SUBCASE("double and std::vector clouds render the same") {
    std::vector<Eigen::Vector3d> Pv, Fv;
    for (Eigen::Index i = 0; i < P.rows(); ++i) {
      Pv.push_back(P.row(i).transpose().cast<double>());
      Fv.push_back(F.row(i).transpose().cast<double>());
    }
    CHECK(bev::render(Pv, Fv, o).rgb == img.rgb);
    const Eigen::MatrixX3d Pd = P.cast<double>(), Fd = F.cast<double>();
    CHECK(bev::render(Pd, Fd, o).rgb == img.rgb);
  }
}

TEST_CASE("bev: render rejects bad input and draws an empty cloud blank") {
  const bev::Options o = small();
  const bev::Image blank = bev::render(Cloud(0, 3), Cloud(0, 3), o);
  CHECK(blank.width == 20);
  CHECK(blank.height == 20);
  CHECK(count(blank, bev::kBackground) == 400);

  Cloud P = Cloud::Zero(3, 3), F = Cloud::Zero(3, 3);
  F(1, 0) = std::numeric_limits<float>::quiet_NaN();
  CHECK(argument_of([&] { bev::render(P, F, o); }) == "F");
  F(1, 0) = 0;
  P(2, 1) = std::numeric_limits<float>::infinity();
  CHECK(argument_of([&] { bev::render(P, F, o); }) == "P");
  P(2, 1) = 0;
  CHECK(argument_of([&] { bev::render(P, Cloud::Zero(2, 3), o); }) == "F");
  const Eigen::MatrixXf wide = Eigen::MatrixXf::Zero(3, 4);
  CHECK(argument_of([&] { bev::render(wide, F, o); }) == "P");

  bev::Options bad = o;
  bad.resolution = -1;
  CHECK(argument_of([&] { bev::render(P, F, bad); }) == "opt.resolution");
  bad = o;
  bad.resolution = 1e-6;  // 2e6 pixels wide
  CHECK(argument_of([&] { bev::render(P, F, bad); }) == "opt.resolution");
  bad = o;
  bad.half_extent = std::nan("");
  CHECK(argument_of([&] { bev::render(P, F, bad); }) == "opt.half_extent");
  bad = o;
  bad.static_threshold = -0.1;
  CHECK(argument_of([&] { bev::render(P, F, bad); }) == "opt.static_threshold");
  bad = o;
  bad.point_radius = -1;
  CHECK(argument_of([&] { bev::render(P, F, bad); }) == "opt.point_radius");
}

TEST_CASE("bev: text in the bitmap font") {
  bev::Image img;
  img.width = 12;
  img.height = 7;
  img.rgb.assign(12 * 7 * 3, 255);
  bev::draw_text(img, 0, 0, "a1", 1, bev::kInk);  // lower case is drawn as upper case
  const char* expected[7] = {".###....#...", "#...#..##...", "#...#...#...", "#####...#...",
                             "#...#...#...", "#...#...#...", "#...#..###.."};
  for (int y = 0; y < 7; ++y)
    for (int x = 0; x < 12; ++x) {
      CAPTURE(x);
      CAPTURE(y);
      CHECK((pixel(img, x, y) == bev::kInk) == (expected[y][x] == '#'));
    }
  CHECK(bev::text_width("a1", 1) == 11);
  CHECK(bev::text_width("", 3) == 0);
  CHECK(bev::text_width("ground truth", 2) == (12 * 6 - 1) * 2);

  // every character titles need has its own glyph (not the '?' fallback), distinct from others
  const std::string chars = "abcdefghijklmnopqrstuvwxyz0123456789-/.+:=(),_%";
  auto draw = [](char c) {
    bev::Image g;
    g.width = 5;
    g.height = 7;
    g.rgb.assign(5 * 7 * 3, 255);
    bev::draw_text(g, 0, 0, std::string(1, c), 1, bev::kInk);
    return g.rgb;
  };
  const auto question = draw('?');
  for (std::size_t i = 0; i < chars.size(); ++i) {
    CAPTURE(chars[i]);
    CHECK(draw(chars[i]) != question);
    for (std::size_t j = i + 1; j < chars.size(); ++j) CHECK(draw(chars[i]) != draw(chars[j]));
  }
  CHECK(draw('~') == question);
  CHECK(count(
            [&] {
              bev::Image s;
              s.width = 5;
              s.height = 7;
              s.rgb = draw(' ');
              return s;
            }(),
            bev::kInk) == 0);
  // clipped at the border without writing outside the image
  bev::draw_text(img, 10, 5, "WWW", 2, bev::kInk);
  CHECK(img.rgb.size() == 12u * 7u * 3u);
}

TEST_CASE("bev: side_by_side lays out panels, titles and the legend") {
  const bev::Options o = small();
  Cloud P(1, 3), F(1, 3);
  P << 0.05f, 0.05f, 0.f;
  F << 2, 0, 0;
  const bev::Image a = bev::render(P, F, o);
  const bev::Image b = bev::render(Cloud(0, 3), Cloud(0, 3), o);
  const bev::Image fig = bev::side_by_side({a, b}, {"predicted", "ground truth"});
  // scale 1 for 20-pixel panels: margin 6, title band 7 + 6, wheel 16 wide + 6 + "+X" (11)
  CHECK(fig.height == 6 + 13 + (7 + 3 + 16) + 6);  // the legend (+Y, gap, wheel) is taller
  CHECK(fig.width == 20 + 20 + 6 * 4 + 16 + 6 + 11);
  const int top = 6 + 13;
  for (int y = 0; y < 20; ++y)
    for (int x = 0; x < 20; ++x) {
      CHECK(pixel(fig, 6 + x, top + y) == pixel(a, x, y));
      CHECK(pixel(fig, 6 + 20 + 6 + x, top + y) == pixel(b, x, y));
    }
  CHECK(pixel(fig, 6 + 10, top + 9) == Color{255, 0, 0});
  // the title row has ink above each panel, the gap between panels stays paper
  int ink = 0;
  for (int y = 6; y < 13; ++y)
    for (int x = 6; x < 26; ++x) ink += pixel(fig, x, y) == bev::kInk;
  CHECK(ink > 10);
  for (int y = top; y < top + 20; ++y) CHECK(pixel(fig, 6 + 20 + 3, y) == bev::kPaper);
  // the legend wheel: red to the right of its centre, cyan to the left
  const int wx = 6 + 20 + 6 + 20 + 6, wy = top + 7 + 3;
  CHECK(pixel(fig, wx + 15, wy + 8)[0] == 255);
  CHECK(pixel(fig, wx + 15, wy + 8)[1] < 100);
  CHECK(pixel(fig, wx, wy + 8)[0] < 100);

  CHECK(bev::side_by_side({a}, {}).height == 6 + 26 + 6);  // no titles: no title band
  // caption lines under the wheel: 6 + 3 + 7 each, drawn in ink below the wheel
  const bev::Image captioned = bev::side_by_side({a}, {"a"}, {"full", "grey"});
  CHECK(captioned.height == 6 + 13 + (7 + 3 + 16 + 6 + 2 * (7 + 3)) + 6);
  int caption_ink = 0;
  for (int y = top + 7 + 3 + 16 + 6; y < captioned.height; ++y)
    for (int x = 6 + 20 + 6; x < captioned.width; ++x)
      caption_ink += pixel(captioned, x, y) == bev::kInk;
  CHECK(caption_ink > 20);
  CHECK(argument_of([&] { bev::side_by_side({}, {}); }) == "panels");
  CHECK(argument_of([&] { bev::side_by_side({a, b}, {"one"}); }) == "titles");
  bev::Image broken = a;
  broken.width = 21;  // rgb no longer matches the size
  CHECK(argument_of([&] { bev::side_by_side({a, broken}, {"a", "b"}); }) == "panels");
  CHECK(argument_of([] { bev::color_wheel(0); }) == "diameter");
}

TEST_CASE("bev: write_figure checks its arguments and writes a PNG") {
  bev::Options o = small();
  Cloud P = Cloud::Zero(4, 3);
  const std::vector<Cloud> flows = {Cloud::Zero(4, 3), Cloud::Ones(4, 3)};
  const auto path = std::filesystem::temp_directory_path() / "rvloss_test_bev_figure.png";
  CHECK(argument_of([&] { bev::write_figure(path.string(), P, {}, {}, o); }) == "flows");
  CHECK(argument_of([&] { bev::write_figure(path.string(), P, flows, {"one"}, o); }) == "titles");
  CHECK(
      argument_of([&] {
        bev::write_figure(path.string(), P, {Cloud::Zero(4, 3), Cloud::Zero(3, 3)}, {"a", "b"}, o);
      }) == "flows");
  Cloud nan = Cloud::Zero(4, 3);
  nan(2, 2) = std::numeric_limits<float>::quiet_NaN();
  CHECK(argument_of([&] { bev::write_figure(path.string(), P, {nan}, {"a"}, o); }) == "flows");
  Cloud Pnan = P;
  Pnan(0, 0) = std::numeric_limits<float>::quiet_NaN();
  CHECK(argument_of([&] { bev::write_figure(path.string(), Pnan, flows, {"a", "b"}, o); }) == "P");
  CHECK_THROWS_AS(bev::write_figure("/nonexistent-rvloss-dir/f.png", P, flows, {"a", "b"}, o),
                  std::runtime_error);
  CHECK_FALSE(std::filesystem::exists(path));

  bev::write_figure(path.string(), P, flows, {"predicted", "ground truth"}, o);
  REQUIRE(std::filesystem::exists(path));
  const std::vector<bev::Image> panels = {bev::render(P, flows[0], o), bev::render(P, flows[1], o)};
  const bev::Image fig =
      bev::side_by_side(panels, {"predicted", "ground truth"}, bev::legend_caption(o));
  CHECK(std::filesystem::file_size(path) ==
        rvloss::png::encode(fig.width, fig.height, fig.rgb).size());
  std::filesystem::remove(path);
}
