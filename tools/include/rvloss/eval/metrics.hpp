#pragma once
/// \file eval/metrics.hpp
/// rvloss::metrics: the Argoverse 2 scene flow metrics, three-way EPE and the dynamic
/// bucket-normalized EPE per class, with the definitions of the official evaluator
/// (`bucketed-scene-flow-eval` 2.0.25, the AV2 challenge) by default and OpenSceneFlow's where
/// they differ (Options::opensceneflow()). docs/metrics.md lists every choice.
///
/// Units: points in metres, flows in metres per frame. EPE values are metres; the dynamic
/// bucket-normalized values are ratios (EPE divided by the mean ground-truth speed).
/// Undefined values (no point in a split) are NaN.

#include <Eigen/Core>
#include <algorithm>
#include <array>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <limits>
#include <string>
#include <type_traits>
#include <vector>

#include "rvloss/errors.hpp"
#include "rvloss/points/traits.hpp"

namespace rvloss {
namespace metrics {

/// Evaluation class buckets of the AV2 challenge; `none` = ignored (road signs, animals).
enum class Bucket { car, other_vehicles, pedestrian, wheeled_vru, background, none };

/// Number of real buckets (car .. background).
constexpr int kBuckets = 5;

/// Challenge name of a bucket: "CAR", "OTHER_VEHICLES", "PEDESTRIAN", "WHEELED_VRU",
/// "BACKGROUND" ("NONE" for ignored classes).
inline const char* bucket_name(Bucket b) {
  switch (b) {
    case Bucket::car:
      return "CAR";
    case Bucket::other_vehicles:
      return "OTHER_VEHICLES";
    case Bucket::pedestrian:
      return "PEDESTRIAN";
    case Bucket::wheeled_vru:
      return "WHEELED_VRU";
    case Bucket::background:
      return "BACKGROUND";
    case Bucket::none:
      break;
  }
  return "NONE";
}

/// Largest AV2 category index (WHEELED_RIDER); -1 is background.
constexpr int kMaxCategory = 29;

/// Bucket of an AV2 category index (-1 = background, 0..29 as in av2-demo/README.md), as in the
/// official `BUCKETED_METACATAGORIES`: categories in none of the lists give Bucket::none.
/// Throws rvloss::invalid_argument ("classes") outside [-1, 29].
inline Bucket bucket_of(int category) {
  detail::require(category >= -1 && category <= kMaxCategory, "classes", "category index ",
                  category, " is outside [-1, ", kMaxCategory, "]");
  switch (category) {
    case -1:
      return Bucket::background;
    case 18:  // REGULAR_VEHICLE
      return Bucket::car;
    case 1:   // ARTICULATED_BUS
    case 5:   // BOX_TRUCK
    case 6:   // BUS
    case 10:  // LARGE_VEHICLE
    case 17:  // RAILED_VEHICLE
    case 19:  // SCHOOL_BUS
    case 24:  // TRUCK
    case 25:  // TRUCK_CAB
    case 26:  // VEHICULAR_TRAILER
      return Bucket::other_vehicles;
    case 15:  // OFFICIAL_SIGNALER
    case 16:  // PEDESTRIAN
    case 22:  // STROLLER
    case 27:  // WHEELCHAIR
      return Bucket::pedestrian;
    case 2:   // BICYCLE
    case 3:   // BICYCLIST
    case 13:  // MOTORCYCLE
    case 14:  // MOTORCYCLIST
    case 28:  // WHEELED_DEVICE
    case 29:  // WHEELED_RIDER
      return Bucket::wheeled_vru;
    default:
      return Bucket::none;
  }
}

/// Norm of the (x, y) position used for the evaluation radius.
enum class RadiusNorm {
  linf,  ///< max(|x|, |y|): the official evaluator
  l2     ///< sqrt(x^2 + y^2): OpenSceneFlow's bucketed evaluation
};

/// Which points count as foreground in the three-way EPE.
enum class Foreground {
  buckets,      ///< the four object buckets (official `THREEWAY_EPE_METACATAGORIES`)
  all_labelled  ///< every category 0..29 (av2-api v1, OpenSceneFlow)
};

/// How the three-way EPE combines frames.
enum class FrameAverage {
  pooled,    ///< mean over all points of all frames (count-weighted, official and av2-api)
  per_frame  ///< mean of per-frame values, an empty split counting 0 (OpenSceneFlow)
};

/// What to do with a point whose position, prediction or ground truth is not finite.
enum class NonFinite {
  reject,  ///< throw rvloss::invalid_argument naming the input (the official evaluator fails)
  skip     ///< leave the point out (OpenSceneFlow)
};

/// Evaluation settings; the defaults are the official evaluator's.
struct Options {
  /// Bucketed EPE: only points with radius_norm(x, y) < radius (<= with radius_inclusive) count
  /// (m; infinity = all).
  double radius = 35.0;
  /// Three-way EPE: the same for the three-way splits (m; infinity = all).
  double three_way_radius = 35.0;
  RadiusNorm radius_norm = RadiusNorm::linf;
  bool radius_inclusive = false;
  /// Three-way EPE: ground-truth speed >= this is dynamic (m per frame).
  double dynamic_threshold = 0.05;
  /// Bucketed EPE: speed bucket edges `linspace(0, bucket_max_speed, num_buckets)` plus
  /// infinity, i.e. `num_buckets` buckets [e_j, e_j+1); bucket 0 is static (m per frame).
  double bucket_max_speed = 2.0;
  int num_buckets = 51;
  /// Categories in no bucket (signs, animals): ignored (false, official) or BACKGROUND.
  bool unlisted_as_background = false;
  /// false: every background point goes to the static bucket whatever its speed (OpenSceneFlow).
  bool background_speed_buckets = true;
  Foreground three_way_foreground = Foreground::buckets;
  FrameAverage three_way_average = FrameAverage::pooled;
  NonFinite non_finite = NonFinite::reject;

