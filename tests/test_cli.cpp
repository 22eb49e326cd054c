// The examples' command-line parser (examples/common/cli.hpp) and rvloss-refine's options on it
// (examples/refine/args.hpp).
#define DOCTEST_CONFIG_IMPLEMENT_WITH_MAIN
#include <doctest/doctest.h>

#include <cstdint>
#include <limits>
#include <sstream>
#include <string>
#include <vector>

#include "../examples/common/cli.hpp"
#include "../examples/refine/args.hpp"

namespace {

enum class Colour { red, green, blue };

struct Settings {
  int k = 10;
  int threads = 0;
  double step = 0.01;
  std::uint64_t seed = 1;
  std::string cluster = "hdbscan", out;
  std::vector<std::string> dirs;
  bool quiet = false;
  Colour colour = Colour::green;
};

cli::Parser parser(Settings& s) {
  cli::Parser p("tool", "Does things.");
  p.integer("--k", "K", s.k, "candidates");
  p.integer("--threads", "T", s.threads, "worker threads", 0, 64);
  p.number("--step", "S", s.step, "step in metres");
  p.integer("--seed", "N", s.seed, "seed");
  p.choice("--cluster", s.cluster, {"hdbscan", "dbscan"}, "clusters");
  p.choice("--colour", s.colour,
           {{"red", Colour::red}, {"green", Colour::green}, {"blue", Colour::blue}}, "colour");
  p.text("--out", "DIR", s.out, "output folder");
  p.texts("--dir", "DIR", s.dirs, "input folder; may be repeated");
  p.flag("--quiet", s.quiet, "no progress bar");
  return p;
}

/// The settings parsed from `args` (CHECKs that no --help came).
Settings parse(const std::vector<std::string>& args) {
  Settings s;
  CHECK(parser(s).parse(args));
  return s;
}

/// The reason of the usage_error that parsing `args` throws ("" when none).
std::string error(const std::vector<std::string>& args) {
  Settings s;
  try {
    parser(s).parse(args);
  } catch (const cli::usage_error& e) {
    return e.what();
  }
  return "";
}

bool contains(const std::string& text, const std::string& part) {
  return text.find(part) != std::string::npos;
}

}  // namespace

TEST_CASE("cli: --help lists every option with its default") {
  Settings s;
  const std::string help = parser(s).help();
  CHECK(help.rfind("usage: tool [--k K] [--threads T] [--step S]", 0) == 0);
  CHECK(contains(help, "\nDoes things.\n"));
  CHECK(contains(help, "  --k K                 candidates (default 10)\n"));
  CHECK(contains(help, "--threads T           worker threads (default 0)"));
  CHECK(contains(help, "--step S              step in metres (default 0.01)"));
  CHECK(contains(help, "--seed N              seed (default 1)"));
  CHECK(contains(help, "--cluster hdbscan|dbscan"));
  CHECK(contains(help, "clusters (default hdbscan)"));
  CHECK(contains(help, "colour (default green)"));
  CHECK(contains(help, "--out DIR             output folder (default none)"));
  CHECK(contains(help, "input folder; may be repeated (default none)"));
  CHECK(contains(help, "--quiet               no progress bar (default off)"));
  CHECK(contains(help, "--help, -h            this text\n"));
  std::istringstream lines(help);
  for (std::string line; std::getline(lines, line);) CHECK(line.size() <= 92);

  Settings t;
  cli::Parser q("tool", "x");
  q.text("--out", "DIR", t.out, "output folder").default_text("required");
  CHECK(contains(q.help(), "output folder (default required)"));
}

TEST_CASE("cli: --help and -h stop the parse") {
  for (const char* h : {"--help", "-h"}) {
    Settings s;
    CHECK_FALSE(parser(s).parse({"--k", "3", h, "--bogus"}));
    CHECK(s.k == 3);
  }
}

