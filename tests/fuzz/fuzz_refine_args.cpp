// Fuzz target: rvloss-refine's command line (examples/refine/args.hpp, on the examples' parser
// examples/common/cli.hpp). The input is the arguments separated by NUL bytes, optionally
// followed by "\x01\x01" and the contents of a --list file. Checks: parse() returns or throws
// usage_error, nothing else; what it returns satisfies the usage rules and parses back to the
// same from its canonical command line; resolve_frames() on the list contents returns one frame per
// listed folder or throws usage_error / std::runtime_error.

#include <unistd.h>

#include <cstdint>
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "../../examples/refine/args.hpp"
#include "fuzz.hpp"

namespace rvloss_fuzz {
namespace {

using refine_cli::Args;

std::string number(double v) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.17g", v);
  return buf;
}

/// The canonical command line of `a` (without the program name).
std::vector<std::string> command_line(const Args& a) {
  std::vector<std::string> c;
  auto add = [&](const char* flag, const std::string& v) {
    if (!v.empty()) c.insert(c.end(), {flag, v});
  };
  const refine_cli::FramePaths& s = a.single;
  add("--source", s.source);
  add("--target", s.target);
  add("--flow", s.flow);
  add("--labels", s.labels);
  add("--ground0", s.ground0);
  add("--ground1", s.ground1);
  add("--gt", s.gt);
  add("--classes", s.classes);
  for (const std::string& d : a.dirs) c.insert(c.end(), {"--dir", d});
  add("--list", a.list);
  c.insert(c.end(), {"--flow-name", a.flow_name});
  add("--out", a.out);
  add("--json", a.json);
  add("--png", a.png);
  c.insert(c.end(), {"--cluster", a.clustering.method, "--metrics", a.metrics_preset});
  c.insert(c.end(),
           {"--eps", number(a.clustering.eps), "--png-resolution", number(a.png_resolution)});
  c.insert(c.end(), {"--png-radius", std::to_string(a.png_radius), "--min-points",
                     std::to_string(a.clustering.min_points), "--k", std::to_string(a.opt.k)});
  c.insert(c.end(),
           {"--step", number(a.opt.voting_step), "--threads", std::to_string(a.opt.num_threads)});
  c.insert(c.end(), {"--selection", rvloss::to_string(a.opt.selection), "--rigid-model",
                     rvloss::to_string(a.opt.rigid_model)});
  if (a.single_stage) c.push_back("--single-stage");
  if (a.keep_ground) c.push_back("--keep-ground");
  if (a.quiet) c.push_back("--quiet");
  return c;
}

/// Everything parse() sets, as text.
std::string describe(const Args& a) {
  std::string d;
  for (const std::string& part : command_line(a)) d += part + '\x1f';
  return d;
}

bool parses(const std::vector<std::string>& argv, Args& a, std::string& why) {
  try {
    a = refine_cli::parse(argv);
    return true;
  } catch (const refine_cli::usage_error& e) {
    why = e.what();
    expect(!why.empty(), "a usage error gives a reason");
    return false;
  } catch (const std::exception& e) {
    fail("parse() threw something other than usage_error", e.what());
  }
}

}  // namespace

int refine_args_one(const std::uint8_t* data, std::size_t size) {
  std::string text(reinterpret_cast<const char*>(data), size), list;
  const std::size_t cut = text.find("\x01\x01");
  if (cut != std::string::npos) {
    list = text.substr(cut + 2);
    text.resize(cut);
  }
  std::vector<std::string> argv;
  if (!text.empty()) {
    for (std::size_t b = 0;;) {
      const std::size_t e = text.find('\0', b);
      argv.push_back(text.substr(b, e == std::string::npos ? std::string::npos : e - b));
      if (e == std::string::npos) break;
      b = e + 1;
    }
  }
  Args a;
  std::string why;
  if (!parses(argv, a, why) || a.help) return 0;

  const bool single = !a.single.source.empty();
  expect(single + !a.dirs.empty() + !a.list.empty() == 1, "exactly one input mode");
  expect(!single || (!a.single.target.empty() && !a.single.flow.empty()), "a whole frame");
  expect(!a.out.empty() && a.opt.num_threads >= 0, "--out given, --threads >= 0");
  expect(a.clustering.method == "hdbscan" || a.clustering.method == "dbscan", "--cluster valid");
  expect(a.metrics_preset == "official" || a.metrics_preset == "opensceneflow", "--metrics valid");
  Args b;
  expect(parses(command_line(a), b, why), "the canonical command line parses", why);
  expect(describe(a) == describe(b), "parse(command_line(parse(x))) = parse(x)");

  if (!a.list.empty()) {
    static const std::string path =
        "/tmp/rvloss_fuzz_list_" + std::to_string(static_cast<long>(getpid())) + ".txt";
    std::FILE* f = std::fopen(path.c_str(), "wb");
    expect(f != nullptr, "cannot write the list file");
    std::fwrite(list.data(), 1, list.size(), f);
    std::fclose(f);
    a.list = path;
  }
  try {
    refine_cli::resolve_frames(a);
    std::size_t want = single ? 1 : a.dirs.size();
    if (!a.list.empty()) {
      want = 0;
      for (std::size_t p = 0; p < list.size();) {
        std::size_t e = list.find('\n', p);
        if (e == std::string::npos) e = list.size();
        std::string line = list.substr(p, e - p);
        while (!line.empty() && (line.back() == '\r' || line.back() == ' ')) line.pop_back();
        want += !line.empty() && line[0] != '#';
        p = e + 1;
      }
    }
    expect(a.frames.size() == want, "one frame per folder");
  } catch (const refine_cli::usage_error&) {
  } catch (const std::runtime_error&) {
  } catch (const std::exception& e) {
    fail("resolve_frames() threw an unexpected exception", e.what());
  }
  return 0;
}

}  // namespace rvloss_fuzz

#ifdef RVLOSS_LIBFUZZER
extern "C" int LLVMFuzzerTestOneInput(const std::uint8_t* data, std::size_t size) {
  return rvloss_fuzz::refine_args_one(data, size);
}
#endif
