#include <doctest/doctest.h>

#include <Eigen/Core>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "rvloss/eval/metrics.hpp"

namespace {

namespace m = rvloss::metrics;
using Cloud = Eigen::Matrix<double, Eigen::Dynamic, 3>;

struct Frame {
  Cloud P, pred, gt;
  Eigen::VectorXi classes;

  void add(const Eigen::Vector3d& p, const Eigen::Vector3d& f, const Eigen::Vector3d& g, int c) {
    const Eigen::Index n = P.rows();
    P.conservativeResize(n + 1, 3);
    pred.conservativeResize(n + 1, 3);
    gt.conservativeResize(n + 1, 3);
    classes.conservativeResize(n + 1);
    P.row(n) = p.transpose();
    pred.row(n) = f.transpose();
    gt.row(n) = g.transpose();
    classes[n] = c;
  }
};

constexpr int kCar = 18, kPedestrian = 16, kSign = 20, kBackground = -1;

/// The hand-computed example of the header comment of each check below.
Frame example() {
  Frame f;
  const Eigen::Vector3d p(1, 2, 0);
  f.add(p, {0.5, 0.1, 0}, {0.5, 0, 0}, kCar);      // bucket 12, EPE 0.1
  f.add(p, {0.5, 0.3, 0}, {0.5, 0, 0}, kCar);      // bucket 12, EPE 0.3
  f.add(p, {1.5, 0, 0.15}, {1.5, 0, 0}, kCar);     // bucket 37, EPE 0.15
  f.add(p, {0.02, 0, 0}, {0, 0, 0}, kCar);         // static, EPE 0.02
  f.add(p, {0, 0, 0}, {0.1, 0, 0}, kPedestrian);   // bucket 2, EPE 0.1
  f.add(p, {0, 0.04, 0}, {0, 0, 0}, kBackground);  // static, EPE 0.04
  f.add(p, {1, 0, 0}, {0, 0, 0}, kSign);           // ignored by default, EPE 1
  return f;
}

bool is_nan(double v) {
  return std::isnan(v);
}

}  // namespace

TEST_CASE("metrics: bucket_of follows the official meta categories") {
  const std::vector<int> car = {18};
  const std::vector<int> other = {1, 5, 6, 10, 17, 19, 24, 25, 26};
  const std::vector<int> ped = {15, 16, 22, 27};
  const std::vector<int> vru = {2, 3, 13, 14, 28, 29};
  auto in = [](const std::vector<int>& v, int c) {
    for (int x : v)
      if (x == c) return true;
    return false;
  };
  CHECK(m::bucket_of(-1) == m::Bucket::background);
  int none = 0;
  for (int c = 0; c <= 29; ++c) {
    const m::Bucket b = m::bucket_of(c);
    if (in(car, c))
      CHECK(b == m::Bucket::car);
    else if (in(other, c))
      CHECK(b == m::Bucket::other_vehicles);
    else if (in(ped, c))
      CHECK(b == m::Bucket::pedestrian);
    else if (in(vru, c))
      CHECK(b == m::Bucket::wheeled_vru);
    else {
      CHECK(b == m::Bucket::none);
      ++none;
    }
  }
  CHECK(none == 10);  // 8 road signs, ANIMAL, DOG
  CHECK_THROWS_AS(m::bucket_of(30), rvloss::invalid_argument);
  CHECK_THROWS_AS(m::bucket_of(-2), rvloss::invalid_argument);
  CHECK(std::string(m::bucket_name(m::Bucket::other_vehicles)) == "OTHER_VEHICLES");
}