TEST_CASE("cli: values after a space or '='") {
  const Settings a = parse({"--k", "5", "--step=0.25", "--out=a=b", "--cluster", "dbscan",
                            "--colour=blue", "--quiet", "--seed", "18446744073709551615"});
  CHECK(a.k == 5);
  CHECK(a.step == 0.25);
  CHECK(a.out == "a=b");
  CHECK(a.cluster == "dbscan");
  CHECK(a.colour == Colour::blue);
  CHECK(a.quiet);
  CHECK(a.seed == std::numeric_limits<std::uint64_t>::max());
  const Settings d = parse({});
  CHECK(d.k == 10);
  CHECK(d.step == 0.01);
  CHECK(d.out.empty());
  CHECK_FALSE(d.quiet);
  // A value may start with '-' and may be empty.
  const Settings n = parse({"--k", "-3", "--step", "-0.5", "--out", "--quiet", "--dir="});
  CHECK(n.k == -3);
  CHECK(n.step == -0.5);
  CHECK(n.out == "--quiet");
  CHECK_FALSE(n.quiet);
  CHECK(n.dirs == std::vector<std::string>{""});
}

TEST_CASE("cli: unknown options and stray arguments") {
  CHECK(error({"--bogus"}) == "unknown option --bogus");
  CHECK(error({"--bogus=1"}) == "unknown option --bogus");
  CHECK(error({"--K", "1"}) == "unknown option --K");
  CHECK(error({"-k", "1"}) == "unknown option -k");
  CHECK(error({"5"}) == "unexpected argument '5'");
  CHECK(error({"-"}) == "unexpected argument '-'");
  CHECK(error({""}) == "unexpected argument ''");
  CHECK(error({"--quiet=1"}) == "--quiet takes no value");
}

TEST_CASE("cli: a missing value") {
  CHECK(error({"--k"}) == "--k needs a value (K)");
  CHECK(error({"--quiet", "--cluster"}) == "--cluster needs a value (hdbscan|dbscan)");
  CHECK(error({"--k="}) == "--k needs an integer in [-2147483648, 2147483647], got ''");
  CHECK(error({"--step="}) == "--step needs a finite number, got ''");
}

TEST_CASE("cli: a repeated option") {
  CHECK(error({"--k", "1", "--k", "2"}) == "--k given more than once");
  CHECK(error({"--quiet", "--quiet"}) == "--quiet given more than once");
  CHECK(error({"--out=a", "--out", "a"}) == "--out given more than once");
  CHECK(parse({"--dir", "a", "--dir=b", "--dir", "c"}).dirs ==
        std::vector<std::string>{"a", "b", "c"});
}

TEST_CASE("cli: real numbers are finite decimals") {
  for (const auto& [text, value] :
       std::vector<std::pair<std::string, double>>{{"1", 1.0},
                                                   {"-2.5", -2.5},
                                                   {"+.5", 0.5},
                                                   {"3.", 3.0},
                                                   {"1e-3", 1e-3},
                                                   {"2E+2", 200.0},
                                                   {"-0", 0.0},
                                                   {"4.9e-324", 4.9e-324}})
    CHECK(cli::real("--x", text) == value);
  for (const char* text : {"", ".", "-", "e5", "1e", "1e+", "abc", "1.5x", " 1", "1 ", "0x10",
                           "inf", "-inf", "nan", "NaN", "1e999", "-1e400", "1,5", "--1"}) {
    CAPTURE(text);
    CHECK(error({"--step", text}) ==
          std::string("--step needs a finite number, got '") + text + "'");
  }
}

