#include <doctest/doctest.h>

#include <cmath>
#include <limits>
#include <rvloss/cluster/hdbscan_schema.hpp>
#include <rvloss/compute.hpp>
#include <rvloss/options_schema.hpp>
#include <set>
#include <string>
#include <vector>

namespace {

/// The argument a call's rvloss::invalid_argument names, or "" when it returns.
template <class F>
std::string failing_argument(F&& f) {
  try {
    f();
  } catch (const rvloss::invalid_argument& e) {
    return e.argument();
  }
  return "";
}

/// Values just outside and just inside the bounds of a numeric row (and NaN, inf where the row
/// wants finite values).
template <class S, class T>
void edge_values(const rvloss::Field<S, T>& f, std::vector<T>& bad, std::vector<T>& good) {
  const rvloss::Range& r = f.range;
  const double inf = std::numeric_limits<double>::infinity();
  if constexpr (std::is_floating_point<T>::value) {
    bad.push_back(std::numeric_limits<T>::quiet_NaN());
    if (r.finite) {
      bad.push_back(inf);
      bad.push_back(-inf);
    }
    if (r.min > -inf) {
      bad.push_back(r.min_open ? r.min : std::nextafter(r.min, -inf));
      good.push_back(r.min_open ? std::nextafter(r.min, inf) : r.min);
    }
    if (r.max < inf) {
      bad.push_back(r.max_open ? r.max : std::nextafter(r.max, inf));
      good.push_back(r.max_open ? std::nextafter(r.max, -inf) : r.max);
    }
  } else {
    if (r.min > static_cast<double>(std::numeric_limits<T>::min())) {
      const auto lo = static_cast<T>(r.min);
      bad.push_back(static_cast<T>(lo - 1));
      good.push_back(lo);
    }
  }
}

/// Every row of Schema<S>: the struct's own check (`check`) and check_fields() accept its
/// default, the values at its bounds and, for enums, every choice; both refuse, naming the row,
/// the values just outside and an enum value that is no choice.
template <class S, class Check>
void check_against_schema(const S& defaults, Check check) {
  std::set<std::string> names;
  rvloss::for_each_field<S>([&](const auto& f) {
    using T = typename std::decay_t<decltype(f)>::value_type;
    INFO(f.name);
    CHECK(names.insert(f.name).second);
    CHECK(rvloss::allowed(f, defaults.*f.member));
    std::vector<T> bad, good;
    if constexpr (std::decay_t<decltype(f)>::kind == rvloss::OptionKind::choice) {
      for (std::size_t i = 0; i < f.num_choices; ++i) good.push_back(f.choices[i].value);
      bad.push_back(static_cast<T>(7));
    } else if constexpr (std::decay_t<decltype(f)>::kind != rvloss::OptionKind::boolean) {
      edge_values(f, bad, good);
    }
    for (const T& v : good) {
      S s = defaults;
      s.*f.member = v;
      INFO(rvloss::value_text(f, v));
      CHECK(failing_argument([&] { check(s); }) == "");
      CHECK(failing_argument([&] { rvloss::check_fields(s); }) == "");
    }
    for (const T& v : bad) {
      S s = defaults;
      s.*f.member = v;
      INFO(rvloss::value_text(f, v));
      CHECK(failing_argument([&] { check(s); }) == f.name);
      CHECK(failing_argument([&] { rvloss::check_fields(s); }) == f.name);
    }
  });
}

}  // namespace

TEST_CASE("options schema: compute()'s checks of Options agree with Schema<Options>") {
  CHECK(rvloss::num_fields<rvloss::Options>() == 12);
  check_against_schema(rvloss::Options{},
                       [](const rvloss::Options& o) { rvloss::detail::check_options(o); });
  // Through compute() itself, on a small valid pair.
  Eigen::MatrixX3d P(4, 3);
  P << 0, 0, 0, 1, 0, 0, 0, 1, 0, 1, 1, 0;
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(4);
  rvloss::Options o;
  o.voting_step = 0;
  CHECK(failing_argument([&] { rvloss::compute(P, P, P, c, c, o); }) == "voting_step");
  o = {};
  o.yaw_step = 4;
  CHECK(failing_argument([&] { rvloss::compute(P, P, P, c, c, o); }) == "yaw_step");
}

