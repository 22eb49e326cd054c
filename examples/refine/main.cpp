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
// Options: --cluster hdbscan|dbscan (used when no labels: HDBSCAN with OpenSceneFlow's settings,
//   or DBSCAN --eps E (0.5 m) --min-points M (5)), --k K (10), --step S (0.01 m),
//   --threads T (0 = all cores), --selection votes|consistency (votes), --rigid-model
//   translation|se2 (translation) (docs/semantics.md "Beyond the paper"), --single-stage (rigid
//   flow = the stage-1 winner of each cluster, no stage-2 vote), --keep-ground (ignore ground
//   masks), --metrics official| opensceneflow, --json FILE, --png FILE (first frame: predicted /
//   rigid / free / ground truth;
//   --png-resolution M metres per pixel (0.1), --png-radius R dot radius (0)), --quiet (no
//   progress bar).
// Outputs: OUT/rigid.npy and OUT/free.npy (float32, #P0 by 3, ground rows 0) for one frame,
// OUT/NNNN/rigid.npy and OUT/NNNN/free.npy for frame NNNN of a list. Outputs go to temporary
// names first and are renamed only when every frame succeeded: on any error nothing is written
// and the exit status is 1 with a one-line reason on stderr (2 for bad usage).

#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <rvloss/bev.hpp>
#include <rvloss/metrics.hpp>
#include <rvloss/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

