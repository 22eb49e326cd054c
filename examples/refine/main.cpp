// rvloss-refine: offline refinement of predicted scene flow with the runoff vote
// (rvloss::refine), with the AV2 metrics of the input and refined flows when ground truth is given.
//
// One frame pair from files:
//   rvloss-refine --source P0.npy --target P1.npy --flow F0.npy --out DIR
//                 [--labels C0.npy] [--ground0 G0.npy --ground1 G1.npy]
//                 [--gt FLOW.npy --classes CLASS.npy]
// Frame pairs laid out like shared/data/av2-demo (pc0, pc1, estimate0 or --flow-name, optional
// ground0, ground1, flow0, class0, labels0 .npy):
//   rvloss-refine --dir DIR [--dir DIR ...] | --list FILE (one directory per line) --out DIR
// Options: `rvloss-refine --help` lists them with their defaults (examples/refine/args.hpp).
// Outputs: OUT/rigid.npy and OUT/free.npy (float32, #P0 by 3, ground rows 0) for one frame,
// OUT/NNNN/rigid.npy and OUT/NNNN/free.npy for frame NNNN of a list. Ground masks hold 0 (not
// ground) or 1 (ground); other values are errors. Outputs go to new temporary files first and
// are renamed into place only when every frame succeeded (files they replace are moved aside
// and put back if a rename fails); the report on stdout is printed after that. On any error
// nothing is written or left behind (folders created for the outputs are removed again) and
// the exit status is 1 with a one-line reason on stderr; a bad command line exits 2 with one
// line, --help prints the usage.

#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdarg>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <exception>
#include <filesystem>
#include <fstream>
#include <rvloss/eval/metrics.hpp>
#include <rvloss/io/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <rvloss/viz/bev.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include "../common/clustering.hpp"
#include "args.hpp"