TEST_CASE("metrics: speed buckets are linspace(0, 2, 51) plus infinity") {
  const m::Accumulator acc;
  const auto& e = acc.edges();
  REQUIRE(e.size() == 52);
  CHECK(e[0] == 0.0);
  CHECK(e[1] == 2.0 / 50.0);
  CHECK(e[13] == 13.0 * (2.0 / 50.0));
  CHECK(e[50] == 2.0);
  CHECK(std::isinf(e[51]));
  // One car point per speed: 0.039 static, 0.041 bucket 1, 1.999 bucket 49, 2.0 and 7 bucket 50.
  Frame f;
  for (double s : {0.039, 0.041, 1.999, 2.0, 7.0}) f.add({0, 0, 0}, {0, 0, 0}, {s, 0, 0}, kCar);
  m::Accumulator a;
  a.add(f.P, f.pred, f.gt, f.classes);
  CHECK(a.cell(m::Bucket::car, 0).count == 1);
  CHECK(a.cell(m::Bucket::car, 1).count == 1);
  CHECK(a.cell(m::Bucket::car, 49).count == 1);
  CHECK(a.cell(m::Bucket::car, 50).count == 2);
  // Every dynamic bucket holds EPE == speed, so each normalized value is 1.
  CHECK(a.report().bucketed[m::Bucket::car].dynamic == doctest::Approx(1.0));
  CHECK(a.report().bucketed[m::Bucket::car].static_epe == doctest::Approx(0.039));
}

TEST_CASE("metrics: hand-computed frame, official options") {
  const Frame f = example();
  const m::Report r = m::evaluate(f.P, f.pred, f.gt, f.classes);
  // CAR: buckets 12 (EPE 0.2 / speed 0.5) and 37 (0.15 / 1.5): mean(0.4, 0.1), not point-weighted.
  CHECK(r.bucketed[m::Bucket::car].dynamic == doctest::Approx(0.25));
  CHECK(r.bucketed[m::Bucket::car].static_epe == doctest::Approx(0.02));
  CHECK(r.bucketed[m::Bucket::pedestrian].dynamic == doctest::Approx(1.0));
  CHECK(is_nan(r.bucketed[m::Bucket::pedestrian].static_epe));
  CHECK(r.bucketed[m::Bucket::background].static_epe == doctest::Approx(0.04));  // sign ignored
  CHECK(is_nan(r.bucketed[m::Bucket::background].dynamic));
  CHECK(is_nan(r.bucketed[m::Bucket::other_vehicles].static_epe));
  CHECK(is_nan(r.bucketed[m::Bucket::other_vehicles].dynamic));
  CHECK(is_nan(r.bucketed[m::Bucket::wheeled_vru].dynamic));
  CHECK(r.bucketed.mean_dynamic == doctest::Approx(0.625));  // NaN-aware mean of 0.25 and 1
  CHECK(r.bucketed.mean_static == doctest::Approx(0.03));
  // Three-way: FD over the 4 moving object points, FS the static car, BS the background point.
  CHECK(r.three_way.foreground_dynamic == doctest::Approx(0.1625));
  CHECK(r.three_way.foreground_static == doctest::Approx(0.02));
  CHECK(r.three_way.background_static == doctest::Approx(0.04));
  CHECK(r.three_way.mean == doctest::Approx((0.1625 + 0.02 + 0.04) / 3));
}

TEST_CASE("metrics: unlisted categories and foreground conventions") {
  const Frame f = example();
  m::Options o;
  o.unlisted_as_background = true;
  m::Report r = m::evaluate(f.P, f.pred, f.gt, f.classes, o);
  CHECK(r.bucketed[m::Bucket::background].static_epe == doctest::Approx(0.52));
  CHECK(r.three_way.background_static == doctest::Approx(0.52));
  o = m::Options();
  o.three_way_foreground = m::Foreground::all_labelled;
  r = m::evaluate(f.P, f.pred, f.gt, f.classes, o);
  CHECK(r.three_way.foreground_static == doctest::Approx(0.51));
  CHECK(r.three_way.background_static == doctest::Approx(0.04));
  CHECK(r.bucketed[m::Bucket::background].static_epe == doctest::Approx(0.04));
}