namespace {

namespace fs = std::filesystem;
namespace npy = rvloss::npy;
namespace metrics = rvloss::metrics;
using Cloud = Eigen::Matrix<float, Eigen::Dynamic, 3>;

struct FramePaths {
  std::string source, target, flow, labels, ground0, ground1, gt, classes;
};

struct Args {
  std::vector<FramePaths> frames;
  std::string out, json, png, cluster = "hdbscan", metrics_preset = "official";
  std::string flow_name = "estimate0";
  double eps = 0.5, png_resolution = 0.1;
  int min_points = 5, png_radius = 0;
  bool single_stage = false, keep_ground = false, quiet = false;
  rvloss::Options opt;
};

[[noreturn]] void usage(const std::string& why) {
  std::fprintf(stderr,
               "rvloss-refine: %s\nusage: rvloss-refine (--source P0.npy --target P1.npy --flow "
               "F0.npy [--labels C0.npy] [--ground0 G0.npy --ground1 G1.npy] [--gt FLOW.npy "
               "--classes CLASS.npy] | --dir DIR... | --list FILE [--flow-name NAME]) --out DIR "
               "[--cluster hdbscan|dbscan] [--eps E] [--min-points M] [--k K] [--step S] "
               "[--threads T] [--selection votes|consistency] [--rigid-model translation|se2] "
               "[--single-stage] [--keep-ground] [--metrics official|opensceneflow] "
               "[--json FILE] [--png FILE] [--png-resolution M] [--png-radius R] [--quiet]\n",
               why.c_str());
  std::exit(2);
}

double number(const std::string& flag, const char* v) {
  char* end = nullptr;
  const double x = std::strtod(v, &end);
  if (end == v || *end != '\0') usage(flag + " needs a number, got '" + v + "'");
  return x;
}

int integer(const std::string& flag, const char* v) {
  const double x = number(flag, v);
  if (x != static_cast<double>(static_cast<int>(x))) usage(flag + " needs an integer");
  return static_cast<int>(x);
}

template <class Parse>
auto choice(const std::string& flag, const char* v, Parse parse) {
  try {
    return parse(v);
  } catch (const rvloss::invalid_argument& e) {
    usage(flag + ": " + e.what());
  }
}

FramePaths from_dir(const std::string& dir, const std::string& flow_name) {
  auto opt = [&](const char* name) {
    const std::string p = dir + "/" + name + ".npy";
    return fs::exists(p) ? p : std::string();
  };
  FramePaths f;
  f.source = dir + "/pc0.npy";
  f.target = dir + "/pc1.npy";
  f.flow = dir + "/" + flow_name + ".npy";
  f.labels = opt("labels0");
  f.ground0 = opt("ground0");
  f.ground1 = opt("ground1");
  f.gt = opt("flow0");
  f.classes = opt("class0");
  if (f.gt.empty() || f.classes.empty()) f.gt = f.classes = "";
  return f;
}

Args parse(int argc, char** argv) {
  Args a;
  FramePaths single;
  std::vector<std::string> dirs;
  std::string list;
  for (int i = 1; i < argc; ++i) {
    const std::string f = argv[i];
    if (f == "--single-stage") {
      a.single_stage = true;
      continue;
    }
    if (f == "--keep-ground") {
      a.keep_ground = true;
      continue;
    }
    if (f == "--quiet") {
      a.quiet = true;
      continue;
    }
    if (i + 1 >= argc) usage("missing value or unknown option " + f);
    const char* v = argv[++i];
    if (f == "--source")
      single.source = v;
    else if (f == "--target")
      single.target = v;
    else if (f == "--flow")
      single.flow = v;
    else if (f == "--labels")
      single.labels = v;
    else if (f == "--ground0")
      single.ground0 = v;
    else if (f == "--ground1")
      single.ground1 = v;
    else if (f == "--gt")
      single.gt = v;
    else if (f == "--classes")
      single.classes = v;
    else if (f == "--dir")
      dirs.push_back(v);
    else if (f == "--list")
      list = v;
    else if (f == "--flow-name")
      a.flow_name = v;
    else if (f == "--out")
      a.out = v;
    else if (f == "--json")
      a.json = v;
    else if (f == "--png")
      a.png = v;
    else if (f == "--cluster")
      a.cluster = v;
    else if (f == "--metrics")
      a.metrics_preset = v;
    else if (f == "--eps")
      a.eps = number(f, v);
    else if (f == "--png-resolution")
      a.png_resolution = number(f, v);
    else if (f == "--png-radius")
      a.png_radius = integer(f, v);
    else if (f == "--min-points")
      a.min_points = integer(f, v);
    else if (f == "--k")
      a.opt.k = integer(f, v);
    else if (f == "--step")
      a.opt.voting_step = number(f, v);
    else if (f == "--threads")
      a.opt.num_threads = integer(f, v);
    else if (f == "--selection")
      a.opt.selection = choice(f, v, rvloss::selection_from_string);
    else if (f == "--rigid-model")
      a.opt.rigid_model = choice(f, v, rvloss::rigid_model_from_string);
    else
      usage("unknown option " + f);
  }
  if (a.cluster != "hdbscan" && a.cluster != "dbscan") usage("--cluster must be hdbscan or dbscan");
  if (a.metrics_preset != "official" && a.metrics_preset != "opensceneflow")
    usage("--metrics must be official or opensceneflow");
  if (a.out.empty()) usage("--out DIR is required");
  if (a.opt.num_threads < 0) usage("--threads must be >= 0");
  if (a.single_stage && (a.opt.selection != rvloss::Selection::votes ||
                         a.opt.rigid_model != rvloss::RigidModel::translation))
    usage("--single-stage takes neither --selection consistency nor --rigid-model se2");
  const bool any_single = !single.source.empty() || !single.target.empty() || !single.flow.empty();
  if (any_single + !dirs.empty() + !list.empty() != 1)
    usage("give exactly one of --source/--target/--flow, --dir or --list");
  if (any_single) {
    if (single.source.empty() || single.target.empty() || single.flow.empty())
      usage("--source, --target and --flow go together");
    if (single.gt.empty() != single.classes.empty()) usage("--gt and --classes go together");
    if (single.ground0.empty() != single.ground1.empty())
      usage("--ground0 and --ground1 go together");
    a.frames.push_back(single);
  }
  if (!list.empty()) {
    std::ifstream in(list);
    if (!in) {
      std::fprintf(stderr, "rvloss-refine: error: cannot read list %s\n", list.c_str());
      std::exit(1);
    }
    for (std::string line; std::getline(in, line);) {
      while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
      if (!line.empty() && line[0] != '#') dirs.push_back(line);
    }
    if (dirs.empty()) usage("list " + list + " names no frame");
  }
  for (const std::string& d : dirs) a.frames.push_back(from_dir(d, a.flow_name));
  if (!a.json.empty() && a.frames[0].gt.empty())
    usage("--json needs ground truth (--gt/--classes)");
  return a;
}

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

void require_rows(Eigen::Index got, Eigen::Index want, const std::string& path, const char* of) {
  if (got != want) {
    throw rvloss::invalid_argument(
        path, "has " + std::to_string(got) + " rows but " + of + " has " + std::to_string(want));
  }
}

Cloud select(const Cloud& m, const Eigen::VectorXi& keep) {
  Cloud out((keep.array() != 0).count(), 3);
  for (Eigen::Index i = 0, r = 0; i < m.rows(); ++i)
    if (keep[i]) out.row(r++) = m.row(i);
  return out;
}

Eigen::VectorXi select(const Eigen::VectorXi& v, const Eigen::VectorXi& keep) {
  Eigen::VectorXi out((keep.array() != 0).count());
  for (Eigen::Index i = 0, r = 0; i < v.size(); ++i)
    if (keep[i]) out[r++] = v[i];
  return out;
}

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

/// Files written to temporary names, renamed together by commit(), removed otherwise.
class Staging {
 public:
  std::string temp_for(const std::string& final_path) {
    const std::string tmp = final_path + ".tmp-rvloss-refine";
    files_.emplace_back(tmp, final_path);
    return tmp;
  }
  void commit() {
    for (const auto& [tmp, fin] : files_) fs::rename(tmp, fin);
    files_.clear();
  }
  ~Staging() {
    std::error_code ec;
    for (const auto& f : files_) fs::remove(f.first, ec);
  }

 private:
  std::vector<std::pair<std::string, std::string>> files_;
};

std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}

}  // namespace

