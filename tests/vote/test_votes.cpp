#include <doctest/doctest.h>

#include <algorithm>
#include <limits>
#include <map>
#include <rvloss/vote/votes.hpp>
#include <type_traits>
#include <utility>
#include <vector>

#include "scenes.hpp"

TEST_CASE("votes: keys order like (ix, iy) lexicographically and decode back") {
  const std::int32_t lo = std::numeric_limits<std::int32_t>::min() + 2;
  const std::int32_t hi = std::numeric_limits<std::int32_t>::max() - 2;
  std::vector<std::pair<std::int32_t, std::int32_t>> v{{0, 0},   {-1, 5},  {-1, -5}, {3, -7},
                                                       {lo, hi}, {hi, lo}, {2, 2},   {0, -1}};
  scenes::Rng rng(3);
  for (int i = 0; i < 200; ++i) v.emplace_back(rng.below(41) - 20, rng.below(41) - 20);
  for (const auto& a : v) {
    CHECK(rvloss::key_x(rvloss::make_key(a.first, a.second)) == a.first);
    CHECK(rvloss::key_y(rvloss::make_key(a.first, a.second)) == a.second);
    for (const auto& b : v)
      REQUIRE((rvloss::make_key(a.first, a.second) < rvloss::make_key(b.first, b.second)) ==
              (a < b));
  }
  CHECK(rvloss::shift_key(rvloss::make_key(-1, 1), 1, -2) == rvloss::make_key(0, -1));
}

TEST_CASE("votes: quantize rounds half up, bins centred on multiples of step") {
  CHECK(rvloss::quantize(0.0, 0.01) == 0);
  CHECK(rvloss::quantize(0.0049, 0.01) == 0);
  CHECK(rvloss::quantize(0.0051, 0.01) == 1);
  CHECK(rvloss::quantize(-0.0051, 0.01) == -1);
  CHECK(rvloss::quantize(0.5, 1.0) == 1);   // floor(0.5 + 0.5)
  CHECK(rvloss::quantize(-0.5, 1.0) == 0);  // floor(-0.5 + 0.5)
  CHECK(rvloss::quantize(-1.5, 1.0) == -1);
  CHECK(rvloss::quantize(1.234, 0.1) == 12);
}

// Rounds alternate compact votes (SortedVotes counts them on a local dense grid) and spread
// votes (sorted and run-length counted), at several sizes.
template <class Votes>
void check_container() {
  scenes::Rng rng(7);
  Votes votes;
  for (int round = 0; round < 6; ++round) {
    votes.clear();
    std::map<rvloss::Key, std::uint32_t> expect;
    const int spread = round % 2 ? 3000 : 4, count = round < 2 ? 100 : 500 * round;
    for (int i = 0; i < count; ++i) {
      const rvloss::Key k =
          rvloss::make_key(rng.below(2 * spread + 1) - spread, rng.below(9) - 4 - 2 * round);
      votes.add(k);
      ++expect[k];
    }
    votes.finalize();
    REQUIRE(votes.bins().size() == expect.size());
    for (const auto& b : votes.bins()) REQUIRE(expect.at(b.key) == b.count);
    if (std::is_same<Votes, rvloss::SortedVotes>::value)
      REQUIRE(
          std::is_sorted(votes.bins().begin(), votes.bins().end(),
                         [](const rvloss::Bin& a, const rvloss::Bin& b) { return a.key < b.key; }));
    for (int x = -6; x <= 6; ++x)
      for (int y = -16; y <= 6; ++y) {
        const rvloss::Key k = rvloss::make_key(x, y);
        const auto it = expect.find(k);
        REQUIRE(votes.count(k) == (it == expect.end() ? 0u : it->second));
      }
  }
}

TEST_CASE("votes: sorted and hash containers count like a std::map") {
  check_container<rvloss::SortedVotes>();
  check_container<rvloss::HashVotes>();
  rvloss::SortedVotes s;
  for (int i : {3, 1, 3, 2, 1, 3}) s.add(rvloss::make_key(i, 0));
  s.finalize();
  REQUIRE(s.bins().size() == 3);
  CHECK(std::is_sorted(s.bins().begin(), s.bins().end(),
                       [](const rvloss::Bin& a, const rvloss::Bin& b) { return a.key < b.key; }));
}

TEST_CASE("votes: top_bin takes the most votes, ties to the smallest key") {
  rvloss::SortedVotes v;
  for (auto k : {rvloss::make_key(2, 0), rvloss::make_key(2, 0), rvloss::make_key(-1, 3),
                 rvloss::make_key(-1, 3), rvloss::make_key(0, 0)})
    v.add(k);
  v.finalize();
  CHECK(rvloss::top_bin(v).key == rvloss::make_key(-1, 3));
  CHECK(rvloss::top_bin(v).count == 2);
}

TEST_CASE("votes: count_sorted sorts and run-length counts, appending to the bins") {
  std::vector<rvloss::Key> keys{rvloss::make_key(2, -1), rvloss::make_key(-3, 4),
                                rvloss::make_key(2, -1), rvloss::make_key(0, 0),
                                rvloss::make_key(2, -1)};
  std::vector<rvloss::Bin> bins{{rvloss::make_key(9, 9), 7}};
  rvloss::count_sorted(keys, bins);
  REQUIRE(bins.size() == 4);
  CHECK(bins[0].count == 7);
  CHECK((bins[1].key == rvloss::make_key(-3, 4) && bins[1].count == 1));
  CHECK((bins[2].key == rvloss::make_key(0, 0) && bins[2].count == 1));
  CHECK((bins[3].key == rvloss::make_key(2, -1) && bins[3].count == 3));
  std::vector<rvloss::Key> none;
  rvloss::count_sorted(none, bins);
  CHECK(bins.size() == 4);
}