TEST_CASE("metrics: background speed buckets (official) or all static (OpenSceneFlow)") {
  Frame f;
  f.add({0, 0, 0}, {0, 0, 0}, {0.5, 0, 0}, kBackground);  // moving background, EPE 0.5
  f.add({0, 0, 0}, {0.1, 0, 0}, {0, 0, 0}, kBackground);  // static, EPE 0.1
  m::Report r = m::evaluate(f.P, f.pred, f.gt, f.classes);
  CHECK(r.bucketed[m::Bucket::background].static_epe == doctest::Approx(0.1));
  CHECK(r.bucketed[m::Bucket::background].dynamic == doctest::Approx(1.0));
  m::Options o;
  o.background_speed_buckets = false;
  r = m::evaluate(f.P, f.pred, f.gt, f.classes, o);
  CHECK(r.bucketed[m::Bucket::background].static_epe == doctest::Approx(0.3));
  CHECK(is_nan(r.bucketed[m::Bucket::background].dynamic));
}

TEST_CASE("metrics: evaluation radius edge, L-inf strict by default") {
  Frame f;
  for (const Eigen::Vector3d& p : {Eigen::Vector3d(35, 0, 0), Eigen::Vector3d(-34.999, 34.999, 9),
                                   Eigen::Vector3d(30, 30, 0), Eigen::Vector3d(0, -35, 0)}) {
    f.add(p, {0.1, 0, 0}, {0, 0, 0}, kBackground);
  }
  m::Accumulator linf;
  linf.add(f.P, f.pred, f.gt, f.classes);
  CHECK(linf.cell(m::Bucket::background, 0).count == 2);  // (-34.999, 34.999) and (30, 30)
  CHECK(linf.three_way_cell(2).count == 2);
  m::Options o;
  o.radius_inclusive = true;
  m::Accumulator incl(o);
  incl.add(f.P, f.pred, f.gt, f.classes);
  CHECK(incl.cell(m::Bucket::background, 0).count == 4);
  o.radius_norm = m::RadiusNorm::l2;
  m::Accumulator l2(o);
  l2.add(f.P, f.pred, f.gt, f.classes);
  CHECK(l2.cell(m::Bucket::background, 0).count == 2);  // (35, 0) and (0, -35): |.|_2 <= 35
  const m::Options osf = m::Options::opensceneflow();
  m::Accumulator a(osf);
  a.add(f.P, f.pred, f.gt, f.classes);
  CHECK(a.cell(m::Bucket::background, 0).count == 2);
  CHECK(a.three_way_cell(2).count == 4);  // OpenSceneFlow's three-way has no radius
  o = m::Options();
  o.radius = std::numeric_limits<double>::infinity();
  m::Accumulator all(o);
  all.add(f.P, f.pred, f.gt, f.classes);
  CHECK(all.cell(m::Bucket::background, 0).count == 4);
  CHECK(all.three_way_cell(2).count == 2);
}

TEST_CASE("metrics: all-static frame has no dynamic values; JSON writes null") {
  Frame f;
  f.add({1, 1, 0}, {0.01, 0, 0}, {0, 0, 0}, kCar);
  f.add({1, 1, 0}, {0, 0.03, 0}, {0.02, 0, 0}, kBackground);  // below 0.04: static
  const m::Report r = m::evaluate(f.P, f.pred, f.gt, f.classes);
  for (const m::ClassResult& c : r.bucketed.classes) CHECK(is_nan(c.dynamic));
  CHECK(is_nan(r.bucketed.mean_dynamic));
  CHECK(is_nan(r.three_way.foreground_dynamic));
  CHECK(r.three_way.foreground_static == doctest::Approx(0.01));
  CHECK(r.three_way.background_static == doctest::Approx(std::sqrt(0.02 * 0.02 + 0.03 * 0.03)));
  CHECK(is_nan(r.three_way.mean));
  const std::string js = m::to_json(r);
  CHECK(js.find("\"mean_dynamic\": null") != std::string::npos);
  CHECK(js.find("\"foreground_dynamic\": null") != std::string::npos);
  CHECK(js.find("\"CAR\": {\"static\": 0.01") != std::string::npos);
  CHECK(js.find("nan") == std::string::npos);
}