  /// The official evaluator (`bucketed-scene-flow-eval`, AV2 2024/2026 challenge).
  static Options official() { return {}; }

  /// OpenSceneFlow (`src/utils/eval_metric.py`): bucketed radius L2 <= 35 m, background not
  /// speed-bucketed, three-way over all labelled categories without radius, averaged per frame,
  /// non-finite points skipped.
  static Options opensceneflow() {
    Options o;
    o.radius_norm = RadiusNorm::l2;
    o.radius_inclusive = true;
    o.three_way_radius = std::numeric_limits<double>::infinity();
    o.background_speed_buckets = false;
    o.three_way_foreground = Foreground::all_labelled;
    o.three_way_average = FrameAverage::per_frame;
    o.non_finite = NonFinite::skip;
    return o;
  }
};

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

/// Three-way EPE (m).
struct ThreeWay {
  double foreground_dynamic = kNaN;
  double foreground_static = kNaN;
  double background_static = kNaN;
  double mean = kNaN;  ///< (FD + FS + BS) / 3; NaN when any of them is NaN (as av2-api)
};

/// Bucketed result of one class.
struct ClassResult {
  double static_epe = kNaN;  ///< mean EPE of the static bucket (m)
  double dynamic = kNaN;     ///< NaN-aware mean over dynamic buckets of EPE / mean speed
};

/// Dynamic bucket-normalized EPE per class.
struct Bucketed {
  std::array<ClassResult, kBuckets> classes;  ///< indexed by Bucket
  double mean_dynamic = kNaN;                 ///< NaN-aware mean of the class `dynamic` values
  double mean_static = kNaN;                  ///< NaN-aware mean of the class `static_epe` values
  const ClassResult& operator[](Bucket b) const { return classes[static_cast<std::size_t>(b)]; }
};

/// Everything an Accumulator reports.
struct Report {
  ThreeWay three_way;
  Bucketed bucketed;
};

namespace detail {

inline double nan_mean(const double* v, std::size_t n) {
  double sum = 0;
  std::size_t count = 0;
  for (std::size_t i = 0; i < n; ++i) {
    if (!std::isnan(v[i])) {
      sum += v[i];
      ++count;
    }
  }
  return count ? sum / static_cast<double>(count) : kNaN;
}

inline void check_options(const Options& o) {
  using rvloss::detail::require;
  require(!std::isnan(o.radius) && o.radius >= 0, "radius", "must be >= 0, got ", o.radius);
  require(!std::isnan(o.three_way_radius) && o.three_way_radius >= 0, "three_way_radius",
          "must be >= 0, got ", o.three_way_radius);
  require(std::isfinite(o.dynamic_threshold) && o.dynamic_threshold > 0, "dynamic_threshold",
          "must be finite and > 0, got ", o.dynamic_threshold);
  require(std::isfinite(o.bucket_max_speed) && o.bucket_max_speed > 0, "bucket_max_speed",
          "must be finite and > 0, got ", o.bucket_max_speed);
  require(o.num_buckets >= 2 && o.num_buckets <= 100000, "num_buckets",
          "must be in [2, 100000], got ", o.num_buckets);
}

}  // namespace detail

/// Sums of many frames: per (class bucket, speed bucket) the point count, EPE sum and speed sum,
/// and the three-way splits. add() frames in any grouping and merge() accumulators; the report
/// is the same as for one pooled frame (up to rounding). Not thread-safe: use one per thread
/// and merge() them in a fixed order for thread-count-independent results.
class Accumulator {
 public:
  /// One (class, speed bucket) cell.
  struct Cell {
    std::int64_t count = 0;
    double epe_sum = 0;    ///< m
    double speed_sum = 0;  ///< m per frame
  };