namespace {

namespace fs = std::filesystem;
namespace npy = rvloss::npy;
namespace metrics = rvloss::metrics;
using Cloud = Eigen::Matrix<float, Eigen::Dynamic, 3>;
using refine_cli::Args;
using refine_cli::FramePaths;

/// A (N, 3) float32 or float64 array, as float.
Cloud load_cloud(const std::string& path, const char* what) {
  const npy::Array a = npy::load(path);
  if (a.dtype != npy::DType::f32 && a.dtype != npy::DType::f64)
    throw npy::error("rvloss::npy: " + path + ": " + what + " must be float32 or float64, got " +
                     npy::dtype_name(a.dtype));
  if (a.shape.size() != 2 || a.shape[1] != 3)
    throw npy::error("rvloss::npy: " + path + ": " + what + " must have shape (N, 3)");
  const auto m = npy::load_matrix<float>(path, 3);
  return m;
}

/// A (N,) or (N, 1) integer array; masks may also be uint8 or bool.
Eigen::VectorXi load_index(const std::string& path, const char* what, bool mask) {
  const npy::Array a = npy::load(path);
  const bool ok = a.dtype == npy::DType::i32 ||
                  (mask && (a.dtype == npy::DType::u8 || a.dtype == npy::DType::b1));
  if (!ok)
    throw npy::error("rvloss::npy: " + path + ": " + what + " must be " +
                     (mask ? "bool, uint8 or int32" : "int32") + ", got " +
                     npy::dtype_name(a.dtype));
  return npy::load_labels(path);
}

/// The rows to keep (1) of a ground mask (1 = ground, 0 = not); other values are errors.
Eigen::VectorXi load_keep(const std::string& path) {
  const Eigen::VectorXi g = load_index(path, "ground mask", true);
  for (Eigen::Index i = 0; i < g.size(); ++i)
    if (g[i] != 0 && g[i] != 1)
      throw rvloss::invalid_argument(path, "ground mask value " + std::to_string(g[i]) +
                                               " in row " + std::to_string(i) +
                                               " (expected 0 or 1)");
  return 1 - g.array();
}

/// Number of distinct labels >= 0.
std::size_t count_clusters(const Eigen::VectorXi& labels) {
  std::vector<int> v;
  for (Eigen::Index i = 0; i < labels.size(); ++i)
    if (labels[i] >= 0) v.push_back(labels[i]);
  std::sort(v.begin(), v.end());
  return static_cast<std::size_t>(std::unique(v.begin(), v.end()) - v.begin());
}

void require_rows(Eigen::Index got, Eigen::Index want, const std::string& path, const char* of) {
  if (got != want) {
    throw rvloss::invalid_argument(
        path, "has " + std::to_string(got) + " rows but " + of + " has " + std::to_string(want));
  }
}

using examples::select_rows;

Cloud scatter(const Cloud& m, const Eigen::VectorXi& keep) {
  Cloud out = Cloud::Zero(keep.size(), 3);
  for (Eigen::Index i = 0, r = 0; i < keep.size(); ++i)
    if (keep[i]) out.row(i) = m.row(r++);
  return out;
}

double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Stage {
  double load = 0, cluster = 0, metrics = 0, write = 0;
  rvloss::Timings refine;
};

/// Rigid flow of each cluster's stage-1 winner (no stage-2 vote) and its free-form flow.
void single_stage(const Cloud& P0, const Cloud& P1, const Cloud& F0, const Eigen::VectorXi& c0,
                  const rvloss::Options& opt, Cloud& rigid, Cloud& free) {
  const auto [plan, cand] = rvloss::grf(P0, P1, F0, c0, opt);
  rigid.setZero(P0.rows(), 3);
  for (std::size_t c = 0; c < plan.clusters.size(); ++c) {
    const Eigen::Vector3f t = cand.flow(plan, c, 0).cast<float>();
    for (std::uint32_t k = plan.clusters.offsets[c]; k < plan.clusters.offsets[c + 1]; ++k)
      rigid.row(plan.clusters.order[k]) = t.transpose();
  }
  const rvloss::KdTree<float> tree(P1);
  free.resize(P0.rows(), 3);
  for (Eigen::Index i = 0; i < P0.rows(); ++i) {
    const Eigen::Vector3f q = (P0.row(i) + rigid.row(i)).transpose();
    free.row(i) = P1.row(static_cast<Eigen::Index>(tree.nearest(q))) - P0.row(i);
  }
}

void progress(std::size_t done, std::size_t total, bool quiet) {
  if (quiet) return;
  const int width = 30;
  const int filled = static_cast<int>(static_cast<double>(width) * static_cast<double>(done) /
                                      static_cast<double>(total));
  std::fprintf(stderr, "\r[%s%s] %zu/%zu frames",
               std::string(static_cast<std::size_t>(filled), '#').c_str(),
               std::string(static_cast<std::size_t>(width - filled), ' ').c_str(), done, total);
  if (done == total) std::fprintf(stderr, "\n");
  std::fflush(stderr);
}

/// A new empty file named `pattern` with its trailing XXXXXX replaced (mkstemp: never an
/// existing file); returns its name.
std::string new_file(const std::string& pattern) {
  std::string name = pattern;
  const int fd = mkstemp(name.data());
  if (fd < 0) throw std::runtime_error("cannot create " + pattern + ": " + std::strerror(errno));
  close(fd);
  return name;
}

/// Files written to new temporary names, renamed into place together by commit(), removed
/// otherwise.
class Staging {
 public:
  /// A new temporary file beside `final_path` (no existing file is touched).
  std::string temp_for(const std::string& final_path) {
    const std::string key = fs::absolute(final_path).lexically_normal().string();
    for (const Entry& e : files_)
      if (e.key == key) throw std::runtime_error(final_path + " would be written twice");
    files_.push_back({new_file(final_path + ".tmp-rvloss-refine-XXXXXX"), final_path, key});
    return files_.back().temp;
  }
  /// Renames every file into place, all or nothing: files to be replaced are first moved aside
  /// and are put back if any rename fails.
  void commit() {
    std::vector<std::pair<std::string, std::string>> aside;  // (final, its backup)
    std::vector<std::string> placed, spare;
    std::error_code ec;
    try {
      for (const Entry& e : files_) {
        const fs::file_status st = fs::symlink_status(e.final, ec);
        if (!fs::exists(st)) continue;
        if (fs::is_directory(st)) throw std::runtime_error(e.final + " is a directory");
        spare.push_back(new_file(e.final + ".old-rvloss-refine-XXXXXX"));
        fs::rename(e.final, spare.back());
        aside.emplace_back(e.final, spare.back());
        spare.pop_back();
      }
      for (const Entry& e : files_) {
        fs::rename(e.temp, e.final);
        placed.push_back(e.final);
      }
    } catch (...) {
      for (const std::string& f : placed) fs::remove(f, ec);
      for (const auto& [fin, backup] : aside) fs::rename(backup, fin, ec);
      for (const std::string& f : spare) fs::remove(f, ec);
      throw;
    }
    for (const auto& entry : aside) fs::remove(entry.second, ec);
    files_.clear();
  }
  ~Staging() {
    std::error_code ec;
    for (const Entry& e : files_) fs::remove(e.temp, ec);
  }

