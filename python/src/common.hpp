#pragma once
/// \file common.hpp
/// What the bindings share: arrays in (Eigen maps over the caller's buffers), arrays out
/// (numpy arrays owning the C++ results), keyword parameters read from one table per
/// parameter struct, and the translation of rvloss's errors.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <Eigen/Core>
#include <atomic>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <rvloss/errors.hpp>
#include <rvloss/options.hpp>
#include <rvloss/result.hpp>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace rvloss::python {

namespace nb = nanobind;

// ---------------------------------------------------------------------------------- errors

/// Raises TypeError "name: what".
[[noreturn]] inline void type_error(const std::string& name, const std::string& what) {
  throw nb::type_error((name + ": " + what).c_str());
}

/// Raises ValueError "name: what".
[[noreturn]] inline void value_error(const std::string& name, const std::string& what) {
  throw nb::value_error((name + ": " + what).c_str());
}

/// C++ argument name -> Python argument name of one binding ("P0" -> "p0").
using Names = std::initializer_list<std::pair<const char*, const char*>>;

/// `text` with every whole-word occurrence of a C++ name replaced by its Python name.
std::string rename(std::string text, Names names);

/// Runs `f`, turning rvloss::invalid_argument into ValueError
/// whose message starts with the Python name of the argument.
template <class F>
auto translate(Names names, F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const rvloss::invalid_argument& e) {
    throw nb::value_error(rename(e.what(), names).c_str());
  }
}

// ---------------------------------------------------------------------------------- arrays in

/// Any array the caller passed (numpy, torch CPU tensor, anything with DLPack or the buffer
/// protocol), kept alive while its memory is read.
using Array = nb::ndarray<nb::ro>;

/// Imports `obj` or raises TypeError naming `name`.
Array import_array(nb::handle obj, const char* name);

/// "float32", "int64", ... of an array.
std::string dtype_name(const Array& a);

/// Number of inputs copied so far (strided clouds, labels of another dtype or layout): a debug
/// hook of the zero-copy tests.
extern std::atomic<std::int64_t> input_copies;

/// Eigen view of an (N, 3) cloud: any storage order, strides in elements.
template <class S>
using CloudMap = Eigen::Map<const Eigen::Matrix<S, Eigen::Dynamic, 3, Eigen::RowMajor>,
                            Eigen::Unaligned, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>>;

/// An (N, 3) float32/float64 cloud. C- or F-contiguous input is read in place; any other
/// layout is copied once into C order.
template <class S>
class Cloud {
 public:
  Cloud(const Cloud&) = delete;
  Cloud& operator=(const Cloud&) = delete;
  explicit Cloud(const Array& a) : array_(a) {
    const auto n = static_cast<Eigen::Index>(a.shape(0));
    const S* data = static_cast<const S*>(a.data());
    Eigen::Index outer = a.stride(0), inner = a.stride(1);
    const bool c_order = (n <= 1 || outer == 3) && inner == 1;
    const bool f_order = outer == 1 && (n <= 1 || inner == n);
    const bool aligned = reinterpret_cast<std::uintptr_t>(data) % alignof(S) == 0;
    if (!(c_order || f_order) || !aligned) {
      copy_.resize(static_cast<std::size_t>(n) * 3);
      for (Eigen::Index i = 0; i < n; ++i)
        for (Eigen::Index j = 0; j < 3; ++j)
          copy_[static_cast<std::size_t>(3 * i + j)] = read(a, i, j);
      data = copy_.data();
      outer = 3;
      inner = 1;
      ++input_copies;
    }
    map_.emplace(data, n, 3, Eigen::Stride<Eigen::Dynamic, Eigen::Dynamic>(outer, inner));
  }
  const CloudMap<S>& map() const { return *map_; }
  Eigen::Index rows() const { return map_->rows(); }

 private:
  static S read(const Array& a, Eigen::Index i, Eigen::Index j) {
    const auto* base = static_cast<const unsigned char*>(a.data());
    const std::int64_t offset =
        (i * a.stride(0) + j * a.stride(1)) * static_cast<int64_t>(sizeof(S));
    S v;
    std::memcpy(&v, base + offset, sizeof(S));
    return v;
  }
  Array array_;
  std::vector<S> copy_;
  std::optional<CloudMap<S>> map_;
};

/// Checks that `a` is an (N, 3) float32/float64 array on the CPU (TypeError naming `name`);
/// returns 4 or 8, the bytes of its floats.
int cloud_bytes(const Array& a, const char* name);

