#pragma once
/// \file options_schema.hpp
/// The schema of an options struct: one row per field with its name, member, range and one-line
/// doc (the default is the field's own initializer). Every face reads it: the checks of
/// rvloss::check_fields(), the keyword options of the Python extension (rvloss.compute(),
/// rvloss.torch, rvloss.options_schema()), command lines (rvloss::set_option()) and usage
/// texts (rvloss::options_help()). A new option is one row of Schema<Options>.
///
///   rvloss::Options opt;
///   rvloss::set_option(opt, "voting_step", "0.02");   // parsed, range-checked, by name
///   rvloss::for_each_field<rvloss::Options>([&](const auto& f) {
///     std::cout << f.name << " = " << rvloss::value_text(f, opt.*f.member) << "\n";
///   });

#include <cerrno>
#include <charconv>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <limits>
#include <string>
#include <tuple>
#include <type_traits>

#include "rvloss/errors.hpp"
#include "rvloss/options.hpp"

namespace rvloss {

/// The kind of an option's value: a real (double), an integer (int, std::size_t or
/// std::uint64_t), a bool, or one of named choices (an enum).
enum class OptionKind { real, integer, boolean, choice };

/// Allowed values of a numeric option: min <= v (min < v if min_open), v <= max (v < max if
/// max_open), and v finite if `finite`. NaN is never allowed.
struct Range {
  double min = -std::numeric_limits<double>::infinity();
  bool min_open = false;
  double max = std::numeric_limits<double>::infinity();
  bool max_open = false;
  bool finite = false;
  const char* max_text = nullptr;  ///< how messages write `max` ("pi"); nullptr: the number
};

/// Any value but NaN.
constexpr Range any_value() {
  return {};
}
/// Any finite value.
constexpr Range finite_value() {
  return {-std::numeric_limits<double>::infinity(),
          false,
          std::numeric_limits<double>::infinity(),
          false,
          true,
          nullptr};
}
/// v >= lo (and finite with `finite`).
constexpr Range at_least(double lo, bool finite = false) {
  return {lo, false, std::numeric_limits<double>::infinity(), false, finite, nullptr};
}
/// v > lo (and finite with `finite`).
constexpr Range above(double lo, bool finite = false) {
  return {lo, true, std::numeric_limits<double>::infinity(), false, finite, nullptr};
}
/// lo < v <= hi, finite; messages write hi as `hi_text`.
constexpr Range above_up_to(double lo, double hi, const char* hi_text) {
  return {lo, true, hi, false, true, hi_text};
}

/// A named value of an enum option.
template <class E>
struct Choice {
  const char* name;
  E value;
};

/// One row of a schema: option `name` is `member` of `Struct`, with its allowed values (`range`
/// for numbers, `choices` for enums) and a one-line doc. With `zero_is_unset` the value 0 means
/// "not set" (Python's None, e.g. HdbscanOptions::min_samples): a value given explicitly must be
/// in `range` and non-zero.
template <class Struct, class T>
struct Field {
  using struct_type = Struct;
  using value_type = T;
  /// Pointer to the field (an alias: nvcc's host pass parenthesises `T Struct::*member`).
  using member_pointer = T Struct::*;
  const char* name;
  member_pointer member;
  Range range;
  const char* doc;
  const Choice<T>* choices = nullptr;
  std::size_t num_choices = 0;
  bool zero_is_unset = false;

