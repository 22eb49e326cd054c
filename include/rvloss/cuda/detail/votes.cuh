#pragma once
/// \file cuda/detail/votes.cuh
/// Vote histograms on the device, by sort and reduce-by-key: votes (cluster, key) are sorted by
/// cluster then key and run-length counted into bins; the 3 x 3 peak suppression looks its
/// neighbours up in the cluster's sorted keys; the segmented top-k sorts the survivors by
/// (cluster, count descending, key ascending); the stage-2 winner is a reduce-by-key over the
/// cluster's bins. The same rules as votes.hpp and nms.hpp (docs/semantics.md steps 3-5).

#include <thrust/binary_search.h>
#include <thrust/copy.h>
#include <thrust/execution_policy.h>
#include <thrust/fill.h>
#include <thrust/for_each.h>
#include <thrust/functional.h>
#include <thrust/gather.h>
#include <thrust/iterator/constant_iterator.h>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/iterator/discard_iterator.h>
#include <thrust/iterator/zip_iterator.h>
#include <thrust/reduce.h>
#include <thrust/scan.h>
#include <thrust/sequence.h>
#include <thrust/sort.h>
#include <thrust/transform.h>
#include <thrust/tuple.h>

#include <cstdint>

#include "rvloss/cuda/detail/config.cuh"
#include "rvloss/cuda/detail/keys.cuh"
#include "rvloss/cuda/detail/memory.cuh"