TEST_CASE("options schema: hdbscan()'s checks of HdbscanOptions agree with its schema") {
  CHECK(rvloss::num_fields<rvloss::HdbscanOptions>() == 7);
  for (const char* preset : rvloss::kHdbscanPresets)
    check_against_schema(rvloss::hdbscan_preset(preset), [](const rvloss::HdbscanOptions& p) {
      rvloss::detail::hdb::check_params(p);
    });
  CHECK(rvloss::hdbscan_preset("opensceneflow").min_cluster_size ==
        rvloss::HdbscanOptions::opensceneflow().min_cluster_size);
  CHECK(rvloss::hdbscan_preset("opensceneflow_cluster").alpha ==
        rvloss::HdbscanOptions::opensceneflow_cluster().alpha);
  CHECK(failing_argument([] { rvloss::hdbscan_preset("seflow"); }) == "preset");
}

TEST_CASE("options schema: set_option() parses by name and refuses bad text naming the option") {
  rvloss::Options o;
  CHECK(rvloss::set_option(o, "voting_step", "0.02"));
  CHECK(o.voting_step == 0.02);
  CHECK(rvloss::set_option(o, "k", "3"));
  CHECK(o.k == 3);
  CHECK(rvloss::set_option(o, "rigid_model", "se2"));
  CHECK(o.rigid_model == rvloss::RigidModel::se2);
  CHECK(rvloss::set_option(o, "bidirectional", "false"));
  CHECK(!o.bidirectional);
  CHECK(rvloss::set_option(o, "max_votes", "18446744073709551615"));
  CHECK(o.max_votes == std::numeric_limits<std::size_t>::max());
  CHECK(!rvloss::set_option(o, "voting-step", "0.02"));
  const rvloss::Options before = o;
  for (const auto& [name, text] :
       std::vector<std::pair<std::string, std::string>>{{"voting_step", "0"},
                                                        {"voting_step", "abc"},
                                                        {"voting_step", "nan"},
                                                        {"voting_step", "inf"},
                                                        {"voting_step", ""},
                                                        {"k", "0"},
                                                        {"k", "2.5"},
                                                        {"k", "99999999999"},
                                                        {"max_votes", "-1"},
                                                        {"max_votes", "99999999999999999999"},
                                                        {"yaw_step", "3.2"},
                                                        {"selection", "most"},
                                                        {"bidirectional", "yes"}}) {
    INFO(name << " = '" << text << "'");
    CHECK(failing_argument([&, n = name, t = text] { rvloss::set_option(o, n, t); }) == name);
  }
  CHECK(o.voting_step == before.voting_step);  // a refused value leaves the field as it was
  CHECK(o.k == before.k);
}

TEST_CASE("options schema: messages and help text come from the rows") {
  rvloss::Options o;
  o.voting_step = 0;
  try {
    rvloss::check_fields(o);
    FAIL("no error");
  } catch (const rvloss::invalid_argument& e) {
    CHECK(std::string(e.what()) == "voting_step: must be finite and > 0, got 0");
  }
  o = {};
  o.yaw_step = 4;
  CHECK_THROWS_WITH(rvloss::check_fields(o), "yaw_step: must be finite and in (0, pi], got 4");
  const std::string help = rvloss::options_help<rvloss::Options>();
  rvloss::for_each_field<rvloss::Options>([&](const auto& f) {
    CHECK(help.find(std::string("  ") + f.name + " = ") != std::string::npos);
  });
  CHECK(help.find("voting_step = 0.01 ") != std::string::npos);
  CHECK(help.find("selection = votes ") != std::string::npos);
  CHECK(rvloss::options_help(rvloss::HdbscanOptions::opensceneflow())
            .find("min_cluster_size = 20 ") != std::string::npos);
}