  /// Throws rvloss::invalid_argument naming the bad option.
  explicit Accumulator(const Options& opt = {}) : opt_(opt) {
    detail::check_options(opt_);
    const auto n = static_cast<std::size_t>(opt_.num_buckets);
    edges_.resize(n + 1);
    const double step = opt_.bucket_max_speed / static_cast<double>(n - 1);
    for (std::size_t j = 0; j + 1 < n; ++j) edges_[j] = static_cast<double>(j) * step;
    edges_[n - 1] = opt_.bucket_max_speed;
    edges_[n] = std::numeric_limits<double>::infinity();
    cells_.assign(static_cast<std::size_t>(kBuckets) * n, Cell{});
  }

  const Options& options() const { return opt_; }

  /// Lower edges of the speed buckets (#num_buckets + 1 values, the last is infinity).
  const std::vector<double>& edges() const { return edges_; }

  /// Adds one frame: `points` (#points by 3, m), predicted flow `flow` and ground truth `gt`
  /// (#points by 3, m per frame), AV2 category index per point `classes` (#points, -1 =
  /// background). Throws rvloss::invalid_argument naming the argument on mismatched rows, a
  /// category outside
  /// [-1, 29], or (NonFinite::reject) a non-finite value; nothing is added then.
  template <class CloudP, class CloudF, class CloudG>
  void add(const CloudP& points, const CloudF& flow, const CloudG& gt,
           const Eigen::Ref<const Eigen::VectorXi>& classes) {
    add(points, flow, gt, classes, Eigen::VectorXi());
  }

  /// As add() above, counting only points with `valid[i] != 0` (#points; empty = all points).
  template <class CloudP, class CloudF, class CloudG>
  void add(const CloudP& points, const CloudF& flow, const CloudG& gt,
           const Eigen::Ref<const Eigen::VectorXi>& classes,
           const Eigen::Ref<const Eigen::VectorXi>& valid) {
    using rvloss::detail::require;
    using S = traits::scalar_t<CloudF>;
    static_assert(std::is_same<S, traits::scalar_t<CloudG>>::value,
                  "rvloss::metrics: flow and gt must have the same scalar type");
    const Eigen::Index n = traits::size(points);
    require(traits::dims(points) == 3, "points", "expected 3 columns, got ", traits::dims(points));
    require(traits::dims(flow) == 3, "flow", "expected 3 columns, got ", traits::dims(flow));
    require(traits::dims(gt) == 3, "gt", "expected 3 columns, got ", traits::dims(gt));
    require(traits::size(flow) == n, "flow", "has ", traits::size(flow), " rows but points has ",
            n);
    require(traits::size(gt) == n, "gt", "has ", traits::size(gt), " rows but points has ", n);
    require(classes.size() == n, "classes", "has ", classes.size(), " entries but points has ", n);
    require(valid.size() == 0 || valid.size() == n, "valid", "has ", valid.size(),
            " entries but points has ", n);
    for (Eigen::Index i = 0; i < n; ++i) bucket_of(classes[i]);

    struct Point {
      Bucket bucket;
      bool foreground, background;
      double epe, speed, radius;
    };
    std::vector<Point> pts;
    pts.reserve(static_cast<std::size_t>(n));
    for (Eigen::Index i = 0; i < n; ++i) {
      if (valid.size() != 0 && valid[i] == 0) continue;
      const auto p = traits::point(points, i);
      const Eigen::Matrix<S, 3, 1> f = traits::point(flow, i);
      const Eigen::Matrix<S, 3, 1> g = traits::point(gt, i);
      const bool finite = p.allFinite() && f.allFinite() && g.allFinite();
      if (!finite) {
        if (opt_.non_finite == NonFinite::skip) continue;
        require(p.allFinite(), "points", "non-finite value in row ", i);
        require(f.allFinite(), "flow", "non-finite value in row ", i);
        require(g.allFinite(), "gt", "non-finite value in row ", i);
      }
      const Eigen::Matrix<S, 3, 1> d = g - f;
      const S epe = std::sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2]);
      const S speed = std::sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
      const double x = std::abs(static_cast<double>(p[0])), y = std::abs(static_cast<double>(p[1]));
      const double r = opt_.radius_norm == RadiusNorm::linf ? std::max(x, y) : std::hypot(x, y);
      Bucket b = bucket_of(classes[i]);
      const bool listed = b != Bucket::none;
      if (b == Bucket::none && opt_.unlisted_as_background) b = Bucket::background;
      Point q;
      q.bucket = b;
      q.foreground = opt_.three_way_foreground == Foreground::all_labelled
                         ? classes[i] >= 0
                         : listed && b != Bucket::background;
      q.background = !q.foreground && b == Bucket::background;
      q.epe = static_cast<double>(epe);
      q.speed = static_cast<double>(speed);
      q.radius = r;
      pts.push_back(q);
    }

