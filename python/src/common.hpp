#pragma once
/// \file common.hpp
/// What the bindings share: arrays in (Eigen maps over the caller's buffers), arrays out
/// (numpy arrays owning the C++ results), keyword parameters read from one table per
/// parameter struct, and the translation of rvloss's errors.

#include <nanobind/nanobind.h>
#include <nanobind/ndarray.h>
#include <nanobind/stl/string.h>

#include <Eigen/Core>
#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <rvloss/errors.hpp>
#include <rvloss/options.hpp>
#include <rvloss/options_schema.hpp>
#include <rvloss/result.hpp>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

namespace rvloss::python {

namespace nb = nanobind;

// ---------------------------------------------------------------------------------- errors

/// Raises `type` (a Python exception class) with message "name: what" and its `argument`
/// attribute set to `name`.
[[noreturn]] inline void raise_named(PyObject* type, const std::string& name,
                                     const std::string& what) {
  nb::object err = nb::steal(PyObject_CallFunction(type, "s", (name + ": " + what).c_str()));
  if (!err.is_valid()) throw nb::python_error();
  nb::setattr(err, "argument", nb::str(name.c_str()));
  PyErr_SetObject(type, err.ptr());
  throw nb::python_error();
}

/// Raises TypeError "name: what" (its `argument` attribute is `name`).
[[noreturn]] inline void type_error(const std::string& name, const std::string& what) {
  raise_named(PyExc_TypeError, name, what);
}

/// Raises ValueError "name: what" (its `argument` attribute is `name`).
[[noreturn]] inline void value_error(const std::string& name, const std::string& what) {
  raise_named(PyExc_ValueError, name, what);
}

/// Runs `f`, turning rvloss::invalid_argument into ValueError with the core's message (it
/// names the argument by its C++ name: P0, P1, F0, c0, c1, k, ...) and `argument` attribute.
template <class F>
auto translate(F&& f) -> decltype(f()) {
  try {
    return f();
  } catch (const rvloss::invalid_argument& e) {
    const std::string what = e.what(), arg = e.argument();
    raise_named(PyExc_ValueError, arg, what.substr(std::min(what.size(), arg.size() + 2)));
  }
}

/// Throws rvloss::invalid_argument naming the clouds unless `loss` is finite: the inputs were
/// checked finite before the call, so a NaN means they were written to while it ran.
inline void check_finite_loss(double loss) {
  if (!std::isfinite(loss))
    throw rvloss::invalid_argument(
        "P0, P1, F0",
        "the loss is not finite: the inputs were modified during the call (they "
        "must not be written to until it returns)");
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

/// One keyword parameter as the signature and docstring show it.
struct ParamInfo {
  std::string name, type, default_repr, doc;
};

namespace detail {

/// "float", "numpy.bool_", "torch.Tensor": the type of `value` as messages name it.
inline std::string type_of(nb::handle value) {
  const nb::handle t = value.type();
  std::string name = nb::type_name(t).c_str();
  if (name.find('.') == std::string::npos && nb::hasattr(t, "__module__")) {
    const std::string module = nb::str(nb::getattr(t, "__module__")).c_str();
    if (module != "builtins") name = module + "." + name;
  }
  return name;
}

/// ", an array of shape (2,)" for an array-like with dimensions, "" otherwise.
inline bool has_dimensions(nb::handle value) {
  if (!nb::hasattr(value, "ndim") || !nb::hasattr(value, "shape")) return false;
  long long ndim = 0;
  return nb::try_cast(nb::getattr(value, "ndim"), ndim) && ndim != 0;
}

inline std::string described(nb::handle value) {
  std::string s = type_of(value);
  if (has_dimensions(value))
    s += " of shape " + std::string(nb::str(nb::getattr(value, "shape")).c_str());
  return s;
}

inline bool is_bool(nb::handle value) {
  if (nb::isinstance<nb::bool_>(value)) return true;
  const std::string t = type_of(value);
  return t == "numpy.bool_" || t == "numpy.bool";
}

/// `value` as a T (bool: True/False or numpy.bool_; int: anything with __index__ but bool;
/// float: any real number but bool; arrays with dimensions are refused), or TypeError /
/// ValueError naming `name`.
template <class T>
T cast_value(nb::handle value, const char* name) {
  const bool b = is_bool(value), dims = has_dimensions(value);
  if constexpr (std::is_same_v<T, bool>) {
    if (!b || dims) type_error(name, "expected a bool, got " + described(value));
    return PyObject_IsTrue(value.ptr()) == 1;
  } else if constexpr (std::is_integral_v<T>) {
    if (b || dims || !nb::hasattr(value, "__index__"))
      type_error(name, "expected an int, got " + described(value));
    PyObject* index = PyNumber_Index(value.ptr());
    int overflow = 0;
    long long v = index ? PyLong_AsLongLongAndOverflow(index, &overflow) : -1;
    Py_XDECREF(index);
    bool fits = !PyErr_Occurred() && overflow == 0;
    PyErr_Clear();
    if constexpr (std::is_unsigned_v<T>)
      fits = fits && v >= 0 && static_cast<unsigned long long>(v) <= std::numeric_limits<T>::max();
    else
      fits = fits && v >= std::numeric_limits<T>::min() && v <= std::numeric_limits<T>::max();
    if (!fits && std::is_unsigned_v<T> && overflow > 0 && index) {
      const unsigned long long u = PyLong_AsUnsignedLongLong(value.ptr());
      fits = !PyErr_Occurred() && u <= std::numeric_limits<T>::max();
      PyErr_Clear();
      if (fits) return static_cast<T>(u);
    }
    if (!fits) {
      std::string text = nb::repr(value).c_str();
      if (text.size() > 40) text = text.substr(0, 20) + "..." + text.substr(text.size() - 10);
      value_error(name, std::string(std::is_unsigned_v<T> ? "must be a non-negative 64-bit int"
                                                          : "must fit in a 32-bit int") +
                            ", got " + text);
    }
    return static_cast<T>(v);
  } else {
    if (b || dims || !(nb::hasattr(value, "__float__") || nb::hasattr(value, "__index__")))
      type_error(name, "expected a float, got " + described(value));
    const double v = PyFloat_AsDouble(value.ptr());
    if (v == -1.0 && PyErr_Occurred()) {
      nb::python_error e;
      value_error(name, "expected a float, got " + described(value) + " (" + e.what() + ")");
    }
    return static_cast<T>(v);
  }
}

/// The Python value of field `f` holding `v`: bool, int, float, the choice's name, or None
/// where 0 means unset.
template <class S, class T>
nb::object to_python(const rvloss::Field<S, T>& f, const T& v) {
  using Row = rvloss::Field<S, T>;
  if constexpr (Row::kind == rvloss::OptionKind::choice) {
    return nb::str(rvloss::value_text(f, v).c_str());
  } else {
    if (f.zero_is_unset && v == 0) return nb::none();
    return nb::cast(v);
  }
}

template <class S, class T>
std::string python_type(const rvloss::Field<S, T>& f) {
  using Row = rvloss::Field<S, T>;
  std::string t;
  if constexpr (Row::kind == rvloss::OptionKind::boolean) t = "bool";
  if constexpr (Row::kind == rvloss::OptionKind::integer) t = "int";
  if constexpr (Row::kind == rvloss::OptionKind::real) t = "float";
  if constexpr (Row::kind == rvloss::OptionKind::choice) {
    t = "typing.Literal[";
    for (std::size_t i = 0; i < f.num_choices; ++i)
      t += std::string(i ? ", '" : "'") + f.choices[i].name + "'";
    t += "]";
  }
  return f.zero_is_unset ? t + " | None" : t;
}

}  // namespace detail

/// Reads keyword arguments into an options struct `P` from its schema (rvloss::Schema<P>,
/// include/rvloss/options_schema.hpp): each row is a keyword with its type, default (from
/// `defaults`), allowed values and doc, in the signature and docstring of every binding that
/// uses the table. A value of the wrong type raises TypeError, one out of its range ValueError,
/// both naming the option ("voting_step: must be finite and > 0, got 0.0").
template <class P>
class ParamTable {
 public:
  explicit ParamTable(const P& defaults = P{}) : defaults_(defaults) {
    rvloss::for_each_field<P>([&](const auto& f) {
      using T = typename std::decay_t<decltype(f)>::value_type;
      using Row = std::decay_t<decltype(f)>;
      constexpr bool numeric =
          Row::kind == rvloss::OptionKind::real || Row::kind == rvloss::OptionKind::integer;
      ParamInfo info{f.name, detail::python_type(f),
                     nb::repr(detail::to_python(f, defaults.*f.member)).c_str(), f.doc};
      if (numeric && !f.zero_is_unset) info.doc += " " + rvloss::requirement(f) + ".";
      const Row row = f;
      setters_.push_back([row](P& p, nb::handle v) {
        if (row.zero_is_unset && v.is_none()) {
          p.*row.member = T{};
          return;
        }
        T x{};
        if constexpr (Row::kind == rvloss::OptionKind::choice) {
          const std::string names = rvloss::requirement(row);
          if (!nb::isinstance<nb::str>(v))
            type_error(row.name, "expected " + names + ", got " + detail::described(v));
          const std::string text = nb::cast<std::string>(v);
          bool found = false;
          for (std::size_t i = 0; i < row.num_choices; ++i)
            if (text == row.choices[i].name) {
              x = row.choices[i].value;
              found = true;
            }
          if (!found) value_error(row.name, "must be " + names + ", got '" + text + "'");
        } else {
          x = detail::cast_value<T>(v, row.name);
        }
        if (!rvloss::allowed(row, x) || (row.zero_is_unset && x == T{})) {
          std::string got = nb::repr(v).c_str();
          if (got.size() > 40) got = got.substr(0, 20) + "..." + got.substr(got.size() - 10);
          value_error(row.name,
                      "must be " + (row.zero_is_unset ? ">= 1 or None" : rvloss::requirement(row)) +
                          ", got " + got);
        }
        p.*row.member = x;
      });
      getters_.push_back([row](const P& p) { return detail::to_python(row, p.*row.member); });
      describe_.push_back([row, defaults](nb::dict& d) {
        d["name"] = row.name;
        d["type"] = detail::python_type(row);
        d["default"] = detail::to_python(row, defaults.*row.member);
        d["doc"] = row.doc;
        d["requirement"] = rvloss::requirement(row);
        nb::object lo = nb::none(), hi = nb::none(), choices = nb::none();
        if constexpr (Row::kind == rvloss::OptionKind::real ||
                      Row::kind == rvloss::OptionKind::integer) {
          if (std::isfinite(row.range.min)) lo = nb::float_(row.range.min);
          if (std::isfinite(row.range.max)) hi = nb::float_(row.range.max);
          if constexpr (Row::kind == rvloss::OptionKind::integer) {
            if (!lo.is_none()) lo = nb::int_(static_cast<long long>(row.range.min));
            if (!hi.is_none()) hi = nb::int_(static_cast<long long>(row.range.max));
          }
        }
        if constexpr (Row::kind == rvloss::OptionKind::choice) {
          nb::list l;
          for (std::size_t i = 0; i < row.num_choices; ++i) l.append(row.choices[i].name);
          choices = nb::tuple(l);
        }
        d["min"] = lo;
        d["min_open"] = row.range.min_open;
        d["max"] = hi;
        d["max_open"] = row.range.max_open;
        d["finite"] = row.range.finite;
        d["choices"] = choices;
        d["none_is_unset"] = row.zero_is_unset;
      });
      info_.push_back(std::move(info));
    });
  }

  /// The defaults with the fields named in `kwargs` set; TypeError for an unknown keyword
  /// ("`function`() got an unexpected keyword argument 'x'").
  P read(const nb::kwargs& kwargs, const char* function) const {
    P base = defaults_;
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

  /// Every field of `p` as {name: Python value}, in schema order.
  nb::dict to_dict(const P& p) const {
    nb::dict d;
    for (std::size_t i = 0; i < info_.size(); ++i) d[info_[i].name.c_str()] = getters_[i](p);
    return d;
  }

  /// The schema as a tuple of dicts (name, type, default, doc, requirement, min, min_open, max,
  /// max_open, finite, choices, none_is_unset).
  nb::tuple schema() const {
    nb::list l;
    for (const auto& f : describe_) {
      nb::dict d;
      f(d);
      l.append(d);
    }
    return nb::tuple(l);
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
  P defaults_;
  std::vector<ParamInfo> info_;
  std::vector<std::function<void(P&, nb::handle)>> setters_;
  std::vector<std::function<nb::object(const P&)>> getters_;
  std::vector<std::function<void(nb::dict&)>> describe_;
};

/// The keyword options of compute(), refine() and Workspace: Schema<Options>.
const ParamTable<rvloss::Options>& options_table();

/// A string kept for the life of the module (nanobind keeps pointers to signatures and docs).
const char* keep(std::string s);

/// The timings of a call as a dict of seconds (and the count of NN searches).
nb::dict timings_dict(const rvloss::Timings& t);

}  // namespace rvloss::python
