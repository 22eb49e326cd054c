#pragma once
// The command-line parser of the examples (rvloss_demo, rvloss_train, rvloss-refine). Each
// option is declared once with the variable it sets; the usage text (every option with the
// default it has when declared) is generated from the declarations. Numbers are strict: reals
// are finite decimal numbers (no hex, inf, nan, spaces or trailing characters), integers are
// decimal digits with an optional sign, range-checked. Every bad command line is a
// cli::usage_error with a one-line reason naming the option. Touches no file.

#include <cerrno>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <functional>
#include <limits>
#include <stdexcept>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace cli {

/// A bad command line: `what()` is the one-line reason (exit status 2).
class usage_error : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

[[noreturn]] inline void usage(const std::string& why) {
  throw usage_error(why);
}

namespace detail {

inline bool digit(char c) {
  return c >= '0' && c <= '9';
}

/// Whether `s` is [+-] (D+ [. D*] | . D+) [(e|E) [+-] D+], D a decimal digit.
inline bool decimal(const std::string& s) {
  std::size_t i = 0, n = s.size();
  if (i < n && (s[i] == '+' || s[i] == '-')) ++i;
  std::size_t digits = 0;
  for (; i < n && digit(s[i]); ++i) ++digits;
  if (i < n && s[i] == '.')
    for (++i; i < n && digit(s[i]); ++i) ++digits;
  if (digits == 0) return false;
  if (i < n && (s[i] == 'e' || s[i] == 'E')) {
    ++i;
    if (i < n && (s[i] == '+' || s[i] == '-')) ++i;
    std::size_t exponent = 0;
    for (; i < n && digit(s[i]); ++i) ++exponent;
    if (exponent == 0) return false;
  }
  return i == n;
}

/// The shortest "%.*g" text that reads back as `x`.
inline std::string shortest(double x) {
  char buf[40];
  for (int precision = 1; precision <= 17; ++precision) {
    std::snprintf(buf, sizeof buf, "%.*g", precision, x);
    if (std::strtod(buf, nullptr) == x) break;
  }
  return buf;
}

/// `text` broken into lines of at most `width` characters at spaces; lines after the first
/// start with `indent` spaces.
inline std::string wrap(const std::string& text, std::size_t first_column, std::size_t indent,
                        std::size_t width) {
  std::string out;
  std::size_t column = first_column, b = 0;
  bool line_empty = true;
  while (b < text.size()) {
    std::size_t e = text.find(' ', b);
    if (e == std::string::npos) e = text.size();
    const std::string word = text.substr(b, e - b);
    b = e + 1;
    if (word.empty()) continue;
    if (!line_empty && column + 1 + word.size() > width) {
      out += '\n' + std::string(indent, ' ');
      column = indent;
      line_empty = true;
    }
    if (!line_empty) {
      out += ' ';
      ++column;
    }
    out += word;
    column += word.size();
    line_empty = false;
  }
  return out;
}

}  // namespace detail

/// `text` as a finite real number; a usage_error naming `flag` otherwise.
inline double real(const std::string& flag, const std::string& text) {
  if (detail::decimal(text)) {
    errno = 0;
    char* end = nullptr;
    const double x = std::strtod(text.c_str(), &end);
    if (end == text.c_str() + text.size() && std::isfinite(x)) return x;
  }
  usage(flag + " needs a finite number, got '" + text + "'");
}

/// `text` as an integer in [lo, hi]; a usage_error naming `flag` otherwise.
template <class T>
T integer(const std::string& flag, const std::string& text, T lo = std::numeric_limits<T>::min(),
          T hi = std::numeric_limits<T>::max()) {
  static_assert(std::is_integral_v<T> && sizeof(T) <= sizeof(std::int64_t), "an integer type");
  const auto fail = [&]() {
    usage(flag + " needs an integer in [" + std::to_string(lo) + ", " + std::to_string(hi) +
          "], got '" + text + "'");
  };
  std::size_t i = 0;
  const bool negative = !text.empty() && text[0] == '-';
  if (!text.empty() && (text[0] == '-' || text[0] == '+')) i = 1;
  if (i == text.size()) fail();
  std::uint64_t magnitude = 0;
  constexpr std::uint64_t max64 = std::numeric_limits<std::uint64_t>::max();
  for (; i < text.size(); ++i) {
    if (!detail::digit(text[i])) fail();
    const auto d = static_cast<std::uint64_t>(text[i] - '0');
    if (magnitude > (max64 - d) / 10) fail();
    magnitude = 10 * magnitude + d;
  }
  if constexpr (std::is_signed_v<T>) {
    constexpr auto max_signed =
        static_cast<std::uint64_t>(std::numeric_limits<std::int64_t>::max());
    if (magnitude > max_signed + (negative ? 1 : 0)) fail();
    const std::int64_t v = !negative        ? static_cast<std::int64_t>(magnitude)
                           : magnitude == 0 ? 0
                                            : -static_cast<std::int64_t>(magnitude - 1) - 1;
    if (v < static_cast<std::int64_t>(lo) || v > static_cast<std::int64_t>(hi)) fail();
    return static_cast<T>(v);
  } else {
    if (negative && magnitude != 0) fail();
    if (magnitude < static_cast<std::uint64_t>(lo) || magnitude > static_cast<std::uint64_t>(hi))
      fail();
    return static_cast<T>(magnitude);
  }
}