 private:
  struct Entry {
    std::string temp, final, key;
  };
  std::vector<Entry> files_;
};

/// Creates folder `dir` and its missing parents, recording each one it creates in `created`.
void make_dirs(const std::string& dir, std::vector<std::string>& created) {
  std::vector<fs::path> missing;
  fs::path start = fs::path(dir).lexically_normal();
  if (!start.has_filename() && start.has_relative_path()) start = start.parent_path();  // "a/b/"
  for (fs::path p = start; !p.empty() && !refine_cli::exists(p.string()); p = p.parent_path()) {
    missing.push_back(p);
    if (p == p.parent_path()) break;
  }
  for (auto it = missing.rbegin(); it != missing.rend(); ++it) {
    if (!fs::create_directory(*it))
      throw std::runtime_error("cannot create folder " + it->string() + ": it appeared meanwhile");
    created.push_back(it->string());
  }
}

/// printf() onto `out`.
__attribute__((format(printf, 2, 3))) void appendf(std::ostringstream& out, const char* fmt, ...) {
  va_list args;
  va_start(args, fmt);
  char buf[1024];
  const int n = std::vsnprintf(buf, sizeof buf, fmt, args);
  va_end(args);
  if (n > 0)
    out.write(buf, std::min<std::streamsize>(n, static_cast<std::streamsize>(sizeof buf) - 1));
}

}  // namespace