    std::array<Cell, 3> frame{};  // FD, FS, BS of this frame
    for (const Point& q : pts) {
      if (q.bucket != Bucket::none && inside(q.radius, opt_.radius)) {
        const std::size_t j = q.bucket == Bucket::background && !opt_.background_speed_buckets
                                  ? 0
                                  : speed_bucket(q.speed);
        Cell& c = cell_ref(q.bucket, j);
        ++c.count;
        c.epe_sum += q.epe;
        c.speed_sum += q.speed;
      }
      if (inside(q.radius, opt_.three_way_radius)) {
        const bool dynamic = q.speed >= opt_.dynamic_threshold;
        int split = -1;
        if (q.foreground) split = dynamic ? 0 : 1;
        if (q.background && !dynamic) split = 2;
        if (split >= 0) {
          Cell& c = frame[static_cast<std::size_t>(split)];
          ++c.count;
          c.epe_sum += q.epe;
          c.speed_sum += q.speed;
        }
      }
    }
    for (std::size_t s = 0; s < 3; ++s) {
      three_way_[s].count += frame[s].count;
      three_way_[s].epe_sum += frame[s].epe_sum;
      three_way_[s].speed_sum += frame[s].speed_sum;
      frame_mean_sum_[s] +=
          frame[s].count ? frame[s].epe_sum / static_cast<double>(frame[s].count) : 0.0;
    }
    ++frames_;
  }

  /// Adds the sums of `other` (same options). Throws rvloss::invalid_argument ("other") when the
  /// speed buckets differ.
  void merge(const Accumulator& other) {
    rvloss::detail::require(other.edges_ == edges_, "other", "has different speed buckets");
    for (std::size_t i = 0; i < cells_.size(); ++i) {
      cells_[i].count += other.cells_[i].count;
      cells_[i].epe_sum += other.cells_[i].epe_sum;
      cells_[i].speed_sum += other.cells_[i].speed_sum;
    }
    for (std::size_t s = 0; s < 3; ++s) {
      three_way_[s].count += other.three_way_[s].count;
      three_way_[s].epe_sum += other.three_way_[s].epe_sum;
      three_way_[s].speed_sum += other.three_way_[s].speed_sum;
      frame_mean_sum_[s] += other.frame_mean_sum_[s];
    }
    frames_ += other.frames_;
  }

  /// Number of frames added.
  std::int64_t frames() const { return frames_; }

  /// The sums of class `b` (not Bucket::none) in speed bucket `j` (0 = static).
  const Cell& cell(Bucket b, std::size_t j) const {
    return cells_[static_cast<std::size_t>(b) * (edges_.size() - 1) + j];
  }

  /// The sums of the three-way split `s`: 0 foreground dynamic, 1 foreground static,
  /// 2 background static.
  const Cell& three_way_cell(std::size_t s) const { return three_way_[s]; }