  static constexpr OptionKind kind = std::is_same<T, bool>::value       ? OptionKind::boolean
                                     : std::is_enum<T>::value           ? OptionKind::choice
                                     : std::is_floating_point<T>::value ? OptionKind::real
                                                                        : OptionKind::integer;
  static_assert(std::is_same<T, bool>::value || std::is_enum<T>::value ||
                    std::is_same<T, double>::value || std::is_same<T, int>::value ||
                    std::is_same<T, std::size_t>::value || std::is_same<T, std::uint64_t>::value,
                "schema fields are bool, enum, double, int, std::size_t or std::uint64_t");
};

/// A numeric or bool row.
template <class S, class T>
constexpr Field<S, T> field(const char* name, T S::*member, Range range, const char* doc,
                            bool zero_is_unset = false) {
  return {name, member, range, doc, nullptr, 0, zero_is_unset};
}

/// An enum row: its values are `choices`.
template <class S, class E, std::size_t N>
constexpr Field<S, E> field(const char* name, E S::*member, const Choice<E> (&choices)[N],
                            const char* doc) {
  return {name, member, Range{}, doc, choices, N, false};
}

/// The schema of an options struct: `static constexpr auto fields`, a std::tuple of Field rows
/// in the order faces list them. Specialised for Options (here) and HdbscanOptions
/// (cluster/hdbscan_schema.hpp).
template <class Struct>
struct Schema;

/// Calls `f(row)` for every row of Schema<Struct>, in order.
template <class Struct, class F>
constexpr void for_each_field(F&& f) {
  std::apply([&](const auto&... row) { (f(row), ...); }, Schema<Struct>::fields);
}

/// Number of rows of Schema<Struct>.
template <class Struct>
constexpr std::size_t num_fields() {
  return std::tuple_size<std::decay_t<decltype(Schema<Struct>::fields)>>::value;
}

inline constexpr Choice<Selection> kSelectionChoices[] = {{"votes", Selection::votes},
                                                          {"consistency", Selection::consistency}};
inline constexpr Choice<RigidModel> kRigidModelChoices[] = {
    {"translation", RigidModel::translation}, {"se2", RigidModel::se2}};

/// The options of compute(), refine() and Workspace; defaults are Options{}'s (the paper's).
template <>
struct Schema<Options> {
  static constexpr auto fields = std::make_tuple(
      field("voting_step", &Options::voting_step, above(0, true),
            "Bin size delta of the vote, metres."),
      field("k", &Options::k, at_least(1), "Stage-1 candidates per cluster."),
      field("bidirectional", &Options::bidirectional, any_value(),
            "Add the backward term P1 -> P0."),
      field("rigid_weight", &Options::rigid_weight, at_least(0, true),
            "Weight w_r of the rigid terms mean |T'' - F|."),
      field("free_weight", &Options::free_weight, at_least(0, true),
            "Weight w_f of the free-form terms mean |F'' - F|."),
      field("selection", &Options::selection, kSelectionChoices,
            "Rigid-flow selection: 'votes' (the paper's stage-2 vote) or 'consistency' "
            "(docs/semantics.md, Beyond the paper)."),
      field("rigid_model", &Options::rigid_model, kRigidModelChoices,
            "Rigid motion of a cluster: 'translation' (the paper's) or 'se2' (translation + "
            "yaw)."),
      field("yaw_step", &Options::yaw_step, above_up_to(0, 3.141592653589793, "pi"),
            "se2: yaw bin, radians."),
      field("se2_gate", &Options::se2_gate, above(0, true),
            "se2: inlier radius of the yaw fit, metres."),
      field("se2_iterations", &Options::se2_iterations, at_least(1),
            "se2: most fit updates per cluster."),
      field("num_threads", &Options::num_threads, at_least(0),
            "Worker threads, 0 = all cores; results do not depend on it."),
      field("max_votes", &Options::max_votes, at_least(0),
            "Most stage-2 votes (cluster size x candidates, summed) of one runoff vote, about 12 "
            "bytes each; a call that needs more fails naming k before it allocates them."));
};

namespace detail {

/// The shortest text that reads back as `v`.
inline std::string number_text(double v) {
  char buf[32];
  const auto r = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, r.ptr);
}

/// "> 0", ">= 1", "in (0, pi]": the allowed values of `r`.
inline std::string range_text(const Range& r) {
  const bool has_min = r.min > -std::numeric_limits<double>::infinity();
  const bool has_max = r.max < std::numeric_limits<double>::infinity();
  const std::string hi = r.max_text ? r.max_text : number_text(r.max);
  if (has_min && has_max)
    return std::string("in ") + (r.min_open ? "(" : "[") + number_text(r.min) + ", " + hi +
           (r.max_open ? ")" : "]");
  if (has_min) return std::string(r.min_open ? "> " : ">= ") + number_text(r.min);
  if (has_max) return std::string(r.max_open ? "< " : "<= ") + hi;
  return "not NaN";
}

inline bool in_range(const Range& r, double v) {
  if (std::isnan(v) || (r.finite && !std::isfinite(v))) return false;
  return (r.min_open ? v > r.min : v >= r.min) && (r.max_open ? v < r.max : v <= r.max);
}

}  // namespace detail

/// What the values of row `f` must be, as messages say it: "finite and > 0", ">= 1",
/// "votes or consistency", "true or false".
template <class S, class T>
std::string requirement(const Field<S, T>& f) {
  using Row = Field<S, T>;
  if constexpr (Row::kind == OptionKind::boolean) {
    return "true or false";
  } else if constexpr (Row::kind == OptionKind::choice) {
    std::string s;
    for (std::size_t i = 0; i < f.num_choices; ++i)
      s += std::string(i == 0 ? "" : i + 1 == f.num_choices ? " or " : ", ") + f.choices[i].name;
    return s;
  } else {
    const std::string r = detail::range_text(f.range);
    if (f.zero_is_unset && f.range.min == 0 && !f.range.min_open) return ">= 1 (0 = unset)";
    if (f.range.finite && r == "not NaN") return "finite";
    return (f.range.finite ? "finite and " : "") + r;
  }
}

