#include <doctest/doctest.h>

#include <algorithm>
#include <map>
#include <rvloss/vote/nms.hpp>
#include <vector>

#include "scenes.hpp"

namespace {

struct Cell {
  int x, y, n;
};

rvloss::SortedVotes votes_of(const std::vector<Cell>& cells) {
  rvloss::SortedVotes v;
  for (const auto& c : cells)
    for (int i = 0; i < c.n; ++i) v.add(rvloss::make_key(c.x, c.y));
  v.finalize();
  return v;
}

template <class Nms = rvloss::PeakNms, class Votes>
std::vector<std::pair<int, int>> peaks(const Votes& v, int k) {
  std::vector<rvloss::Bin> out;
  Nms{}.select(v, k, out);
  std::vector<std::pair<int, int>> r;
  for (const auto& b : out) r.emplace_back(rvloss::key_x(b.key), rvloss::key_y(b.key));
  return r;
}

using P = std::vector<std::pair<int, int>>;

}  // namespace

TEST_CASE("nms: hand-computed grid with isolated peaks, ranks by count then key") {
  // Counts (x, y): peak 5 at (0,0) with shoulders 3, peak 4 at (5,5), peak 4 at (-5,2).
  const auto v = votes_of({{0, 0, 5}, {1, 0, 3}, {0, -1, 3}, {5, 5, 4}, {-5, 2, 4}, {6, 6, 1}});
  CHECK(peaks(v, 10) == P{{0, 0}, {-5, 2}, {5, 5}});
  CHECK(peaks(v, 2) == P{{0, 0}, {-5, 2}});
  CHECK(peaks(v, 1) == P{{0, 0}});
}

TEST_CASE("nms: plateaus keep only their smallest key, diagonals included") {
  // A 2 x 2 plateau of 3s: only (0,0) survives; a diagonal pair: only the smaller key.
  const auto plateau = votes_of({{0, 0, 3}, {0, 1, 3}, {1, 0, 3}, {1, 1, 3}});
  CHECK(peaks(plateau, 10) == P{{0, 0}});
  const auto diagonal = votes_of({{4, 4, 2}, {3, 5, 2}});
  CHECK(peaks(diagonal, 10) == P{{3, 5}});
  // On a 3 x 3 plateau every cell but (0,0) has an equal neighbour with a smaller key.
  std::vector<Cell> wide;
  for (int x = 0; x < 3; ++x)
    for (int y = 0; y < 3; ++y) wide.push_back({x, y, 2});
  CHECK(peaks(votes_of(wide), 10) == P{{0, 0}});
  // Cells two apart on a plateau line both survive (not neighbours).
  CHECK(peaks(votes_of({{0, 0, 2}, {2, 0, 2}}), 10) == P{{0, 0}, {2, 0}});
}

TEST_CASE("nms: fewer peaks than k, a single vote, negative bins") {
  CHECK(peaks(votes_of({{-3, -7, 1}}), 10) == P{{-3, -7}});
  const auto v = votes_of({{-1, -1, 2}, {-2, -1, 1}, {10, 10, 1}});
  CHECK(peaks(v, 5) == P{{-1, -1}, {10, 10}});
}

TEST_CASE("nms: sparse peak suppression equals a dense brute force on random histograms") {
  scenes::Rng rng(5);
  for (int round = 0; round < 200; ++round) {
    const int w = 2 + rng.below(6);
    std::map<std::pair<int, int>, int> dense;
    std::vector<Cell> cells;
    for (int x = -w; x <= w; ++x)
      for (int y = -w; y <= w; ++y)
        if (rng.below(3) == 0) {
          const int n = 1 + rng.below(4);
          cells.push_back({x, y, n});
          dense[{x, y}] = n;
        }
    if (cells.empty()) continue;
    auto count = [&](int x, int y) {
      const auto it = dense.find({x, y});
      return it == dense.end() ? 0 : it->second;
    };
    std::vector<std::pair<int, std::pair<int, int>>> survivors;  // (-count, key)
    for (const auto& kv : dense) {
      bool keep = true;
      for (int dx = -1; dx <= 1; ++dx)
        for (int dy = -1; dy <= 1; ++dy) {
          if (!dx && !dy) continue;
          const std::pair<int, int> n{kv.first.first + dx, kv.first.second + dy};
          const int cn = count(n.first, n.second);
          if (cn > kv.second || (cn == kv.second && n < kv.first)) keep = false;
        }
      if (keep) survivors.push_back({-kv.second, kv.first});
    }
    std::sort(survivors.begin(), survivors.end());
    const int k = 1 + rng.below(6);
    P expect;
    for (std::size_t i = 0; i < survivors.size() && static_cast<int>(i) < k; ++i)
      expect.push_back(survivors[i].second);
    REQUIRE(peaks(votes_of(cells), k) == expect);
    rvloss::HashVotes h;
    for (const auto& c : cells)
      for (int i = 0; i < c.n; ++i) h.add(rvloss::make_key(c.x, c.y));
    h.finalize();
    REQUIRE(peaks(h, k) == expect);
  }
}

TEST_CASE("nms: the paper-literal max-pool returns copies of one peak") {
  const auto v = votes_of({{0, 0, 5}, {10, 10, 2}});
  // The dilated grid holds 5 in the 9 cells around (0,0); top-3 are three of them by key.
  CHECK(peaks<rvloss::MaxPoolNms>(v, 3) == P{{-1, -1}, {-1, 0}, {-1, 1}});
  const auto all = peaks<rvloss::MaxPoolNms>(v, 20);
  CHECK(all.size() == 18);
  CHECK(all[8] == std::pair<int, int>{1, 1});
  CHECK(all[9] == std::pair<int, int>{9, 9});
  CHECK(peaks<rvloss::PeakNms>(v, 3) == P{{0, 0}, {10, 10}});
}
