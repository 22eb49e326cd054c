// Options::rigid_model = RigidModel::se2: the yaw fit against the brute-force oracle, synthetic
// boxes turning at known yaw rates, straight and static objects, bad settings.
#include <doctest/doctest.h>

#include <cmath>
#include <rvloss/compute.hpp>
#include <rvloss/refine.hpp>
#include <rvloss/synthetic/scene.hpp>
#include <rvloss/workspace.hpp>
#include <string>
#include <vector>

#include "oracle.hpp"
#include "results.hpp"
#include "scenes.hpp"

namespace {

rvloss::Options se2_options(rvloss::Selection sel = rvloss::Selection::votes) {
  rvloss::Options opt;
  opt.rigid_model = rvloss::RigidModel::se2;
  opt.selection = sel;
  return opt;
}

oracle::Rule se2_rule(bool consistency = false) {
  oracle::Rule r;
  r.se2 = true;
  r.consistency = consistency;
  return r;
}

/// Tiny clouds with turning boxes: `objects` boxes of `per_object` points, each turned by up to
/// `max_turn` rad about its centre and moved by up to 1 m; the target holds four in five of the
/// moved points (jittered by up to 3 mm) and new samples of the moved box for the rest; some static
/// clutter. F0 = ground truth + noise.
scenes::Scene turning_scene(std::uint64_t seed, int objects, int per_object, double sigma,
                            double max_turn = 0.15) {
  scenes::Rng rng(seed);
  scenes::Scene s;
  const int clutter = 10, n = objects * per_object + clutter;
  s.P0.resize(n, 3);
  s.P1.resize(n, 3);
  s.gt0.resize(n, 3);
  s.c0.resize(n);
  s.c1.resize(n);
  int row = 0;
  for (int o = 0; o < objects; ++o) {
    const Eigen::Vector3d centre(rng.uniform(-15, 15), rng.uniform(-15, 15), 1.0);
    const Eigen::Vector3d t(rng.uniform(-1, 1), rng.uniform(-1, 1), 0);
    const double th = rng.uniform(-max_turn, max_turn), c = std::cos(th), sn = std::sin(th);
    const auto move = [&](const Eigen::Vector3d& a) {
      return Eigen::Vector3d(centre.x() + c * a.x() - sn * a.y() + t.x(),
                             centre.y() + sn * a.x() + c * a.y() + t.y(), centre.z() + a.z());
    };
    const auto sample = [&]() {
      return Eigen::Vector3d(rng.uniform(-2.5, 2.5), rng.uniform(-1, 1), rng.uniform(-0.7, 0.7));
    };
    for (int p = 0; p < per_object; ++p, ++row) {
      const Eigen::Vector3d a = sample();
      const Eigen::Vector3d jitter(rng.uniform(-0.003, 0.003), rng.uniform(-0.003, 0.003), 0);
      s.P0.row(row) = (centre + a).transpose();
      s.P1.row(row) = (p % 5 ? Eigen::Vector3d(move(a) + jitter) : move(sample())).transpose();
      s.gt0.row(row) = (move(a) - centre - a).transpose();
      s.c0[row] = o;
      s.c1[row] = o;
    }
  }
  for (int p = 0; p < clutter; ++p, ++row) {
    const Eigen::Vector3d a(rng.uniform(-20, 20), rng.uniform(-20, 20), rng.uniform(0, 3));
    s.P0.row(row) = a.transpose();
    s.P1.row(row) = a.transpose();
    s.gt0.row(row).setZero();
    s.c0[row] = -1;
    s.c1[row] = -1;
  }
  s.F0 = s.gt0;
  for (Eigen::Index i = 0; i < n; ++i)
    for (Eigen::Index a = 0; a < 2; ++a) s.F0(i, a) += sigma * (rng.uniform() - 0.5);
  return s;
}

/// Yaw (rad) of the rigid flow rows `rows` of P: the least-squares theta of
/// rigid_i - mean = (R(theta) - I) (p_i - mean(p)).
double fitted_yaw(const Eigen::MatrixX3d& P, const Eigen::MatrixX3d& rigid,
                  const std::vector<Eigen::Index>& rows) {
  Eigen::Vector2d pm = Eigen::Vector2d::Zero(), rm = Eigen::Vector2d::Zero();
  for (auto i : rows)
    pm += P.row(i).head<2>().transpose(), rm += rigid.row(i).head<2>().transpose();
  pm /= double(rows.size());
  rm /= double(rows.size());
  double s = 0, cm1 = 0, dd = 0;
  for (auto i : rows) {
    const Eigen::Vector2d d = P.row(i).head<2>().transpose() - pm;
    const Eigen::Vector2d r = rigid.row(i).head<2>().transpose() - rm;
    s += r.dot(Eigen::Vector2d(-d.y(), d.x()));
    cm1 += r.dot(d);
    dd += d.squaredNorm();
  }
  return std::atan2(s / dd, 1 + cm1 / dd);
}

double mean_epe(const Eigen::MatrixX3d& F, const Eigen::MatrixX3d& gt,
                const std::vector<Eigen::Index>& rows) {
  double sum = 0;
  for (auto i : rows) sum += (F.row(i) - gt.row(i)).norm();
  return sum / double(rows.size());
}

}  // namespace