int main(int argc, char** argv) {
  constexpr const char* tool = "rvloss-refine";
  Args args;
  try {
    args = refine_cli::parse(cli::arguments(argc, argv));
    if (args.help) {
      std::fputs(refine_cli::usage_text().c_str(), stdout);
      return 0;
    }
    refine_cli::resolve_frames(args);
  } catch (const cli::usage_error& e) {
    return cli::usage_failure(tool, e);
  } catch (const std::exception& e) {
    return cli::failure(tool, e);
  }
  std::vector<std::string> created_dirs;
  std::ostringstream report;  // stdout, printed once the outputs are in place
  try {
    const metrics::Options mopt = args.metrics_preset == "opensceneflow"
                                      ? metrics::Options::opensceneflow()
                                      : metrics::Options::official();
    Staging staging;
    metrics::Accumulator acc_input(mopt), acc_rigid(mopt), acc_free(mopt);
    bool have_gt = false;
    Stage total;
    const std::size_t n = args.frames.size();
    const bool many = n > 1;
    make_dirs(args.out, created_dirs);
    progress(0, n, args.quiet || !many);
    rvloss::Workspace<Cloud::Scalar> ws;  // the tree and buffers serve frame after frame
    for (std::size_t fi = 0; fi < n; ++fi) {
      const FramePaths& fp = args.frames[fi];
      try {
        Stage st;
        auto t0 = std::chrono::steady_clock::now();
        const Cloud P0 = load_cloud(fp.source, "source");
        const Cloud P1 = load_cloud(fp.target, "target");
        const Cloud F0 = load_cloud(fp.flow, "flow");
        require_rows(F0.rows(), P0.rows(), fp.flow, "source");
        Eigen::VectorXi keep0 = Eigen::VectorXi::Ones(P0.rows());
        Eigen::VectorXi keep1 = Eigen::VectorXi::Ones(P1.rows());
        if (!fp.ground0.empty() && !args.keep_ground) {
          keep0 = load_keep(fp.ground0);
          keep1 = load_keep(fp.ground1);
          require_rows(keep0.size(), P0.rows(), fp.ground0, "source");
          require_rows(keep1.size(), P1.rows(), fp.ground1, "target");
        }
        Eigen::VectorXi labels;
        if (!fp.labels.empty()) {
          labels = load_index(fp.labels, "labels", false);
          require_rows(labels.size(), P0.rows(), fp.labels, "source");
        }
        Cloud gt;
        Eigen::VectorXi classes;
        if (!fp.gt.empty()) {
          gt = load_cloud(fp.gt, "ground truth");
          classes = load_index(fp.classes, "classes", false);
          require_rows(gt.rows(), P0.rows(), fp.gt, "source");
          require_rows(classes.size(), P0.rows(), fp.classes, "source");
          for (Eigen::Index i = 0; i < classes.size(); ++i) metrics::bucket_of(classes[i]);
        }
        if (fp.gt.empty() != args.frames[0].gt.empty())
          throw std::runtime_error(fp.source + ": ground truth given for some frames only");
        st.load = seconds_since(t0);

        const Cloud Q0 = select_rows(P0, keep0), Q1 = select_rows(P1, keep1),
                    G0 = select_rows(F0, keep0);
        t0 = std::chrono::steady_clock::now();
        Eigen::VectorXi c0;
        if (labels.size() > 0) {
          c0 = select_rows(labels, keep0);
        } else {
          c0 = examples::cluster_labels(Q0, args.clustering, args.opt.num_threads);
        }
        st.cluster = seconds_since(t0);

        Cloud rigid, free;
        t0 = std::chrono::steady_clock::now();
        if (args.single_stage) {
          single_stage(Q0, Q1, G0, c0, args.opt, rigid, free);
          st.refine.total = seconds_since(t0);
        } else {
          const auto& r = ws.refine(Q0, Q1, G0, c0, args.opt);
          rigid = r.rigid;
          free = r.free;
          st.refine = r.timings;
        }
        const Cloud rigid_full = scatter(rigid, keep0), free_full = scatter(free, keep0);

        t0 = std::chrono::steady_clock::now();
        if (gt.rows() > 0) {
          have_gt = true;
          acc_input.add(P0, F0, gt, classes, keep0);
          acc_rigid.add(P0, rigid_full, gt, classes, keep0);
          acc_free.add(P0, free_full, gt, classes, keep0);
        }
        st.metrics = seconds_since(t0);

        t0 = std::chrono::steady_clock::now();
        std::string dir = args.out;
        if (many) {
          char name[32];
          std::snprintf(name, sizeof name, "/%04zu", fi);
          dir += name;
          make_dirs(dir, created_dirs);
        }
        npy::save_matrix(staging.temp_for(dir + "/rigid.npy"), rigid_full);
        npy::save_matrix(staging.temp_for(dir + "/free.npy"), free_full);
        if (fi == 0 && !args.png.empty()) {
          std::vector<rvloss::Points<float>> flows = {G0, rigid, free};
          std::vector<std::string> titles = {
              "predicted", args.single_stage ? "rigid (1 stage)" : "refined rigid",
              "refined free-form"};
          if (gt.rows() > 0) {
            flows.push_back(select_rows(gt, keep0));
            titles.emplace_back("ground truth");
          }
          rvloss::bev::Options bo;
          bo.resolution = args.png_resolution;
          bo.point_radius = args.png_radius;
          rvloss::bev::write_figure(staging.temp_for(args.png), Q0, flows, titles, bo);
        }
        st.write = seconds_since(t0);

        if (!many) {
          report << "frame " << fp.source << ": " << P0.rows() << " + " << P1.rows() << " points ("
                 << Q0.rows() << " + " << Q1.rows() << " after ground removal), "
                 << count_clusters(c0) << " clusters\n";
        }
        total.load += st.load;
        total.cluster += st.cluster;
        total.metrics += st.metrics;
        total.write += st.write;
        total.refine.trees += st.refine.trees;
        total.refine.stage1 += st.refine.stage1;
        total.refine.vote1 += st.refine.vote1;
        total.refine.stage2 += st.refine.stage2;
        total.refine.free += st.refine.free;
        total.refine.se2 += st.refine.se2;
        total.refine.total += st.refine.total;
        progress(fi + 1, n, args.quiet || !many);
      } catch (const npy::error&) {
        throw;
      } catch (const std::exception& e) {
        throw std::runtime_error("frame " + std::to_string(fi) + " (" + fp.source +
                                 "): " + e.what());
      }
    }

    appendf(report,
            "times (s, %zu frame%s, %d threads): load %.3f, cluster %.3f, refine %.3f (trees %.3f, "
            "stage-1 NN %.3f, stage-1 votes %.3f, stage-2 %.3f, free-form %.3f, se2 %.3f), "
            "metrics %.3f, write %.3f\n",
            n, n == 1 ? "" : "s", rvloss::resolve_threads(args.opt.num_threads), total.load,
            total.cluster, total.refine.total, total.refine.trees, total.refine.stage1,
            total.refine.vote1, total.refine.stage2, total.refine.free, total.refine.se2,
            total.metrics, total.write);
    if (have_gt) {
      const std::pair<const char*, const metrics::Accumulator*> rows[] = {
          {"input", &acc_input}, {"rigid", &acc_rigid}, {"free", &acc_free}};
      appendf(report, "%-6s %8s %8s %8s %8s %8s | %8s %8s %8s %8s\n", "flow", "dyn.mean", "CAR",
              "O.V.", "PED", "VRU", "3way", "FD", "FS", "BS");
      for (const auto& [name, acc] : rows) {
        const metrics::Report r = acc->report();
        const auto& b = r.bucketed;
        appendf(report, "%-6s %8.4f %8.4f %8.4f %8.4f %8.4f | %8.4f %8.4f %8.4f %8.4f\n", name,
                b.mean_dynamic, b[metrics::Bucket::car].dynamic,
                b[metrics::Bucket::other_vehicles].dynamic, b[metrics::Bucket::pedestrian].dynamic,
                b[metrics::Bucket::wheeled_vru].dynamic, r.three_way.mean,
                r.three_way.foreground_dynamic, r.three_way.foreground_static,
                r.three_way.background_static);
      }
      if (!args.json.empty()) {
        std::ofstream js(staging.temp_for(args.json));
        js << "{\n  \"input\": " << metrics::to_json(acc_input.report(), 2)
           << ",\n  \"rigid\": " << metrics::to_json(acc_rigid.report(), 2)
           << ",\n  \"free\": " << metrics::to_json(acc_free.report(), 2) << "\n}\n";
        js.close();
        if (!js) throw std::runtime_error("cannot write " + args.json);
      }
    }
    staging.commit();
    std::fputs(report.str().c_str(), stdout);
    return 0;
  } catch (const std::exception& e) {
    std::error_code ec;
    for (auto it = created_dirs.rbegin(); it != created_dirs.rend(); ++it) fs::remove(*it, ec);
    if (args.frames.size() > 1 && !args.quiet) std::fprintf(stderr, "\n");
    return cli::failure(tool, e);
  }
}