namespace rvloss {
namespace cuda {
namespace detail {

/// Bins of per-cluster vote histograms: bin b is key[b] of cluster[b] with count[b] votes,
/// sorted by cluster then key; cluster c owns bins [seg[c], seg[c + 1]).
struct Histogram {
  Buffer<std::uint32_t> cluster;
  Buffer<Key> key;
  Buffer<std::uint32_t> count;
  Buffer<std::uint64_t> seg;  ///< #clusters + 1
  std::uint64_t size = 0;     ///< number of bins
};

/// Counts the `n` votes (cluster[v], key[v]) of `nc` clusters (each with at least one vote);
/// sorts both arrays in place.
inline Histogram histogram(DeviceWorkspace& ws, std::uint32_t* cluster, Key* key, std::uint64_t n,
                           std::uint32_t nc) {
  auto pol = policy(ws);
  thrust::stable_sort_by_key(pol, key, key + n, cluster);
  thrust::stable_sort_by_key(pol, cluster, cluster + n, key);
  Histogram h{Buffer<std::uint32_t>(ws, n), Buffer<Key>(ws, n), Buffer<std::uint32_t>(ws, n),
              Buffer<std::uint64_t>(ws, std::uint64_t{nc} + 1), 0};
  const auto votes = thrust::make_zip_iterator(thrust::make_tuple(cluster, key));
  const auto bins = thrust::make_zip_iterator(thrust::make_tuple(h.cluster.get(), h.key.get()));
  const auto ends =
      thrust::reduce_by_key(pol, votes, votes + static_cast<std::ptrdiff_t>(n),
                            thrust::constant_iterator<std::uint32_t>(1), bins, h.count.get());
  h.size = static_cast<std::uint64_t>(ends.second - h.count.get());
  thrust::lower_bound(pol, h.cluster.get(), h.cluster.get() + h.size,
                      thrust::counting_iterator<std::uint32_t>(0),
                      thrust::counting_iterator<std::uint32_t>(nc + 1), h.seg.get());
  return h;
}

/// 1 where bin u survives the 3 x 3 suppression: no neighbour with more votes, or as many
/// votes and a smaller key (found by binary search in the cluster's sorted keys).
struct PeakSurvives {
  const std::uint32_t* cluster;
  const Key* key;
  const std::uint32_t* count;
  const std::uint64_t* seg;
  RVLOSS_HD std::uint8_t operator()(std::uint64_t u) const {
    const std::uint32_t c = cluster[u];
    const std::uint64_t b = seg[c], n = seg[c + 1] - b;
    const Key k = key[u];
    for (std::int32_t dx = -1; dx <= 1; ++dx)
      for (std::int32_t dy = -1; dy <= 1; ++dy) {
        if (dx == 0 && dy == 0) continue;
        const Key nk = make_key(key_x(k) + dx, key_y(k) + dy);
        const std::uint64_t at = b + lower_bound(key + b, n, nk);
        const std::uint32_t nc = at < b + n && key[at] == nk ? count[at] : 0u;
        if (ranks_before(nk, nc, k, count[u])) return 0;
      }
    return 1;
  }
};

struct IsSet {
  RVLOSS_HD bool operator()(std::uint8_t f) const { return f != 0; }
};

struct Descending {
  RVLOSS_HD std::uint32_t operator()(std::uint32_t c) const { return ~c; }
};

/// Stage-1 candidates: cluster c's are key[offset[c] .. offset[c + 1]), best first
/// (k_eff = min(k, survivors) of them).
struct Candidates {
  Buffer<std::uint32_t> count;   ///< k_eff per cluster
  Buffer<std::uint32_t> offset;  ///< #clusters + 1
  Buffer<Key> key;
};

/// Writes survivor t of the ranked order to its candidate slot when its rank is below k_eff.
struct PlaceCandidate {
  const std::uint32_t* cluster;  ///< ranked order
  const std::uint32_t* perm;     ///< ranked order -> survivor
  const Key* key;                ///< by survivor
  const std::uint64_t* seg;      ///< first ranked position of each cluster
  const std::uint32_t* count;
  const std::uint32_t* offset;
  Key* out;
  RVLOSS_HD void operator()(std::uint64_t t) const {
    const std::uint32_t c = cluster[t];
    const std::uint64_t j = t - seg[c];
    if (j < count[c]) out[offset[c] + j] = key[perm[t]];
  }
};

struct KEff {
  const std::uint64_t* seg;
  std::uint32_t k;
  RVLOSS_HD std::uint32_t operator()(std::uint32_t c) const {
    const std::uint64_t n = seg[c + 1] - seg[c];
    return n < k ? static_cast<std::uint32_t>(n) : k;
  }
};

/// Peak suppression and top-k of every cluster of `h` (`nc` clusters, k >= 1).
inline Candidates select_candidates(DeviceWorkspace& ws, const Histogram& h, std::uint32_t nc,
                                    std::uint32_t k) {
  auto pol = policy(ws);
  const std::uint64_t n = h.size;
  Buffer<std::uint8_t> keep(ws, n);
  thrust::transform(pol, thrust::counting_iterator<std::uint64_t>(0),
                    thrust::counting_iterator<std::uint64_t>(n), keep.get(),
                    PeakSurvives{h.cluster.get(), h.key.get(), h.count.get(), h.seg.get()});
  Buffer<std::uint32_t> s_cluster(ws, n), s_count(ws, n);
  Buffer<Key> s_key(ws, n);
  const auto bins =
      thrust::make_zip_iterator(thrust::make_tuple(h.cluster.get(), h.key.get(), h.count.get()));
  const auto survivors =
      thrust::make_zip_iterator(thrust::make_tuple(s_cluster.get(), s_key.get(), s_count.get()));
  const auto end = thrust::copy_if(pol, bins, bins + static_cast<std::ptrdiff_t>(n), keep.get(),
                                   survivors, IsSet{});
  const auto ns = static_cast<std::uint64_t>(end - survivors);

  // Survivors are sorted by (cluster, key): a stable sort by count descending, then a stable
  // sort by cluster, ranks them by (cluster, count descending, key ascending).
  Buffer<std::uint32_t> perm(ws, ns), order_key(ws, ns);
  thrust::sequence(pol, perm.get(), perm.get() + ns);
  thrust::transform(pol, s_count.get(), s_count.get() + ns, order_key.get(), Descending{});
  thrust::stable_sort_by_key(pol, order_key.get(), order_key.get() + ns, perm.get());
  thrust::gather(pol, perm.get(), perm.get() + ns, s_cluster.get(), order_key.get());
  thrust::stable_sort_by_key(pol, order_key.get(), order_key.get() + ns, perm.get());

  Candidates cand{Buffer<std::uint32_t>(ws, nc), Buffer<std::uint32_t>(ws, std::uint64_t{nc} + 1),
                  Buffer<Key>()};
  Buffer<std::uint64_t> seg(ws, std::uint64_t{nc} + 1);
  thrust::lower_bound(pol, order_key.get(), order_key.get() + ns,
                      thrust::counting_iterator<std::uint32_t>(0),
                      thrust::counting_iterator<std::uint32_t>(nc + 1), seg.get());
  thrust::transform(pol, thrust::counting_iterator<std::uint32_t>(0),
                    thrust::counting_iterator<std::uint32_t>(nc), cand.count.get(),
                    KEff{seg.get(), k});
  thrust::fill_n(pol, cand.offset.get() + nc, 1, 0u);
  thrust::copy_n(pol, cand.count.get(), nc, cand.offset.get());
  thrust::exclusive_scan(pol, cand.offset.get(), cand.offset.get() + nc + 1, cand.offset.get());
  const std::uint32_t total = read(ws, cand.offset.get(), nc);
  cand.key = Buffer<Key>(ws, total);
  thrust::for_each(pol, thrust::counting_iterator<std::uint64_t>(0),
                   thrust::counting_iterator<std::uint64_t>(ns),
                   PlaceCandidate{order_key.get(), perm.get(), s_key.get(), seg.get(),
                                  cand.count.get(), cand.offset.get(), cand.key.get()});
  return cand;
}

/// The better of two bins (key, count): more votes, then smaller key.
struct BetterBin {
  using Bin = thrust::tuple<Key, std::uint32_t>;
  RVLOSS_HD Bin operator()(const Bin& a, const Bin& b) const {
    return ranks_before(thrust::get<0>(a), thrust::get<1>(a), thrust::get<0>(b), thrust::get<1>(b))
               ? a
               : b;
  }
};

/// The top bin of every cluster of `h` (each has at least one bin) into out[c].
inline void top_bins(DeviceWorkspace& ws, const Histogram& h, std::uint32_t nc, Key* out) {
  auto pol = policy(ws);
  Buffer<std::uint32_t> counts(ws, nc);
  const auto values = thrust::make_zip_iterator(thrust::make_tuple(h.key.get(), h.count.get()));
  thrust::reduce_by_key(pol, h.cluster.get(), h.cluster.get() + h.size, values,
                        thrust::make_discard_iterator(),
                        thrust::make_zip_iterator(thrust::make_tuple(out, counts.get())),
                        thrust::equal_to<std::uint32_t>(), BetterBin{});
}

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
