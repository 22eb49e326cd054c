#pragma once
/// \file cuda/detail/grid.cuh
/// Exact nearest neighbour on the device: a sparse uniform grid of cubic cells (sorted keys of
/// the non-empty cells, points in cell order and, within a cell, by ascending x) searched ring
/// by ring around the query's cell. After ring r every unvisited point is farther than
/// sqrt((r h)^2 + g^2) (h the cell size, g the query's distance to the grid's box), so the
/// search stops as soon as the best squared distance is below that bound (with a relative
/// margin covering rounding). Rows and cells whose box lies beyond the best distance are skipped
/// (same margin), and a cell is swept outward from the query's x: a point whose float
/// (q_x - x)^2 alone exceeds the best distance ends the sweep in that direction, exactly (the
/// float distance is never below that square). So a query's distance evaluations follow the
/// points near it, not the cell's occupancy. Distances are computed exactly as KdTree computes
/// them and ties go to the smallest original index, so the answers equal KdTree::nearest bit for
/// bit. Memory is O(#points).

#include <thrust/binary_search.h>
#include <thrust/copy.h>
#include <thrust/execution_policy.h>
#include <thrust/fill.h>
#include <thrust/for_each.h>
#include <thrust/functional.h>
#include <thrust/gather.h>
#include <thrust/iterator/constant_iterator.h>
#include <thrust/iterator/counting_iterator.h>
#include <thrust/reduce.h>
#include <thrust/scan.h>
#include <thrust/sequence.h>
#include <thrust/sort.h>
#include <thrust/transform.h>

#include <cuda/std/limits>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>

#include "rvloss/cuda/detail/config.cuh"
#include "rvloss/cuda/detail/keys.cuh"
#include "rvloss/cuda/detail/memory.cuh"
#include "rvloss/cuda/detail/nn_stats.cuh"

namespace rvloss {
namespace cuda {
namespace detail {

/// Axis-aligned bounding box of float points.
struct Box {
  float lo[3], hi[3];
};

struct MergeBoxes {
  RVLOSS_HD Box operator()(const Box& a, const Box& b) const {
    Box r;
    for (int d = 0; d < 3; ++d) {
      r.lo[d] = b.lo[d] < a.lo[d] ? b.lo[d] : a.lo[d];
      r.hi[d] = b.hi[d] > a.hi[d] ? b.hi[d] : a.hi[d];
    }
    return r;
  }
};

/// Values per block of the bounding-box reduction.
constexpr std::uint64_t kBoxBlock = 4096;

/// boxes[b] = bounding box of points [b * kBoxBlock, ...) of (x, y, z), or of all the blocks'
/// boxes when `x` is null (then `boxes[0]` receives the merge of `boxes[0 .. n)`).
struct BlockBox {
  const float *x, *y, *z;
  std::uint64_t n;
  Box* boxes;
  RVLOSS_HD void operator()(std::uint64_t b) const {
    Box r = x ? Box{{x[b * kBoxBlock], y[b * kBoxBlock], z[b * kBoxBlock]},
                    {x[b * kBoxBlock], y[b * kBoxBlock], z[b * kBoxBlock]}}
              : boxes[0];
    const std::uint64_t end = x ? ((b + 1) * kBoxBlock < n ? (b + 1) * kBoxBlock : n) : n;
    for (std::uint64_t i = x ? b * kBoxBlock : 1; i < end; ++i)
      r = MergeBoxes{}(r, x ? Box{{x[i], y[i], z[i]}, {x[i], y[i], z[i]}} : boxes[i]);
    boxes[b] = r;
  }
};

/// Bounding box of the `n` >= 1 points (x[i], y[i], z[i]) (blocks, then their merge: no
/// dependence on scheduling).
inline Box bounding_box(DeviceWorkspace& ws, const float* x, const float* y, const float* z,
                        std::uint64_t n) {
  const std::uint64_t blocks = (n + kBoxBlock - 1) / kBoxBlock;
  Buffer<Box> boxes(ws, blocks);
  const thrust::counting_iterator<std::uint64_t> first(0);
  thrust::for_each(policy(ws), first, first + blocks, BlockBox{x, y, z, n, boxes.get()});
  thrust::for_each(policy(ws), first, first + 1,
                   BlockBox{nullptr, nullptr, nullptr, blocks, boxes.get()});
  return read(ws, boxes.get());
}

/// Device view of a Grid (trivially copyable, passed by value to kernels).
struct GridView {
  const float* x;  ///< coordinates by position (cell order)
  const float* y;
  const float* z;
  const std::uint32_t* index;  ///< original index of each position
  const std::uint64_t* cells;  ///< sorted keys of the non-empty cells
  const std::uint32_t* start;  ///< first position of each cell, and #points at the end
  std::uint64_t ncells;
  /// First cell of each row (iz * dims[1] + iy) and ncells at the end; null: rows are found
  /// by binary search over all cells (when a row table would outgrow the points).
  const std::uint32_t* rows;
  double lo[3];          ///< grid origin (the points' minimum), metres
  double h;              ///< cell size, metres
  std::int32_t dims[3];  ///< cells per axis (each < 2^21)
  double slack;          ///< widening of a cell's box for the rounding of cell(), metres

