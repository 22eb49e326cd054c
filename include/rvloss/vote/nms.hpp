#pragma once
/// \file vote/nms.hpp
/// Peak selection on a sparse vote histogram: non-maximum suppression then top-k.
///
/// NMS policy contract (see `DefaultPolicy::nms_type`):
///   template <class Votes>
///   void select(const Votes& votes, int k, std::vector<Bin>& out) const;
/// fills `out` with the candidate bins, best first (`out` is reused scratch space).

#include <algorithm>
#include <vector>

#include "rvloss/vote/votes.hpp"

namespace rvloss {

/// docs/semantics.md peak suppression: bin b survives unless a 3 x 3 neighbour n has
/// count(n) > count(b), or count(n) == count(b) and key(n) < key(b). Survivors are ranked by
/// count descending then key ascending; the first k_eff = min(k, survivors) are kept.
struct PeakNms {
  template <class Votes>
  void select(const Votes& votes, int k, std::vector<Bin>& out) const {
    out.clear();
    for (const Bin& b : votes.bins()) {
      bool survives = true;
      for (std::int32_t dx = -1; dx <= 1 && survives; ++dx)
        for (std::int32_t dy = -1; dy <= 1; ++dy) {
          if (dx == 0 && dy == 0) continue;
          const Key n = shift_key(b.key, dx, dy);
          if (ranks_before(Bin{n, votes.count(n)}, b)) {
            survives = false;
            break;
          }
        }
      if (survives) out.push_back(b);
    }
    keep_best(out, k);
  }

  /// Sorts the best min(k, size) bins of `bins` to the front and drops the rest.
  static void keep_best(std::vector<Bin>& bins, int k) {
    const auto keep = std::min(bins.size(), static_cast<std::size_t>(k));
    std::partial_sort(bins.begin(), bins.begin() + static_cast<std::ptrdiff_t>(keep), bins.end(),
                      ranks_before);
    bins.resize(keep);
  }
};

/// The paper's listing taken literally (opt-in, for ablation): the histogram is replaced by
/// its 3 x 3 max-pool (a dilation: empty cells next to a bin get its count) and the top-k cells
/// of the dilated grid are the candidates, so one peak can yield up to 9 adjacent candidates.
/// Ties are ranked by key ascending.
struct MaxPoolNms {
  template <class Votes>
  void select(const Votes& votes, int k, std::vector<Bin>& out) const {
    out.clear();
    for (const Bin& b : votes.bins())
      for (std::int32_t dx = -1; dx <= 1; ++dx)
        for (std::int32_t dy = -1; dy <= 1; ++dy) out.push_back({shift_key(b.key, dx, dy), 0});
    std::sort(out.begin(), out.end(), [](const Bin& a, const Bin& b) { return a.key < b.key; });
    out.erase(std::unique(out.begin(), out.end(),
                          [](const Bin& a, const Bin& b) { return a.key == b.key; }),
              out.end());
    for (Bin& cell : out)
      for (std::int32_t dx = -1; dx <= 1; ++dx)
        for (std::int32_t dy = -1; dy <= 1; ++dy)
          cell.count = std::max(cell.count, votes.count(shift_key(cell.key, dx, dy)));
    PeakNms::keep_best(out, k);
  }
};

}  // namespace rvloss