  /// The metrics of everything added so far (all NaN before the first point).
  Report report() const {
    Report r;
    const auto n = static_cast<std::size_t>(opt_.num_buckets);
    std::array<double, kBuckets> statics{}, dynamics{};
    std::vector<double> normalized(n - 1);
    for (int b = 0; b < kBuckets; ++b) {
      const auto bucket = static_cast<Bucket>(b);
      const Cell& s = cell(bucket, 0);
      ClassResult& out = r.bucketed.classes[static_cast<std::size_t>(b)];
      out.static_epe = s.count ? s.epe_sum / static_cast<double>(s.count) : kNaN;
      for (std::size_t j = 1; j < n; ++j) {
        const Cell& c = cell(bucket, j);
        normalized[j - 1] = c.count ? c.epe_sum / c.speed_sum : kNaN;
      }
      out.dynamic = detail::nan_mean(normalized.data(), normalized.size());
      statics[static_cast<std::size_t>(b)] = out.static_epe;
      dynamics[static_cast<std::size_t>(b)] = out.dynamic;
    }
    r.bucketed.mean_dynamic = detail::nan_mean(dynamics.data(), dynamics.size());
    r.bucketed.mean_static = detail::nan_mean(statics.data(), statics.size());

    std::array<double, 3> tw{};
    for (std::size_t s = 0; s < 3; ++s) {
      if (opt_.three_way_average == FrameAverage::pooled) {
        const Cell& c = three_way_[s];
        tw[s] = c.count ? c.epe_sum / static_cast<double>(c.count) : kNaN;
      } else {
        tw[s] = frames_ ? frame_mean_sum_[s] / static_cast<double>(frames_) : kNaN;
      }
    }
    r.three_way.foreground_dynamic = tw[0];
    r.three_way.foreground_static = tw[1];
    r.three_way.background_static = tw[2];
    r.three_way.mean = (tw[0] + tw[1] + tw[2]) / 3.0;
    return r;
  }

 private:
  bool inside(double r, double limit) const {
    return opt_.radius_inclusive ? r <= limit : r < limit;
  }

  /// Index j with edges[j] <= speed < edges[j + 1] (speed >= 0, finite).
  std::size_t speed_bucket(double speed) const {
    const std::size_t last = edges_.size() - 2;
    if (speed >= edges_[last]) return last;
    const double step = edges_[1];
    auto j = static_cast<std::size_t>(std::max(0.0, std::floor(speed / step)));
    if (j > last) j = last;
    while (j > 0 && speed < edges_[j]) --j;
    while (j < last && speed >= edges_[j + 1]) ++j;
    return j;
  }

  Cell& cell_ref(Bucket b, std::size_t j) {
    return cells_[static_cast<std::size_t>(b) * (edges_.size() - 1) + j];
  }

  Options opt_;
  std::vector<double> edges_;
  std::vector<Cell> cells_;
  std::array<Cell, 3> three_way_{};
  std::array<double, 3> frame_mean_sum_{};
  std::int64_t frames_ = 0;
};

/// The metrics of one frame (see Accumulator::add for the arguments).
template <class CloudP, class CloudF, class CloudG>
Report evaluate(const CloudP& points, const CloudF& flow, const CloudG& gt,
                const Eigen::Ref<const Eigen::VectorXi>& classes, const Options& opt = {}) {
  Accumulator acc(opt);
  acc.add(points, flow, gt, classes);
  return acc.report();
}

/// `v` as a JSON number with 17 significant digits, or `null` when not finite.
inline std::string json_number(double v) {
  if (!std::isfinite(v)) return "null";
  char buf[40];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

/// The report as a JSON object, keys exact:
/// `{"three_way": {"foreground_dynamic", "foreground_static", "background_static", "mean"},
///   "bucketed": {"CAR"|"OTHER_VEHICLES"|"PEDESTRIAN"|"WHEELED_VRU"|"BACKGROUND":
///   {"static", "dynamic"}, "mean_dynamic"}}`; NaN is written as null. `indent` spaces
/// prefix every line after the first.
inline std::string to_json(const Report& r, int indent = 0) {
  const std::string pad(static_cast<std::size_t>(std::max(indent, 0)), ' ');
  std::string s = "{\n" + pad + "  \"three_way\": {";
  s += "\"foreground_dynamic\": " + json_number(r.three_way.foreground_dynamic);
  s += ", \"foreground_static\": " + json_number(r.three_way.foreground_static);
  s += ", \"background_static\": " + json_number(r.three_way.background_static);
  s += ", \"mean\": " + json_number(r.three_way.mean) + "},\n";
  s += pad + "  \"bucketed\": {\n";
  for (int b = 0; b < kBuckets; ++b) {
    const ClassResult& c = r.bucketed.classes[static_cast<std::size_t>(b)];
    s += pad + "    \"" + bucket_name(static_cast<Bucket>(b)) +
         "\": {\"static\": " + json_number(c.static_epe) +
         ", \"dynamic\": " + json_number(c.dynamic) + "},\n";
  }
  s += pad + "    \"mean_dynamic\": " + json_number(r.bucketed.mean_dynamic) + "\n";
  s += pad + "  }\n" + pad + "}";
  return s;
}

}  // namespace metrics
}  // namespace rvloss