  /// Cell coordinate of `v` on axis `a`, clamped to the grid.
  RVLOSS_HD std::int32_t cell(float v, int a) const {
    const double t = (static_cast<double>(v) - lo[a]) / h;
    if (!(t > 0)) return 0;
    if (t >= static_cast<double>(dims[a])) return dims[a] - 1;
    return static_cast<std::int32_t>(t);
  }

  RVLOSS_HD static std::uint64_t pack(std::int32_t ix, std::int32_t iy, std::int32_t iz) {
    return (static_cast<std::uint64_t>(iz) << 42) | (static_cast<std::uint64_t>(iy) << 21) |
           static_cast<std::uint64_t>(ix);
  }

  struct Best {
    float dist;
    std::uint32_t pos, index;
  };

  static constexpr std::uint32_t kNone = 0xffffffffu;

  /// Distance along axis `a` from `v` to cell `i`'s slab (widened by `slack`; the border cells
  /// are open to the outside), metres.
  RVLOSS_HD double gap(float v, std::int32_t i, int a) const {
    const double t = static_cast<double>(v);
    const double b0 = lo[a] + static_cast<double>(i) * h - slack;
    const double b1 = lo[a] + static_cast<double>(i + 1) * h + slack;
    if (i > 0 && t < b0) return b0 - t;
    if (i < dims[a] - 1 && t > b1) return t - b1;
    return 0.0;
  }

  /// Whether every point at squared distance >= `g2` (double, m^2) loses to `best`: with a
  /// relative margin for the float distance's rounding and an absolute one below float's
  /// normal range.
  RVLOSS_HD static bool beyond(double g2, const Best& best) {
    return best.pos != kNone && g2 * (1 - 1e-5) > static_cast<double>(best.dist) + 1e-36;
  }

  RVLOSS_HD void visit(const float* q, std::uint32_t p, Best& best) const {
    const float dx = fsub(q[0], x[p]), dy = fsub(q[1], y[p]), dz = fsub(q[2], z[p]);
    const float d = fadd(fadd(fmul(dx, dx), fmul(dy, dy)), fmul(dz, dz));
    if (d < best.dist || (d == best.dist && index[p] < best.index)) best = {d, p, index[p]};
  }