TEST_CASE("metrics: an empty accumulator reports NaN everywhere") {
  const m::Report r = m::Accumulator().report();
  CHECK(is_nan(r.three_way.mean));
  CHECK(is_nan(r.bucketed.mean_dynamic));
  for (const m::ClassResult& c : r.bucketed.classes) CHECK(is_nan(c.static_epe));
  Frame f;  // zero points
  f.P.resize(0, 3);
  f.pred.resize(0, 3);
  f.gt.resize(0, 3);
  const m::Report e = m::evaluate(f.P, f.pred, f.gt, f.classes);
  CHECK(is_nan(e.three_way.background_static));
}

TEST_CASE("metrics: non-finite values are rejected or skipped") {
  Frame f = example();
  f.pred(1, 0) = std::numeric_limits<double>::quiet_NaN();
  m::Accumulator a;
  try {
    a.add(f.P, f.pred, f.gt, f.classes);
    FAIL("no exception");
  } catch (const rvloss::invalid_argument& e) {
    CHECK(e.argument() == "flow");
  }
  CHECK(a.frames() == 0);
  CHECK(a.cell(m::Bucket::car, 0).count == 0);
  m::Options o;
  o.non_finite = m::NonFinite::skip;
  const m::Report r = m::evaluate(f.P, f.pred, f.gt, f.classes, o);
  // Point 1 (EPE 0.3) is gone: CAR bucket 12 is 0.1 / 0.5.
  CHECK(r.bucketed[m::Bucket::car].dynamic == doctest::Approx((0.2 + 0.1) / 2));
  f = example();
  f.gt(0, 2) = std::numeric_limits<double>::infinity();
  CHECK_THROWS_WITH_AS(m::evaluate(f.P, f.pred, f.gt, f.classes), doctest::Contains("gt"),
                       rvloss::invalid_argument);
  f = example();
  f.P(3, 1) = std::numeric_limits<double>::quiet_NaN();
  CHECK_THROWS_WITH_AS(m::evaluate(f.P, f.pred, f.gt, f.classes), doctest::Contains("points"),
                       rvloss::invalid_argument);
}

TEST_CASE("metrics: bad arguments name themselves") {
  Frame f = example();
  auto arg = [](auto&& fn) {
    try {
      fn();
    } catch (const rvloss::invalid_argument& e) {
      return e.argument();
    }
    return std::string("none");
  };
  const Cloud short_gt = f.gt.topRows(3);
  CHECK(arg([&] { m::evaluate(f.P, f.pred, short_gt, f.classes); }) == "gt");
  const Cloud short_pred = f.pred.topRows(3);
  CHECK(arg([&] { m::evaluate(f.P, short_pred, f.gt, f.classes); }) == "flow");
  const Eigen::VectorXi c = f.classes.head(2);
  CHECK(arg([&] { m::evaluate(f.P, f.pred, f.gt, c); }) == "classes");
  Eigen::VectorXi bad = f.classes;
  bad[2] = 31;
  CHECK(arg([&] { m::evaluate(f.P, f.pred, f.gt, bad); }) == "classes");
  const Eigen::VectorXi valid = Eigen::VectorXi::Ones(2);
  m::Accumulator a;
  CHECK(arg([&] { a.add(f.P, f.pred, f.gt, f.classes, valid); }) == "valid");
  m::Options o;
  o.num_buckets = 1;
  CHECK(arg([&] { m::Accumulator x(o); }) == "num_buckets");
  o = m::Options();
  o.dynamic_threshold = 0;
  CHECK(arg([&] { m::Accumulator x(o); }) == "dynamic_threshold");
  o = m::Options();
  o.radius = -1;
  CHECK(arg([&] { m::Accumulator x(o); }) == "radius");
  m::Options o2;
  o2.num_buckets = 11;
  m::Accumulator b(o2);
  CHECK(arg([&] { a.merge(b); }) == "other");
}

