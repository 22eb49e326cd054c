#pragma once
/// \file vote/votes.hpp
/// Sparse 2D vote containers. A vote is a quantized (dx, dy) motion, packed into a `Key`
/// (vote/keys.hpp) whose unsigned order equals the lexicographic order of the signed pair.
///
/// Vote container contract (a policy; see `DefaultPolicy::votes_type`):
///   void clear();                         // drop all votes, keep capacity
///   void add(Key key);                    // one vote of weight 1
///   void finalize();                      // after the last add, before any query
///   const std::vector<Bin>& bins() const; // every bin with >= 1 vote, in any order
///   std::uint32_t count(Key key) const;   // votes of a bin, 0 if absent
/// Memory is O(votes): there is never a grid.

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <unordered_map>
#include <vector>

#include "rvloss/vote/keys.hpp"

namespace rvloss {

/// A bin and its number of votes.
struct Bin {
  Key key;
  std::uint32_t count;
};

/// Sorts `keys` and appends one bin per distinct key to `bins`, in key order.
inline void count_sorted(std::vector<Key>& keys, std::vector<Bin>& bins) {
  std::sort(keys.begin(), keys.end());
  for (std::size_t i = 0; i < keys.size();) {
    std::size_t j = i + 1;
    while (j < keys.size() && keys[j] == keys[i]) ++j;
    bins.push_back({keys[i], static_cast<std::uint32_t>(j - i)});
    i = j;
  }
}

/// Default container: votes appended to a vector, then counted, `count` is a binary search
/// over the bins sorted by key. When the votes' (ix, iy) bounding box is small against the
/// number of votes they are counted on a dense grid local to that box (O(votes + cells)),
/// otherwise sorted and run-length counted.
class SortedVotes {
 public:
  void clear() {
    keys_.clear();
    bins_.clear();
  }
  void add(Key key) { keys_.push_back(key); }
  void finalize() {
    if (keys_.empty()) return;
    std::int64_t x0 = key_x(keys_[0]), x1 = x0, y0 = key_y(keys_[0]), y1 = y0;
    for (const Key k : keys_) {
      x0 = std::min<std::int64_t>(x0, key_x(k));
      x1 = std::max<std::int64_t>(x1, key_x(k));
      y0 = std::min<std::int64_t>(y0, key_y(k));
      y1 = std::max<std::int64_t>(y1, key_y(k));
    }
    const auto w = static_cast<std::uint64_t>(x1 - x0 + 1),
               h = static_cast<std::uint64_t>(y1 - y0 + 1);
    if (keys_.size() >= 256 && w * h <= 2 * keys_.size()) {
      grid_.assign(w * h, 0u);
      for (const Key k : keys_)
        ++grid_[static_cast<std::uint64_t>(key_x(k) - x0) * h +
                static_cast<std::uint64_t>(key_y(k) - y0)];
      for (std::uint64_t c = 0; c < grid_.size(); ++c)
        if (grid_[c])
          bins_.push_back(
              {make_key(static_cast<std::int32_t>(x0 + static_cast<std::int64_t>(c / h)),
                        static_cast<std::int32_t>(y0 + static_cast<std::int64_t>(c % h))),
               grid_[c]});
      return;
    }
    count_sorted(keys_, bins_);
  }
  /// Bins sorted by key.
  const std::vector<Bin>& bins() const { return bins_; }
  std::uint32_t count(Key key) const {
    const auto it = std::lower_bound(bins_.begin(), bins_.end(), key,
                                     [](const Bin& b, Key k) { return b.key < k; });
    return it != bins_.end() && it->key == key ? it->count : 0u;
  }

 private:
  std::vector<Key> keys_;
  std::vector<Bin> bins_;
  std::vector<std::uint32_t> grid_;
};

/// Alternative container: a hash map from key to count (for benchmarking variants).
class HashVotes {
 public:
  void clear() {
    map_.clear();
    bins_.clear();
  }
  void add(Key key) { ++map_[key]; }
  void finalize() {
    bins_.reserve(map_.size());
    for (const auto& kv : map_) bins_.push_back({kv.first, kv.second});
  }
  const std::vector<Bin>& bins() const { return bins_; }
  std::uint32_t count(Key key) const {
    const auto it = map_.find(key);
    return it == map_.end() ? 0u : it->second;
  }

 private:
  std::unordered_map<Key, std::uint32_t> map_;
  std::vector<Bin> bins_;
};

/// True when bin `a` ranks before bin `b`: more votes, then smaller key.
inline bool ranks_before(const Bin& a, const Bin& b) {
  return a.count != b.count ? a.count > b.count : a.key < b.key;
}

/// The bin with the most votes, ties to the smallest key (votes must not be empty).
template <class Votes>
Bin top_bin(const Votes& votes) {
  const auto& bins = votes.bins();
  Bin best = bins.front();
  for (const Bin& b : bins)
    if (ranks_before(b, best)) best = b;
  return best;
}

}  // namespace rvloss