  /// Visits the points of cell `c` (sorted by x) outward from q's x; a side ends at the first
  /// point whose squared x offset alone exceeds the best distance.
  RVLOSS_HD void sweep(const float* q, std::uint64_t c, Best& best, NnTally& tally) const {
    const std::uint32_t s = start[c], e = start[c + 1];
    const auto m = static_cast<std::uint32_t>(s + lower_bound(x + s, e - s, q[0]));
    for (std::uint32_t p = m; p < e; ++p) {
      const float dx = fsub(q[0], x[p]);
      if (fmul(dx, dx) > best.dist) break;
      ++tally.distances;
      visit(q, p, best);
    }
    for (std::uint32_t p = m; p > s; --p) {
      const float dx = fsub(q[0], x[p - 1]);
      if (fmul(dx, dx) > best.dist) break;
      ++tally.distances;
      visit(q, p - 1, best);
    }
  }

  /// Visits the cells ix0..ix1 of row (iy, iz), skipping the row, or a cell, whose box lies
  /// beyond the best distance.
  RVLOSS_HD void scan(const float* q, std::int32_t iz, std::int32_t iy, std::int32_t ix0,
                      std::int32_t ix1, Best& best, NnTally& tally) const {
    const double gy = gap(q[1], iy, 1), gz = gap(q[2], iz, 2);
    const double row2 = gy * gy + gz * gz;
    if (beyond(row2, best)) return;
    const std::uint64_t last = pack(ix1, iy, iz);
    std::uint64_t b = 0, e = ncells;
    if (rows) {
      const std::uint64_t r = static_cast<std::uint64_t>(iz) * static_cast<std::uint64_t>(dims[1]) +
                              static_cast<std::uint64_t>(iy);
      b = rows[r];
      e = rows[r + 1];
    }
    ++tally.lookups;
    for (std::uint64_t c = b + lower_bound(cells + b, e - b, pack(ix0, iy, iz));
         c < e && cells[c] <= last; ++c) {
      const auto ix = static_cast<std::int32_t>(cells[c] & ((std::uint64_t{1} << 21) - 1));
      const double gx = gap(q[0], ix, 0);
      if (beyond(row2 + gx * gx, best)) continue;
      ++tally.cells;
      sweep(q, c, best, tally);
    }
  }