TEST_CASE("se2: names and bad settings") {
  CHECK(std::string(rvloss::to_string(rvloss::RigidModel::translation)) == "translation");
  CHECK(std::string(rvloss::to_string(rvloss::RigidModel::se2)) == "se2");
  CHECK(rvloss::rigid_model_from_string("se2") == rvloss::RigidModel::se2);
  CHECK(rvloss::rigid_model_from_string("translation") == rvloss::RigidModel::translation);
  try {
    rvloss::rigid_model_from_string("SE2");
    FAIL("no exception");
  } catch (const rvloss::invalid_argument& e) {
    CHECK(e.argument() == "rigid_model");
  }
  const auto s = scenes::random_scene(3, 2, 20, 5, 0.05);
  const auto argument = [&](rvloss::Options opt) -> std::string {
    try {
      rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
    } catch (const rvloss::invalid_argument& e) {
      return e.argument();
    }
    return "(no exception)";
  };
  rvloss::Options o = se2_options();
  o.rigid_model = static_cast<rvloss::RigidModel>(-1);
  CHECK(argument(o) == "rigid_model");
  for (const double bad : {0.0, -0.01, 4.0, std::nan(""), HUGE_VAL}) {
    o = se2_options();
    o.yaw_step = bad;
    CHECK(argument(o) == "yaw_step");
    o = se2_options();
    o.se2_gate = bad == 4.0 ? -4.0 : bad;
    CHECK(argument(o) == "se2_gate");
  }
  o = se2_options();
  o.se2_iterations = 0;
  CHECK(argument(o) == "se2_iterations");
}

TEST_CASE("se2: equals the brute-force oracle on tiny clouds with turning boxes") {
  int turned = 0;
  for (std::uint64_t seed = 1; seed <= 12; ++seed) {
    const auto s = turning_scene(seed, 1 + static_cast<int>(seed % 3), 40, 0.05);
    for (const bool consistency : {false, true}) {
      for (const bool bidi : {true, false}) {
        rvloss::Options opt =
            se2_options(consistency ? rvloss::Selection::consistency : rvloss::Selection::votes);
        opt.bidirectional = bidi;
        opt.k = seed % 2 ? 10 : 4;
        opt.se2_iterations = seed % 4 == 0 ? 1 : 10;
        oracle::Rule rule = se2_rule(consistency);
        rule.iterations = opt.se2_iterations;
        const auto r = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
        const auto o =
            oracle::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt.voting_step, opt.k, bidi, 1, 1, rule);
        REQUIRE(r.rigid0 == o.rigid0);
        REQUIRE(r.free0 == o.free0);
        CHECK(r.loss == doctest::Approx(o.loss).epsilon(1e-12));
        CHECK((r.grad - o.grad).cwiseAbs().maxCoeff() < 1e-12);
        if (bidi) {
          REQUIRE(r.rigid1 == o.rigid1);
          REQUIRE(r.free1 == o.free1);
        }
      }
    }
    const auto f = oracle::runoff(s.P0, s.P1, s.F0, s.c0, 0.01, 10, se2_rule());
    for (const long long m : f.yaw) turned += m != 0;
  }
  CHECK(turned >= 10);  // the oracle comparison covers fitted yaws, not only translations
}

TEST_CASE("se2: yaw 0 is the translation model to the bit; results do not depend on threads") {
  // Boxes that only translate: the fits round to yaw 0 or lose the support count, so every
  // cluster keeps its translation and the results are identical to the bit.
  for (std::uint64_t seed = 1; seed <= 6; ++seed) {
    const auto s = turning_scene(seed, 4, 60, 0.05, 0.0);
    rvloss::Options opt = se2_options();
    results::check_identical(rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1),
                             rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
  }
  const auto s = turning_scene(5, 4, 200, 0.1);
  rvloss::Options opt = se2_options();
  opt.num_threads = 1;
  const auto one = rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt);
  CHECK_FALSE(one.rigid0 == rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1).rigid0);
  rvloss::Workspace<double> ws;
  for (const int threads : {2, 3, 4}) {
    opt.num_threads = threads;
    results::check_identical(one, rvloss::compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
    results::check_identical(one, ws.compute(s.P0, s.P1, s.F0, s.c0, s.c1, opt));
    CHECK(ws.refine(s.P0, s.P1, s.F0, s.c0, opt).rigid == one.rigid0);
    CHECK(rvloss::refine(s.P0, s.P1, s.F0, s.c0, opt).free == one.free0);
  }
}