/// 1-D integer labels as int32: an int32 contiguous input is read in place, any other integer
/// dtype or layout is converted once (values must fit in int32). Float raises TypeError, and
/// so does bool unless `allow_bool` (a mask, read as 0/1).
class Labels {
 public:
  Labels(nb::handle obj, const char* name, bool allow_bool = false);
  Labels(const Labels&) = delete;
  Labels& operator=(const Labels&) = delete;
  Eigen::Map<const Eigen::VectorXi> map() const {
    return {data_, static_cast<Eigen::Index>(size_)};
  }

 private:
  Array array_;
  Eigen::VectorXi copy_;
  const int* data_ = nullptr;
  std::size_t size_ = 0;
};

// ---------------------------------------------------------------------------------- arrays out

/// Numpy array owning the Eigen matrix or vector `m` (moved, not copied): (rows, cols) in the
/// matrix's storage order, or (rows,) for a vector.
template <class M>
nb::object to_numpy(M&& m) {
  using Mat = std::decay_t<M>;
  using S = typename Mat::Scalar;
  auto owned = std::make_unique<Mat>(std::forward<M>(m));
  Mat* p = owned.get();
  nb::capsule owner(p, [](void* q) noexcept { delete static_cast<Mat*>(q); });
  owned.release();
  // A stand-in pointer for empty results, so that the array has a valid base address.
  static S empty{};
  S* data = p->size() ? p->data() : &empty;
  if constexpr (Mat::ColsAtCompileTime == 1) {
    const std::size_t shape[1] = {static_cast<std::size_t>(p->rows())};
    return nb::ndarray<nb::numpy, S>(data, 1, shape, owner).cast();
  } else {
    const std::size_t shape[2] = {static_cast<std::size_t>(p->rows()),
                                  static_cast<std::size_t>(p->cols())};
    const std::int64_t strides[2] = {Mat::IsRowMajor ? p->cols() : 1,
                                     Mat::IsRowMajor ? 1 : p->rows()};
    return nb::ndarray<nb::numpy, S>(data, 2, shape, owner, strides).cast();
  }
}

// ---------------------------------------------------------------------------------- parameters

/// Names for the values of an enum parameter: {{"eom", ClusterSelection::eom}, ...}.
template <class E>
using Choices = std::initializer_list<std::pair<const char*, E>>;

/// Marks a table field whose keyword also takes None, meaning the struct's default.
struct NoneIsDefault {};

/// One keyword parameter as the signature and docstring show it.
struct ParamInfo {
  std::string name, type, default_repr, doc;
};

namespace detail {

template <class T>
std::string type_name() {
  if constexpr (std::is_same_v<T, bool>) return "bool";
  if constexpr (std::is_integral_v<T>) return "int";
  return "float";
}

inline std::string type_of(nb::handle value) {
  return nb::type_name(value.type()).c_str();
}

/// `value` as a T (bool: True/False or numpy.bool_; int: anything with __index__ but bool;
/// float: any real number but bool), or TypeError/ValueError naming `name`.
template <class T>
T cast_value(nb::handle value, const char* name) {
  const std::string type = type_of(value);
  const bool is_bool = nb::isinstance<nb::bool_>(value) || type == "numpy.bool_";
  if constexpr (std::is_same_v<T, bool>) {
    if (!is_bool) type_error(name, "expected a bool, got " + type);
    return PyObject_IsTrue(value.ptr()) == 1;
  } else if constexpr (std::is_integral_v<T>) {
    if (is_bool || !nb::hasattr(value, "__index__"))
      type_error(name, "expected an int, got " + type);
    long long v = 0;
    bool fits = nb::try_cast(nb::int_(nb::borrow(value)), v);
    if constexpr (std::is_unsigned_v<T>)
      fits = fits && v >= 0 && static_cast<unsigned long long>(v) <= std::numeric_limits<T>::max();
    else
      fits = fits && v >= std::numeric_limits<T>::min() && v <= std::numeric_limits<T>::max();
    if (!fits)
      value_error(name, std::string(std::is_unsigned_v<T> ? "must be a non-negative 64-bit int"
                                                          : "must fit in a 32-bit int") +
                            ", got " + nb::repr(value).c_str());
    return static_cast<T>(v);
  } else {
    if (is_bool || !(nb::hasattr(value, "__float__") || nb::hasattr(value, "__index__")))
      type_error(name, "expected a float, got " + type);
    return static_cast<T>(nb::cast<double>(nb::float_(nb::borrow(value))));
  }
}

template <class E>
E cast_choice(nb::handle value, const char* name,
              const std::vector<std::pair<const char*, E>>& choices) {
  std::string names;
  for (const auto& c : choices) names += (names.empty() ? "'" : ", '") + std::string(c.first) + "'";
  if (!nb::isinstance<nb::str>(value)) type_error(name, "expected one of " + names);
  const std::string s = nb::cast<std::string>(value);
  for (const auto& c : choices)
    if (s == c.first) return c.second;
  value_error(name, "expected one of " + names + ", got '" + s + "'");
}

}  // namespace detail