int main(int argc, char** argv) {
  const Args args = parse(argc, argv);
  const metrics::Options mopt = args.metrics_preset == "opensceneflow"
                                    ? metrics::Options::opensceneflow()
                                    : metrics::Options::official();
  std::vector<std::string> created_dirs;
  try {
    Staging staging;
    metrics::Accumulator acc_input(mopt), acc_rigid(mopt), acc_free(mopt);
    bool have_gt = false;
    Stage total;
    const std::size_t n = args.frames.size();
    const bool many = n > 1;
    if (!fs::exists(args.out)) {
      fs::create_directories(args.out);
      created_dirs.push_back(args.out);
    }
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
          keep0 = 1 - load_index(fp.ground0, "ground mask", true).array().min(1);
          keep1 = 1 - load_index(fp.ground1, "ground mask", true).array().min(1);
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

        const Cloud Q0 = select(P0, keep0), Q1 = select(P1, keep1), G0 = select(F0, keep0);
        t0 = std::chrono::steady_clock::now();
        Eigen::VectorXi c0;
        if (labels.size() > 0) {
          c0 = select(labels, keep0);
        } else if (args.cluster == "dbscan") {
          c0 = rvloss::dbscan(Q0, args.eps, args.min_points, args.opt.num_threads);
        } else {
          rvloss::HdbscanParams h = rvloss::HdbscanParams::opensceneflow();
          h.num_threads = args.opt.num_threads;
          c0 = rvloss::hdbscan(Q0, h);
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
          if (!fs::exists(dir)) {
            fs::create_directories(dir);
            created_dirs.push_back(dir);
          }
        }
        npy::save_matrix(staging.temp_for(dir + "/rigid.npy"), rigid_full);
        npy::save_matrix(staging.temp_for(dir + "/free.npy"), free_full);
        if (fi == 0 && !args.png.empty()) {
          std::vector<rvloss::Points<float>> flows = {G0, rigid, free};
          std::vector<std::string> titles = {
              "predicted", args.single_stage ? "rigid (1 stage)" : "refined rigid",
              "refined free-form"};
          if (gt.rows() > 0) {
            flows.push_back(select(gt, keep0));
            titles.emplace_back("ground truth");
          }
          rvloss::bev::Options bo;
          bo.resolution = args.png_resolution;
          bo.point_radius = args.png_radius;
          rvloss::bev::write_figure(staging.temp_for(args.png), Q0, flows, titles, bo);
        }
        st.write = seconds_since(t0);

        if (!many) {
          std::printf("frame %s: %td + %td points (%td + %td after ground removal), %d clusters\n",
                      fp.source.c_str(), P0.rows(), P1.rows(), Q0.rows(), Q1.rows(),
                      c0.size() ? c0.maxCoeff() + 1 : 0);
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

    std::printf(
        "times (s, %zu frame%s, %d threads): load %.3f, cluster %.3f, refine %.3f (trees %.3f, "
        "stage-1 NN %.3f, stage-1 votes %.3f, stage-2 %.3f, free-form %.3f, se2 %.3f), metrics "
        "%.3f, write %.3f\n",
        n, n == 1 ? "" : "s", rvloss::resolve_threads(args.opt.num_threads), total.load,
        total.cluster, total.refine.total, total.refine.trees, total.refine.stage1,
        total.refine.vote1, total.refine.stage2, total.refine.free, total.refine.se2, total.metrics,
        total.write);
    if (have_gt) {
      const std::pair<const char*, const metrics::Accumulator*> rows[] = {
          {"input", &acc_input}, {"rigid", &acc_rigid}, {"free", &acc_free}};
      std::printf("%-6s %8s %8s %8s %8s %8s | %8s %8s %8s %8s\n", "flow", "dyn.mean", "CAR", "O.V.",
                  "PED", "VRU", "3way", "FD", "FS", "BS");
      for (const auto& [name, acc] : rows) {
        const metrics::Report r = acc->report();
        const auto& b = r.bucketed;
        std::printf("%-6s %8.4f %8.4f %8.4f %8.4f %8.4f | %8.4f %8.4f %8.4f %8.4f\n", name,
                    b.mean_dynamic, b[metrics::Bucket::car].dynamic,
                    b[metrics::Bucket::other_vehicles].dynamic,
                    b[metrics::Bucket::pedestrian].dynamic, b[metrics::Bucket::wheeled_vru].dynamic,
                    r.three_way.mean, r.three_way.foreground_dynamic, r.three_way.foreground_static,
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
    return 0;
  } catch (const std::exception& e) {
    std::error_code ec;
    for (auto it = created_dirs.rbegin(); it != created_dirs.rend(); ++it) fs::remove(*it, ec);
    if (args.frames.size() > 1 && !args.quiet) std::fprintf(stderr, "\n");
    std::fprintf(stderr, "rvloss-refine: error: %s\n", one_line(e.what()).c_str());
    return 1;
  }
}