TEST_CASE("se2: synthetic vehicles turning at known yaw rates: yaw within one step, lower EPE") {
  rvloss::SceneOptions params;
  params.num_static = 0;
  std::vector<rvloss::SceneObject> objects;
  const auto vehicle = [&](rvloss::ObjectKind kind, double x, double y, double heading,
                           double speed, double yaw_rate) {
    rvloss::SceneObject o;
    o.kind = kind;
    const bool truck = kind == rvloss::ObjectKind::kTruck;
    o.half_extent = truck ? Eigen::Vector3d(5.0, 1.25, 1.6) : Eigen::Vector3d(2.25, 0.95, 0.75);
    o.center = Eigen::Vector3d(x, y, o.half_extent.z() + 0.2);
    o.yaw = heading;
    o.velocity = speed * Eigen::Vector2d(std::cos(heading), std::sin(heading));
    o.yaw_rate = yaw_rate;
    objects.push_back(o);
  };
  vehicle(rvloss::ObjectKind::kCar, 12, 6, 0.3, 8, 0.5);
  vehicle(rvloss::ObjectKind::kCar, -10, 8, 2.0, 6, -0.8);
  vehicle(rvloss::ObjectKind::kTruck, 8, -12, -0.4, 5, 0.3);
  vehicle(rvloss::ObjectKind::kTruck, -14, -6, 1.2, 7, -0.5);
  vehicle(rvloss::ObjectKind::kCar, 20, -3, 1.6, 10, 0.0);  // straight
  vehicle(rvloss::ObjectKind::kCar, -6, -15, 0.1, 0, 0.0);  // parked
  rvloss::SceneObject wall;
  wall.kind = rvloss::ObjectKind::kWall;
  wall.half_extent = Eigen::Vector3d(10, 0.2, 1.5);
  wall.center = Eigen::Vector3d(0, 22, 1.6);
  objects.push_back(wall);
  const rvloss::ScenePair sp = rvloss::make_scene(params, objects);
  const double dt = params.frame_dt;

  rvloss::Options se2 = se2_options(), tr;
  const auto a = rvloss::refine(sp.P0, sp.P1, sp.flow0, sp.object0, tr);
  const auto b = rvloss::refine(sp.P0, sp.P1, sp.flow0, sp.object0, se2);
  for (std::size_t id = 0; id < objects.size(); ++id) {
    std::vector<Eigen::Index> rows;
    for (Eigen::Index i = 0; i < sp.P0.rows(); ++i)
      if (sp.object0[i] == static_cast<int>(id)) rows.push_back(i);
    REQUIRE(rows.size() >= 50);
    const double yaw = objects[id].yaw_rate * dt;
    CAPTURE(id);
    CAPTURE(yaw);
    if (yaw == 0) {
      for (auto i : rows) {
        REQUIRE(b.rigid.row(i) == a.rigid.row(i));
        REQUIRE(b.free.row(i) == a.free.row(i));
      }
      continue;
    }
    const double fitted = fitted_yaw(sp.P0, b.rigid, rows);
    CAPTURE(fitted);
    // Car 0 is seen nearly end-on (its rear face and little of a side): point-to-point fits
    // underestimate its yaw (0.035 rad for 0.05); the others come within one yaw step.
    CHECK(std::abs(fitted - yaw) <= (id == 0 ? 3 : 1) * se2.yaw_step + 1e-9);
    const double epe_t = mean_epe(a.rigid, sp.flow0, rows),
                 epe_s = mean_epe(b.rigid, sp.flow0, rows);
    CAPTURE(epe_t);
    CAPTURE(epe_s);
    CHECK(epe_s < epe_t);
  }
}

TEST_CASE("se2: straight-moving and static objects of generated scenes keep the translation") {
  for (std::uint64_t seed = 1; seed <= 3; ++seed) {
    rvloss::SceneOptions params;
    params.seed = seed;
    params.turning_fraction = 0;
    const rvloss::ScenePair sp = rvloss::make_scene(params);
    const auto a = rvloss::refine(sp.P0, sp.P1, sp.flow0, sp.object0);
    const auto b = rvloss::refine(sp.P0, sp.P1, sp.flow0, sp.object0, se2_options());
    CHECK(a.rigid == b.rigid);
    CHECK(a.free == b.free);
  }
}