/// Reads keyword arguments into a parameter struct `P` whose fields a table lists:
///
///   template <class F> void table(F&& f) {
///     f("voting_step", &Options::voting_step, "doc");                       // float/int/bool
///     f("method", &Params::method, "doc", Choices<Method>{{"a", Method::a}}); // enum <- str
///     f("min_samples", &Params::min_samples, "doc", NoneIsDefault{});       // None: default
///   }
///
/// Adding a field to the table adds the keyword to every binding that uses it, with its type,
/// default (from a default-constructed `P`) and doc in the signature and docstring.
template <class P>
class ParamTable {
 public:
  template <class Table>
  explicit ParamTable(Table table) {
    const P defaults{};
    table([&](const char* name, auto member, const char* doc, auto... extra) {
      using T = std::remove_cv_t<std::remove_reference_t<decltype(defaults.*member)>>;
      static_assert(sizeof...(extra) <= 1, "one Choices list or NoneIsDefault at most");
      ParamInfo info{name, "", "", doc};
      if constexpr ((std::is_same_v<decltype(extra), NoneIsDefault> || ...)) {
        info.type = detail::type_name<T>() + " | None";
        info.default_repr = "None";
        setters_.push_back([name, member](P& p, nb::handle v) {
          if (!v.is_none()) p.*member = detail::cast_value<T>(v, name);
        });
      } else if constexpr (sizeof...(extra) == 1) {
        const std::vector<std::pair<const char*, T>> list(extra...);
        std::string literal;
        for (const auto& c : list) {
          literal += (literal.empty() ? "'" : ", '") + std::string(c.first) + "'";
          if (c.second == defaults.*member) info.default_repr = "'" + std::string(c.first) + "'";
        }
        info.type = "typing.Literal[" + literal + "]";
        setters_.push_back([name, member, list](P& p, nb::handle v) {
          p.*member = detail::cast_choice<T>(v, name, list);
        });
      } else {
        info.type = detail::type_name<T>();
        info.default_repr = nb::cast<std::string>(nb::repr(nb::cast(defaults.*member)));
        setters_.push_back(
            [name, member](P& p, nb::handle v) { p.*member = detail::cast_value<T>(v, name); });
      }
      info_.push_back(std::move(info));
    });
  }

  /// `base` with the fields named in `kwargs` set; TypeError for an unknown keyword.
  P read(const nb::kwargs& kwargs, const char* function, P base = P{}) const {
    std::size_t used = 0;
    for (std::size_t i = 0; i < info_.size(); ++i) {
      PyObject* v = PyDict_GetItemString(kwargs.ptr(), info_[i].name.c_str());
      if (v) {
        setters_[i](base, nb::handle(v));
        ++used;
      }
    }
    if (used != kwargs.size()) {
      for (auto item : kwargs) {
        const std::string key = nb::cast<std::string>(item.first);
        bool known = false;
        for (const auto& p : info_) known = known || p.name == key;
        if (!known)
          throw nb::type_error(
              (std::string(function) + "() got an unexpected keyword argument '" + key + "'")
                  .c_str());
      }
    }
    return base;
  }

  const std::vector<ParamInfo>& info() const { return info_; }

  /// "name: type = default, ..." for a signature.
  std::string signature() const {
    std::string s;
    for (const auto& p : info_) s += ", " + p.name + ": " + p.type + " = " + p.default_repr;
    return s;
  }

  /// numpy-style "Parameters" entries of the fields.
  std::string doc() const {
    std::string s;
    for (const auto& p : info_) {
      const std::string type = p.type.rfind("typing.Literal[", 0) == 0
                                   ? "{" + p.type.substr(15, p.type.size() - 16) + "}"
                                   : p.type;
      s += p.name + " : " + type + ", default " + p.default_repr + "\n    " + p.doc + "\n";
    }
    return s;
  }

 private:
  std::vector<ParamInfo> info_;
  std::vector<std::function<void(P&, nb::handle)>> setters_;
};

/// The keyword options of compute(), refine() and Workspace, one line per rvloss::Options field.
const ParamTable<rvloss::Options>& options_table();

/// A string kept for the life of the module (nanobind keeps pointers to signatures and docs).
const char* keep(std::string s);

/// The timings of a call as a dict of seconds (and the count of NN searches).
nb::dict timings_dict(const rvloss::Timings& t);

}  // namespace rvloss::python
