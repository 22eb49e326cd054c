#pragma once
// Command-line parsing of rvloss-refine, apart from main() so that it can be tested and fuzzed
// (tests/fuzz/fuzz_refine_args.cpp). parse() touches no file: frame folders and lists are
// resolved by resolve_frames() once main() runs.

#include <cerrno>
#include <climits>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <rvloss/errors.hpp>
#include <rvloss/options.hpp>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

namespace refine_cli {

namespace fs = std::filesystem;

/// A bad command line: `what()` is the one-line reason (exit status 2).
class usage_error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

struct FramePaths {
  std::string source, target, flow, labels, ground0, ground1, gt, classes;
};

struct Args {
  FramePaths single;               ///< --source/--target/--flow/... (one frame)
  std::vector<std::string> dirs;   ///< --dir, in order
  std::string list;                ///< --list FILE
  std::vector<FramePaths> frames;  ///< filled by resolve_frames()
  std::string out, json, png, cluster = "hdbscan", metrics_preset = "official";
  std::string flow_name = "estimate0";
  double eps = 0.5, png_resolution = 0.1;
  int min_points = 5, png_radius = 0;
  bool single_stage = false, keep_ground = false, quiet = false, help = false;
  rvloss::Options opt;
};

inline const char* usage_text() {
  return "usage: rvloss-refine (--source P0.npy --target P1.npy --flow F0.npy [--labels C0.npy] "
         "[--ground0 G0.npy --ground1 G1.npy] [--gt FLOW.npy --classes CLASS.npy] | --dir DIR... "
         "| --list FILE [--flow-name NAME]) --out DIR [--cluster hdbscan|dbscan] [--eps E] "
         "[--min-points M] [--k K] [--step S] [--threads T] [--selection votes|consistency] "
         "[--rigid-model translation|se2] [--single-stage] [--keep-ground] "
         "[--metrics official|opensceneflow] [--json FILE] [--png FILE] [--png-resolution M] "
         "[--png-radius R] [--quiet] [--help]\n";
}

[[noreturn]] inline void usage(const std::string& why) {
  throw usage_error(why);
}

inline double number(const std::string& flag, const std::string& v) {
  char* end = nullptr;
  errno = 0;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || end != v.c_str() + v.size()) usage(flag + " needs a number, got '" + v + "'");
  return x;
}

/// An integer option: a number with an integer value that fits an int.
inline int integer(const std::string& flag, const std::string& v) {
  const double x = number(flag, v);
  if (!(x >= static_cast<double>(INT_MIN) && x <= static_cast<double>(INT_MAX)) ||
      x != std::trunc(x))
    usage(flag + " needs an integer in [" + std::to_string(INT_MIN) + ", " +
          std::to_string(INT_MAX) + "], got '" + v + "'");
  return static_cast<int>(x);
}

/// An enum option read by `parse` (rvloss's *_from_string); its error becomes a usage error.
template <class Parse>
auto choice(const std::string& flag, const std::string& v, Parse parse) {
  try {
    return parse(v);
  } catch (const rvloss::invalid_argument& e) {
    usage(flag + ": " + e.what());
  }
}

/// Parses the arguments after the program name; throws usage_error. Touches no file.
inline Args parse(const std::vector<std::string>& argv) {
  Args a;
  FramePaths& single = a.single;
  for (std::size_t i = 0; i < argv.size(); ++i) {
    const std::string& f = argv[i];
    if (f == "--help" || f == "-h") {
      a.help = true;
      return a;
    }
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
    if (i + 1 >= argv.size()) usage("missing value or unknown option " + f);
    const std::string& v = argv[++i];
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
      a.dirs.push_back(v);
    else if (f == "--list")
      a.list = v;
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
  if (any_single + !a.dirs.empty() + !a.list.empty() != 1)
    usage("give exactly one of --source/--target/--flow, --dir or --list");
  if (any_single) {
    if (single.source.empty() || single.target.empty() || single.flow.empty())
      usage("--source, --target and --flow go together");
    if (single.gt.empty() != single.classes.empty()) usage("--gt and --classes go together");
    if (single.ground0.empty() != single.ground1.empty())
      usage("--ground0 and --ground1 go together");
    if (!a.json.empty() && single.gt.empty()) usage("--json needs ground truth (--gt/--classes)");
  }
  if (!a.json.empty() && a.json == a.png) usage("--json and --png name the same file");
  return a;
}

/// Whether `path` exists; errors other than "no such file" (a name too long, a folder that
/// cannot be searched, a symbolic link loop) are thrown as std::runtime_error.
inline bool exists(const std::string& path) {
  std::error_code ec;
  const fs::file_status st = fs::status(path, ec);
  if (ec && ec != std::errc::no_such_file_or_directory && ec != std::errc::not_a_directory)
    throw std::runtime_error("cannot access " + path + ": " + ec.message());
  return fs::exists(st);
}

inline FramePaths from_dir(const std::string& dir, const std::string& flow_name) {
  auto opt = [&](const char* name) {
    const std::string p = dir + "/" + name + ".npy";
    return exists(p) ? p : std::string();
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

/// The frames of `a`: the single frame, or the folders of --dir or of the --list file (one
/// folder per line, `#` comments). Throws std::runtime_error for an unreadable list or folder,
/// usage_error for a list that names no frame or --json without ground truth.
inline void resolve_frames(Args& a) {
  a.frames.clear();
  std::vector<std::string> dirs = a.dirs;
  if (!a.single.source.empty()) a.frames.push_back(a.single);
  if (!a.list.empty()) {
    std::ifstream in(a.list, std::ios::binary);
    if (!in) throw std::runtime_error("cannot read list " + a.list);
    constexpr std::size_t max_bytes = std::size_t{1} << 24;  // 16 MiB (not /dev/zero)
    std::string text(max_bytes + 1, '\0');
    in.read(&text[0], static_cast<std::streamsize>(text.size()));
    if (in.bad()) throw std::runtime_error("cannot read list " + a.list);
    text.resize(static_cast<std::size_t>(in.gcount()));
    if (text.size() > max_bytes) throw std::runtime_error("list " + a.list + " exceeds 16 MiB");
    for (std::size_t b = 0; b < text.size();) {
      std::size_t e = text.find('\n', b);
      if (e == std::string::npos) e = text.size();
      std::string line = text.substr(b, e - b);
      b = e + 1;
      while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
      if (!line.empty() && line[0] != '#') dirs.push_back(line);
    }
    if (dirs.empty()) usage("list " + a.list + " names no frame");
  }
  for (const std::string& d : dirs) a.frames.push_back(from_dir(d, a.flow_name));
  if (!a.json.empty() && a.frames[0].gt.empty())
    usage("--json needs ground truth (--gt/--classes)");
}

}  // namespace refine_cli
