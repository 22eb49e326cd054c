#pragma once
// Command-line parsing of rvloss-refine (with examples/common/cli.hpp, the parser of every
// example), apart from main() so that it can be tested and fuzzed
// (tests/fuzz/fuzz_refine_args.cpp). parse() touches no file: frame folders and lists are
// resolved by resolve_frames() once main() runs.

#include <filesystem>
#include <fstream>
#include <rvloss/options.hpp>
#include <stdexcept>
#include <string>
#include <system_error>
#include <vector>

#include "../common/cli.hpp"
#include "../common/options.hpp"

namespace refine_cli {

namespace fs = std::filesystem;
using cli::usage;
using cli::usage_error;

struct FramePaths {
  std::string source, target, flow, labels, ground0, ground1, gt, classes;
};

struct Args {
  FramePaths single;               ///< --source/--target/--flow/... (one frame)
  std::vector<std::string> dirs;   ///< --dir, in order
  std::string list;                ///< --list FILE
  std::vector<FramePaths> frames;  ///< filled by resolve_frames()
  std::string out, json, png, metrics_preset = "official";
  std::string flow_name = "estimate0";
  examples::Clustering clustering;  ///< when no --labels are given
  double png_resolution = 0.1;
  int png_radius = 0;
  bool single_stage = false, keep_ground = false, quiet = false, help = false;
  rvloss::Options opt;
};

/// The options of rvloss-refine, setting the fields of `a`.
inline cli::Parser parser(Args& a) {
  cli::Parser p("rvloss-refine",
                "Refines a predicted scene flow with the runoff vote (rvloss::refine): writes "
                "OUT/rigid.npy and OUT/free.npy (float32, #P0 x 3, ground rows 0), or "
                "OUT/NNNN/rigid.npy and OUT/NNNN/free.npy for frame NNNN of several, and with "
                "ground truth prints the AV2 metrics of the input and refined flows. On any "
                "error nothing is written and the exit status is 1.");
  p.synopsis(
      "(--source P0.npy --target P1.npy --flow F0.npy [--labels C0.npy] [--ground0 G0.npy "
      "--ground1 G1.npy] [--gt FLOW.npy --classes CLASS.npy] | --dir DIR... | --list FILE) "
      "[--flow-name NAME] --out DIR [--cluster hdbscan|dbscan] [--eps E] [--min-points M] "
      "[--k K] [--step S] [--threads T] [--selection votes|consistency] "
      "[--rigid-model translation|se2] [--single-stage] [--keep-ground] "
      "[--metrics official|opensceneflow] [--json FILE] [--png FILE] [--png-resolution M] "
      "[--png-radius R] [--quiet] [--help]");
  FramePaths& s = a.single;
  p.text("--source", "P0.npy", s.source, "one frame: the source cloud, (N, 3) float32 or float64");
  p.text("--target", "P1.npy", s.target, "its target cloud, (M, 3)");
  p.text("--flow", "F0.npy", s.flow, "its predicted flow of P0, (N, 3), the flow refined");
  p.text("--labels", "C0.npy", s.labels, "cluster labels of P0, int32, -1 = unclustered")
      .default_text("none: clustered with --cluster");
  p.text("--ground0", "G0.npy", s.ground0, "ground mask of P0 (0 or 1); ground rows are dropped");
  p.text("--ground1", "G1.npy", s.ground1, "ground mask of P1");
  p.text("--gt", "FLOW.npy", s.gt, "ground-truth flow of P0, for the metrics");
  p.text("--classes", "CLASS.npy", s.classes, "AV2 class of each point of P0, int32");
  p.texts("--dir", "DIR", a.dirs,
          "a frame laid out like ../shared/data/av2-demo: pc0, pc1 and --flow-name .npy, and "
          "ground0, ground1, labels0, flow0 and class0 where present; may be repeated");
  p.text("--list", "FILE", a.list, "a file naming one frame folder per line (# comments)");
  p.text("--flow-name", "NAME", a.flow_name, "the predicted flow of a --dir or --list frame");
  p.text("--out", "DIR", a.out, "output folder (required)").default_text("");
  a.clustering.declare(
      p, "clusters when no labels are given: HDBSCAN with OpenSceneFlow's settings, or DBSCAN");
  examples::declare_vote_options(p, a.opt);
  p.choice("--selection", a.opt.selection,
           {{"votes", rvloss::Selection::votes}, {"consistency", rvloss::Selection::consistency}},
           "how each cluster's rigid flow is chosen (docs/semantics.md, \"Beyond the paper\")");
  p.choice("--rigid-model", a.opt.rigid_model,
           {{"translation", rvloss::RigidModel::translation}, {"se2", rvloss::RigidModel::se2}},
           "one translation per cluster, or a translation and a yaw");
  p.flag("--single-stage", a.single_stage,
         "rigid flow = each cluster's stage-1 winner (the top GRF peak), no stage-2 vote");
  p.flag("--keep-ground", a.keep_ground, "ignore the ground masks");
  p.choice("--metrics", a.metrics_preset, {"official", "opensceneflow"},
           "AV2 metric definitions (docs/metrics.md)");
  p.text("--json", "FILE", a.json, "the metrics as JSON (needs ground truth)");
  p.text("--png", "FILE", a.png,
         "bird's-eye view of the first frame: predicted, refined rigid, refined free-form and "
         "ground-truth flows");
  p.number("--png-resolution", "M", a.png_resolution, "metres per pixel of --png");
  p.integer("--png-radius", "R", a.png_radius, "dot radius of --png in pixels");
  p.flag("--quiet", a.quiet, "no progress bar");
  return p;
}

/// The usage text: every option with its default.
inline std::string usage_text() {
  return cli::usage_of<Args>(parser);
}

/// Parses the arguments after the program name; throws usage_error. Touches no file.
inline Args parse(const std::vector<std::string>& argv) {
  Args a = cli::parse_args<Args>(argv, parser);
  if (a.help) return a;
  const FramePaths& single = a.single;
  if (a.out.empty()) usage("--out DIR is required");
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