  /// Position of the point nearest to (qx, qy, qz); ties go to the smallest original index.
  RVLOSS_HD std::uint32_t nearest(float qx, float qy, float qz) const {
    const float q[3] = {qx, qy, qz};
    const std::int32_t c[3] = {cell(qx, 0), cell(qy, 1), cell(qz, 2)};
    double g2 = 0;
    for (int a = 0; a < 3; ++a) {
      const double v = q[a], b0 = lo[a], b1 = lo[a] + static_cast<double>(dims[a]) * h;
      const double g = v < b0 ? b0 - v : (v > b1 ? v - b1 : 0.0);
      g2 += g * g;
    }
    Best best{::cuda::std::numeric_limits<float>::infinity(), kNone, kNone};
    NnTally tally;
    for (std::int32_t r = 0;; ++r) {
      const std::int32_t y0 = c[1] - r < 0 ? 0 : c[1] - r;
      const std::int32_t y1 = c[1] + r >= dims[1] ? dims[1] - 1 : c[1] + r;
      const std::int32_t z0 = c[2] - r < 0 ? 0 : c[2] - r;
      const std::int32_t z1 = c[2] + r >= dims[2] ? dims[2] - 1 : c[2] + r;
      const std::int32_t x0 = c[0] - r < 0 ? 0 : c[0] - r;
      const std::int32_t x1 = c[0] + r >= dims[0] ? dims[0] - 1 : c[0] + r;
      for (std::int32_t iz = z0; iz <= z1; ++iz)
        for (std::int32_t iy = y0; iy <= y1; ++iy) {
          const bool face = iz == c[2] - r || iz == c[2] + r || iy == c[1] - r || iy == c[1] + r;
          if (face) {
            scan(q, iz, iy, x0, x1, best, tally);
          } else {
            if (c[0] - r >= 0) scan(q, iz, iy, c[0] - r, c[0] - r, best, tally);
            if (c[0] + r < dims[0]) scan(q, iz, iy, c[0] + r, c[0] + r, best, tally);
          }
        }
      if (x0 == 0 && y0 == 0 && z0 == 0 && x1 == dims[0] - 1 && y1 == dims[1] - 1 &&
          z1 == dims[2] - 1)
        break;
      const double rh = static_cast<double>(r) * h;
      if (best.pos != kNone && static_cast<double>(best.dist) + 1e-36 < (rh * rh + g2) * (1 - 1e-5))
        break;
    }
    RVLOSS_NN_COUNT(tally);
    return best.pos;
  }
};

struct SplitRows {
  const float* p;
  const float* add;  ///< optional: the points are p + add
  float *x, *y, *z;
  RVLOSS_HD void operator()(std::uint64_t i) const {
    if (add) {
      x[i] = fadd(p[3 * i], add[3 * i]);
      y[i] = fadd(p[3 * i + 1], add[3 * i + 1]);
      z[i] = fadd(p[3 * i + 2], add[3 * i + 2]);
    } else {
      x[i] = p[3 * i];
      y[i] = p[3 * i + 1];
      z[i] = p[3 * i + 2];
    }
  }
};

/// Row (iz * dims_y + iy) of a cell key.
struct RowOfCell {
  std::uint64_t dims_y;
  RVLOSS_HD std::uint64_t operator()(std::uint64_t key) const {
    return (key >> 42) * dims_y + ((key >> 21) & ((std::uint64_t{1} << 21) - 1));
  }
};

/// Cell key of the point order[pos].
struct CellKey {
  GridView g;
  const float *x, *y, *z;
  const std::uint32_t* order;
  RVLOSS_HD std::uint64_t operator()(std::uint64_t pos) const {
    const std::uint32_t i = order[pos];
    return GridView::pack(g.cell(x[i], 0), g.cell(y[i], 1), g.cell(z[i], 2));
  }
};

/// The grid over `n` >= 1 points: rows of the row-major `p` (n x 3), or of p + add when `add`
/// is given (the same float sums as the CPU's warped tree). `cell` > 0 fixes the cell size
/// (metres; for tests), otherwise it adapts to the points.
class Grid {
 public:
  Grid(DeviceWorkspace& ws, const float* p, const float* add, std::uint64_t n, double cell = 0)
      : x_(ws, n), y_(ws, n), z_(ws, n), index_(ws, n), cells_(ws, n), start_(ws, n + 1) {
    auto pol = policy(ws);
    const thrust::counting_iterator<std::uint64_t> first(0), last(n);
    Buffer<float> ux(ws, n), uy(ws, n), uz(ws, n);
    thrust::for_each(pol, first, last, SplitRows{p, add, ux.get(), uy.get(), uz.get()});
    const Box box = bounding_box(ws, ux.get(), uy.get(), uz.get(), n);

    GridView& g = view_;
    double ext[3], emax = 0;
    for (int a = 0; a < 3; ++a) {
      g.lo[a] = box.lo[a];
      ext[a] = static_cast<double>(box.hi[a]) - static_cast<double>(box.lo[a]);
      emax = std::max(emax, ext[a]);
    }
    // Each axis has fewer than 2^21 cells, so that a cell key packs into 64 bits.
    const double h_min = emax / double((1 << 21) - 2);
    double h = 1.0;
    if (cell > 0) {
      h = cell;
    } else if (emax > 0) {
      double vol = 1;
      for (int a = 0; a < 3; ++a) vol *= std::max(ext[a], 1e-3 * emax);
      h = std::cbrt(vol / static_cast<double>(n));
    }
    Buffer<std::uint64_t> keys(ws, n);
    // Points by ascending x (ties by index); the stable sorts by cell keep that order in a cell.
    Buffer<std::uint32_t> by_x(ws, n);
    {
      Buffer<float> xs(ws, n);
      thrust::copy_n(pol, ux.get(), n, xs.get());
      thrust::sequence(pol, by_x.get(), by_x.get() + n);
      thrust::stable_sort_by_key(pol, xs.get(), xs.get() + n, by_x.get());
    }
    std::uint64_t ncells = 0;
    // Points on surfaces fill few cells of a volume-sized grid: resize the cells (occupancy
    // goes as h^2 on a surface) until the non-empty ones hold about 8 points. With the sweep,
    // smaller cells cost row lookups, larger ones distances (rvloss_cuda_nn_counters on
    // av2-demo, per search: about 3 points 10.5 distances and 25.0 row lookups, 8: 18.6 and
    // 5.7, 16: 24.0 and 4.2).
    for (int round = 0;; ++round) {
      g.h = h = std::max(h, h_min);
      for (int a = 0; a < 3; ++a) {
        const double cells = emax > 0 ? std::floor(ext[a] / h) + 1 : 1;
        g.dims[a] = static_cast<std::int32_t>(std::min(cells, double((1 << 21) - 1)));
      }
      thrust::transform(pol, first, last, keys.get(),
                        CellKey{g, ux.get(), uy.get(), uz.get(), by_x.get()});
      thrust::copy_n(pol, by_x.get(), n, index_.get());
      thrust::stable_sort_by_key(pol, keys.get(), keys.get() + n, index_.get());
      const auto ends = thrust::reduce_by_key(pol, keys.get(), keys.get() + n,
                                              thrust::constant_iterator<std::uint32_t>(1),
                                              cells_.get(), start_.get());
      ncells = static_cast<std::uint64_t>(ends.first - cells_.get());
      const double occupancy = static_cast<double>(n) / static_cast<double>(ncells);
      if (cell > 0 || round == 3 || (occupancy >= 5.5 && occupancy <= 12) ||
          (occupancy > 12 && h <= h_min))
        break;
      h *= std::sqrt(8.0 / occupancy);
    }
    double reach = emax + h;
    for (int a = 0; a < 3; ++a) reach = std::max(reach, std::abs(g.lo[a]) + emax + h);
    g.slack = 1e-9 * reach;
    thrust::fill_n(pol, start_.get() + ncells, 1, 0u);
    thrust::exclusive_scan(pol, start_.get(), start_.get() + ncells + 1, start_.get());
    thrust::gather(pol, index_.get(), index_.get() + n, ux.get(), x_.get());
    thrust::gather(pol, index_.get(), index_.get() + n, uy.get(), y_.get());
    thrust::gather(pol, index_.get(), index_.get() + n, uz.get(), z_.get());
    g.x = x_.get();
    g.y = y_.get();
    g.z = z_.get();
    g.index = index_.get();
    g.cells = cells_.get();
    g.start = start_.get();
    g.ncells = ncells;
    g.rows = nullptr;
    const std::uint64_t nrows =
        static_cast<std::uint64_t>(g.dims[1]) * static_cast<std::uint64_t>(g.dims[2]);
    if (nrows <= 4 * n + 1024) {
      rows_ = Buffer<std::uint32_t>(ws, nrows + 1);
      thrust::transform(pol, cells_.get(), cells_.get() + ncells, keys.get(),
                        RowOfCell{static_cast<std::uint64_t>(g.dims[1])});
      thrust::lower_bound(pol, keys.get(), keys.get() + ncells,
                          thrust::counting_iterator<std::uint64_t>(0),
                          thrust::counting_iterator<std::uint64_t>(nrows + 1), rows_.get());
      g.rows = rows_.get();
    }
  }

  const GridView& view() const { return view_; }

 private:
  Buffer<float> x_, y_, z_;
  Buffer<std::uint32_t> index_;
  Buffer<std::uint64_t> cells_;
  Buffer<std::uint32_t> start_;
  Buffer<std::uint32_t> rows_;
  GridView view_{};
};

}  // namespace detail
}  // namespace cuda
}  // namespace rvloss