/// `v` as messages and usage texts write it: a number, true/false, or the choice's name.
template <class S, class T>
std::string value_text(const Field<S, T>& f, const T& v) {
  using Row = Field<S, T>;
  if constexpr (Row::kind == OptionKind::boolean) {
    return v ? "true" : "false";
  } else if constexpr (Row::kind == OptionKind::choice) {
    for (std::size_t i = 0; i < f.num_choices; ++i)
      if (f.choices[i].value == v) return f.choices[i].name;
    return std::to_string(static_cast<long long>(v));
  } else if constexpr (Row::kind == OptionKind::real) {
    return detail::number_text(v);
  } else {
    return std::to_string(v);
  }
}

/// Whether `v` is an allowed value of row `f` (0 is allowed where it means unset).
template <class S, class T>
bool allowed(const Field<S, T>& f, const T& v) {
  using Row = Field<S, T>;
  if constexpr (Row::kind == OptionKind::boolean) {
    return true;
  } else if constexpr (Row::kind == OptionKind::choice) {
    for (std::size_t i = 0; i < f.num_choices; ++i)
      if (f.choices[i].value == v) return true;
    return false;
  } else {
    return detail::in_range(f.range, static_cast<double>(v));
  }
}

/// Throws rvloss::invalid_argument(f.name) "must be <requirement>, got <v>" unless allowed.
template <class S, class T>
void check_field(const Field<S, T>& f, const T& v) {
  if (!allowed(f, v)) detail::fail(f.name, "must be ", requirement(f), ", got ", value_text(f, v));
}

/// Checks every field of `s` against Schema<Struct>; throws rvloss::invalid_argument naming the
/// first field out of its range.
template <class Struct>
void check_fields(const Struct& s) {
  for_each_field<Struct>([&](const auto& f) { check_field(f, s.*f.member); });
}

namespace detail {

template <class S, class T>
T parse_field(const Field<S, T>& f, const std::string& text) {
  using Row = Field<S, T>;
  const auto bad = [&](const char* what) -> T {
    fail(f.name, "expected ", what, ", got '", text, "'");
  };
  if constexpr (Row::kind == OptionKind::boolean) {
    if (text == "true" || text == "1") return true;
    if (text == "false" || text == "0") return false;
    return bad("true or false");
  } else if constexpr (Row::kind == OptionKind::choice) {
    for (std::size_t i = 0; i < f.num_choices; ++i)
      if (text == f.choices[i].name) return f.choices[i].value;
    fail(f.name, "must be ", requirement(f), ", got '", text, "'");
  } else if constexpr (Row::kind == OptionKind::real) {
    char* end = nullptr;
    errno = 0;
    const double v = text.empty() ? 0 : std::strtod(text.c_str(), &end);
    if (text.empty() || *end != '\0') return bad("a number");
    return v;
  } else {
    char* end = nullptr;
    errno = 0;
    const bool negative = !text.empty() && text[0] == '-';
    if (text.empty() || (std::is_unsigned<T>::value && negative)) return bad("an integer >= 0");
    if constexpr (std::is_unsigned<T>::value) {
      const unsigned long long v = std::strtoull(text.c_str(), &end, 10);
      if (*end != '\0') return bad("an integer");
      if (errno == ERANGE || v > std::numeric_limits<T>::max()) return bad("a 64-bit integer");
      return static_cast<T>(v);
    } else {
      const long long v = std::strtoll(text.c_str(), &end, 10);
      if (*end != '\0') return bad("an integer");
      if (errno == ERANGE || v < std::numeric_limits<T>::min() || v > std::numeric_limits<T>::max())
        return bad("a 32-bit integer");
      return static_cast<T>(v);
    }
  }
}

}  // namespace detail

/// Sets the field called `name` of `s` from its text ("0.02", "se2", "true"), checked against
/// the schema. Returns false if Schema<Struct> has no field `name`; throws
/// rvloss::invalid_argument(name) for a text that is not an allowed value.
template <class Struct>
bool set_option(Struct& s, const std::string& name, const std::string& text) {
  bool found = false;
  for_each_field<Struct>([&](const auto& f) {
    if (found || name != f.name) return;
    found = true;
    const auto v = detail::parse_field(f, text);
    check_field(f, v);
    s.*f.member = v;
  });
  return found;
}

/// One line per field: "  name = default  doc (requirement)", defaults from `defaults`.
template <class Struct>
std::string options_help(const Struct& defaults = Struct{}) {
  std::string s;
  for_each_field<Struct>([&](const auto& f) {
    s += std::string("  ") + f.name + " = " + value_text(f, defaults.*f.member) + "  " + f.doc +
         " (" + requirement(f) + ")\n";
  });
  return s;
}

}  // namespace rvloss