TEST_CASE("metrics: valid mask leaves points out") {
  const Frame f = example();
  Eigen::VectorXi valid = Eigen::VectorXi::Ones(f.P.rows());
  valid[5] = 0;  // the background point
  m::Accumulator a;
  a.add(f.P, f.pred, f.gt, f.classes, valid);
  const m::Report r = a.report();
  CHECK(is_nan(r.bucketed[m::Bucket::background].static_epe));
  CHECK(is_nan(r.three_way.background_static));
  CHECK(r.bucketed[m::Bucket::car].dynamic == doctest::Approx(0.25));
}

TEST_CASE("metrics: frames accumulate weighted by counts") {
  Frame one, three;
  one.add({0, 0, 0}, {0.5, 0.1, 0}, {0.5, 0, 0}, kCar);
  for (int i = 0; i < 3; ++i) three.add({0, 0, 0}, {0.5, 0.3, 0}, {0.5, 0, 0}, kCar);
  three.add({0, 0, 0}, {0, 0.2, 0}, {0, 0, 0}, kBackground);
  m::Accumulator a;
  a.add(one.P, one.pred, one.gt, one.classes);
  a.add(three.P, three.pred, three.gt, three.classes);
  m::Report r = a.report();
  // Pooled: (0.1 + 3 * 0.3) / 4 = 0.25 over speed 0.5, not the mean of the frame means.
  CHECK(r.bucketed[m::Bucket::car].dynamic == doctest::Approx(0.5));
  CHECK(r.three_way.foreground_dynamic == doctest::Approx(0.25));
  CHECK(r.three_way.background_static == doctest::Approx(0.2));
  CHECK(a.frames() == 2);

  m::Accumulator b, c;  // merge() equals adding in sequence
  b.add(one.P, one.pred, one.gt, one.classes);
  c.add(three.P, three.pred, three.gt, three.classes);
  b.merge(c);
  const m::Report rb = b.report();
  CHECK(rb.bucketed[m::Bucket::car].dynamic == doctest::Approx(0.5));
  CHECK(rb.three_way.foreground_dynamic == doctest::Approx(0.25));
  CHECK(b.cell(m::Bucket::car, 12).count == 4);
  CHECK(b.frames() == 2);

  m::Options o;
  o.three_way_average = m::FrameAverage::per_frame;
  m::Accumulator d(o);
  d.add(one.P, one.pred, one.gt, one.classes);
  d.add(three.P, three.pred, three.gt, three.classes);
  r = d.report();
  CHECK(r.three_way.foreground_dynamic == doctest::Approx(0.2));  // mean(0.1, 0.3)
  CHECK(r.three_way.background_static == doctest::Approx(0.1));   // mean(0 for empty, 0.2)
  CHECK(r.three_way.foreground_static == doctest::Approx(0.0));
  CHECK(r.bucketed[m::Bucket::car].dynamic == doctest::Approx(0.5));
}

TEST_CASE("metrics: float clouds and JSON keys") {
  const Frame f = example();
  const Eigen::Matrix<float, Eigen::Dynamic, 3> P = f.P.cast<float>(), pred = f.pred.cast<float>(),
                                                gt = f.gt.cast<float>();
  const m::Report r = m::evaluate(P, pred, gt, f.classes);
  CHECK(r.bucketed.mean_dynamic == doctest::Approx(0.625).epsilon(1e-6));
  const std::string js = m::to_json(r);
  for (const char* key :
       {"\"three_way\"", "\"foreground_dynamic\"", "\"foreground_static\"", "\"background_static\"",
        "\"mean\"", "\"bucketed\"", "\"CAR\"", "\"OTHER_VEHICLES\"", "\"PEDESTRIAN\"",
        "\"WHEELED_VRU\"", "\"BACKGROUND\"", "\"static\"", "\"dynamic\"", "\"mean_dynamic\""}) {
    CHECK(js.find(key) != std::string::npos);
  }
  CHECK(m::json_number(std::numeric_limits<double>::infinity()) == "null");
  CHECK(m::json_number(0.5) == "0.5");
}