TEST_CASE("cli: integers are decimal digits in range") {
  CHECK(cli::integer<int>("--x", "+7") == 7);
  CHECK(cli::integer<int>("--x", "-0") == 0);
  CHECK(cli::integer<int>("--x", "007") == 7);
  CHECK(cli::integer<int>("--x", "2147483647") == std::numeric_limits<int>::max());
  CHECK(cli::integer<int>("--x", "-2147483648") == std::numeric_limits<int>::min());
  CHECK(cli::integer<std::int64_t>("--x", "-9223372036854775808") ==
        std::numeric_limits<std::int64_t>::min());
  CHECK(cli::integer<std::uint64_t>("--x", "-0") == 0);
  for (const char* text : {"", "-", "+", "2.5", "1e3", "abc", " 1", "1 ", "0x10", "nan", "inf",
                           "2147483648", "-2147483649", "99999999999999999999999", "--1"}) {
    CAPTURE(text);
    CHECK(error({"--k", text}) ==
          std::string("--k needs an integer in [-2147483648, 2147483647], got '") + text + "'");
  }
  CHECK_THROWS_AS(cli::integer<std::int64_t>("--x", "9223372036854775808"), cli::usage_error);
  CHECK_THROWS_AS(cli::integer<std::uint64_t>("--x", "18446744073709551616"), cli::usage_error);
  CHECK(error({"--seed", "-1"}) ==
        "--seed needs an integer in [0, 18446744073709551615], got '-1'");
}

TEST_CASE("cli: out-of-range integers name the range") {
  CHECK(parse({"--threads", "64"}).threads == 64);
  CHECK(error({"--threads", "-1"}) == "--threads needs an integer in [0, 64], got '-1'");
  CHECK(error({"--threads=65"}) == "--threads needs an integer in [0, 64], got '65'");
}

TEST_CASE("cli: choices name the allowed values") {
  CHECK(error({"--cluster", "kmeans"}) == "--cluster must be hdbscan or dbscan, got 'kmeans'");
  CHECK(error({"--colour=Red"}) == "--colour must be red, green or blue, got 'Red'");
}

TEST_CASE("cli: errors are one line") {
  CHECK(cli::one_line("a\nb\r\nc") == "a b  c");
  CHECK(cli::arguments(1, nullptr).empty());
}

TEST_CASE("rvloss-refine: usage text and options") {
  std::string help;  // the usage text with its line breaks and indents as single spaces
  for (const char c : refine_cli::usage_text()) {
    const char d = c == '\n' ? ' ' : c;
    if (d != ' ' || help.empty() || help.back() != ' ') help += d;
  }
  CHECK(help.rfind("usage: rvloss-refine (--source P0.npy", 0) == 0);
  for (const char* part : {"--k K stage-1 candidates per cluster (default 10)",
                           "--step S",
                           "(default 0.01)",
                           "--eps E",
                           "(default 0.5)",
                           "--min-points M",
                           "(default 5)",
                           "--threads T",
                           "(default 0)",
                           "(default votes)",
                           "(default translation)",
                           "(default official)",
                           "(default estimate0)",
                           "(default 0.1)",
                           "--png-radius R",
                           "--quiet",
                           "--single-stage",
                           "--keep-ground",
                           "--json FILE",
                           "--dir DIR",
                           "--list FILE",
                           "--selection votes|consistency how each cluster's rigid flow is chosen",
                           "--out DIR output folder (required) --cluster"})
    CHECK_MESSAGE(contains(help, part), part);
  const refine_cli::Args a =
      refine_cli::parse({"--dir", "a", "--dir=b", "--out=o", "--k=7", "--selection", "consistency",
                         "--rigid-model", "se2", "--eps", "0.25", "--threads", "2"});
  CHECK(a.dirs == std::vector<std::string>{"a", "b"});
  CHECK(a.out == "o");
  CHECK(a.opt.k == 7);
  CHECK(a.opt.selection == rvloss::Selection::consistency);
  CHECK(a.opt.rigid_model == rvloss::RigidModel::se2);
  CHECK(a.clustering.eps == 0.25);
  CHECK(a.opt.num_threads == 2);
  CHECK(refine_cli::parse({"-h", "--bogus"}).help);
  CHECK_THROWS_AS(refine_cli::parse({"--bogus", "-h"}), cli::usage_error);
  CHECK_THROWS_AS(refine_cli::parse({"--dir", "a"}), cli::usage_error);
}