/// Options declared with the variables they set, parsed from a command line, described by
/// help(). A value follows its option as the next argument or after '=' (`--k 5`, `--k=5`);
/// an option other than a repeatable one may be given once; there are no positional arguments.
class Parser {
 public:
  struct Option {
    std::string name, metavar, help, shown_default;
    bool takes_value = true, repeatable = false;
    std::function<void(const std::string&)> set;
    /// The default shown in the usage text instead of the variable's value.
    Option& default_text(std::string text) {
      shown_default = std::move(text);
      return *this;
    }
  };

  /// `tool` heads the usage line; `about` is printed under it.
  Parser(std::string tool, std::string about) : tool_(std::move(tool)), about_(std::move(about)) {}

  /// The usage line after "usage: TOOL " (default: every option in brackets).
  void synopsis(std::string text) { synopsis_ = std::move(text); }

  /// A flag that sets `target` to true (shown default: off).
  Option& flag(std::string name, bool& target, std::string help) {
    return flag(std::move(name), std::move(help), [&target] { target = true; });
  }
  /// A flag that runs `action` (shown default: off).
  Option& flag(std::string name, std::string help, std::function<void()> action) {
    Option& o = add(std::move(name), "", std::move(help), "off");
    o.takes_value = false;
    o.set = [action = std::move(action)](const std::string&) { action(); };
    return o;
  }
  /// Any text (shown default: the value, or "none" when empty).
  Option& text(std::string name, std::string metavar, std::string& target, std::string help) {
    Option& o =
        add(std::move(name), std::move(metavar), std::move(help), target.empty() ? "none" : target);
    o.set = [&target](const std::string& v) { target = v; };
    return o;
  }
  /// Texts appended to `target`, one per use of the option.
  Option& texts(std::string name, std::string metavar, std::vector<std::string>& target,
                std::string help) {
    Option& o = add(std::move(name), std::move(metavar), std::move(help), "none");
    o.repeatable = true;
    o.set = [&target](const std::string& v) { target.push_back(v); };
    return o;
  }
  /// A finite real number (cli::real).
  Option& number(std::string name, std::string metavar, double& target, std::string help) {
    Option& o = add(std::move(name), std::move(metavar), std::move(help), detail::shortest(target));
    o.set = [&target, flag = o.name](const std::string& v) { target = real(flag, v); };
    return o;
  }
  /// An integer in [lo, hi] (cli::integer).
  template <class T>
  Option& integer(std::string name, std::string metavar, T& target, std::string help,
                  T lo = std::numeric_limits<T>::min(), T hi = std::numeric_limits<T>::max()) {
    Option& o = add(std::move(name), std::move(metavar), std::move(help), std::to_string(target));
    o.set = [&target, flag = o.name, lo, hi](const std::string& v) {
      target = cli::integer<T>(flag, v, lo, hi);
    };
    return o;
  }
  /// One of `names`.
  Option& choice(std::string name, std::string& target, const std::vector<std::string>& names,
                 std::string help) {
    std::vector<std::pair<std::string, std::string>> values;
    for (const std::string& n : names) values.emplace_back(n, n);
    return choice(std::move(name), target, std::move(values), std::move(help));
  }
  /// One of the names of `values`, setting `target` to the value paired with it.
  template <class T>
  Option& choice(std::string name, T& target, std::vector<std::pair<std::string, T>> values,
                 std::string help) {
    std::string metavar, shown = "none";
    for (const auto& [n, v] : values) {
      metavar += (metavar.empty() ? "" : "|") + n;
      if (v == target) shown = n;
    }
    Option& o = add(std::move(name), metavar, std::move(help), shown);
    o.set = [&target, flag = o.name, values = std::move(values)](const std::string& v) {
      std::string names;
      for (std::size_t i = 0; i < values.size(); ++i) {
        if (values[i].first == v) {
          target = values[i].second;
          return;
        }
        names += (i == 0 ? "" : i + 1 == values.size() ? " or " : ", ") + values[i].first;
      }
      usage(flag + " must be " + names + ", got '" + v + "'");
    };
    return o;
  }

  /// Parses the arguments after the program name into the variables; false when --help or -h
  /// came (the arguments after it are not read). Throws usage_error.
  bool parse(const std::vector<std::string>& args) {
    std::vector<std::size_t> seen(options_.size(), 0);
    for (std::size_t i = 0; i < args.size(); ++i) {
      const std::string& arg = args[i];
      if (arg == "--help" || arg == "-h") return false;
      if (arg.size() < 2 || arg[0] != '-') usage("unexpected argument '" + arg + "'");
      const std::size_t eq = arg.rfind("--", 0) == 0 ? arg.find('=') : std::string::npos;
      const std::string name = arg.substr(0, eq);
      std::size_t k = 0;
      while (k < options_.size() && options_[k].name != name) ++k;
      if (k == options_.size()) usage("unknown option " + name);
      const Option& o = options_[k];
      if (++seen[k] > 1 && !o.repeatable) usage(name + " given more than once");
      if (!o.takes_value) {
        if (eq != std::string::npos) usage(name + " takes no value");
        o.set(std::string());
      } else if (eq != std::string::npos) {
        o.set(arg.substr(eq + 1));
      } else {
        if (i + 1 == args.size()) usage(name + " needs a value (" + o.metavar + ")");
        o.set(args[++i]);
      }
    }
    return true;
  }

  /// The usage line, the description and every option with its default.
  std::string help() const {
    constexpr std::size_t width = 92, column = 24;
    const std::string head = "usage: " + tool_ + " ";
    std::string synopsis = synopsis_;
    if (synopsis.empty()) {
      for (const Option& o : options_) synopsis += "[" + label(o) + "] ";
      synopsis += "[--help]";
    }
    std::string out = head;
    // The synopsis breaks at spaces outside brackets only.
    std::size_t col = head.size();
    int depth = 0;
    std::string token;
    const auto put = [&](const std::string& t) {
      if (t.empty()) return;
      if (col > head.size() && col + 1 + t.size() > width) {
        out += '\n' + std::string(head.size(), ' ');
        col = head.size();
      } else if (col > head.size()) {
        out += ' ';
        ++col;
      }
      out += t;
      col += t.size();
    };
    for (char c : synopsis) {
      depth += (c == '[') - (c == ']');
      if (c == ' ' && depth == 0) {
        put(token);
        token.clear();
      } else {
        token += c;
      }
    }
    put(token);
    out += '\n' + detail::wrap(about_, 0, 0, width) + '\n';
    const auto line = [&](const std::string& lab, const std::string& text) {
      std::string l = "  " + lab;
      if (l.size() + 2 > column)
        l += '\n' + std::string(column, ' ');
      else
        l += std::string(column - l.size(), ' ');
      out += l + detail::wrap(text, column, column, width) + '\n';
    };
    for (const Option& o : options_) {
      std::string text = o.help;
      if (!o.shown_default.empty()) text += " (default " + o.shown_default + ")";
      line(label(o), text);
    }
    line("--help, -h", "this text");
    return out;
  }

 private:
  static std::string label(const Option& o) {
    return o.metavar.empty() ? o.name : o.name + " " + o.metavar;
  }
  Option& add(std::string name, std::string metavar, std::string help, std::string shown) {
    Option o;
    o.name = std::move(name);
    o.metavar = std::move(metavar);
    o.help = std::move(help);
    o.shown_default = std::move(shown);
    options_.push_back(std::move(o));
    return options_.back();
  }

  std::string tool_, about_, synopsis_;
  std::vector<Option> options_;
};

/// `Args` set from `argv` by the options that `declare(Args&)` returns as a Parser; after
/// --help or -h, default `Args` with `help` set. Throws usage_error.
template <class Args, class Declare>
Args parse_args(const std::vector<std::string>& argv, Declare&& declare) {
  Args a;
  if (declare(a).parse(argv)) return a;
  Args defaults;
  defaults.help = true;
  return defaults;
}

/// The usage text of the options that `declare(Args&)` declares, with the defaults of `Args`.
template <class Args, class Declare>
std::string usage_of(Declare&& declare) {
  Args defaults;
  return declare(defaults).help();
}

/// The arguments after the program name.
inline std::vector<std::string> arguments(int argc, char** argv) {
  return argc > 1 ? std::vector<std::string>(argv + 1, argv + argc) : std::vector<std::string>();
}

/// `s` with line breaks turned into spaces.
inline std::string one_line(std::string s) {
  for (char& c : s)
    if (c == '\n' || c == '\r') c = ' ';
  return s;
}

/// Prints "TOOL: usage: REASON (--help for the options)" on stderr; returns 2.
inline int usage_failure(const char* tool, const std::exception& e) {
  std::fprintf(stderr, "%s: usage: %s (--help for the options)\n", tool,
               one_line(e.what()).c_str());
  return 2;
}

/// Prints "TOOL: error: REASON" on stderr; returns 1.
inline int failure(const char* tool, const std::exception& e) {
  std::fprintf(stderr, "%s: error: %s\n", tool, one_line(e.what()).c_str());
  return 1;
}

}  // namespace cli
