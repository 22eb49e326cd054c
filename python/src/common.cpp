#include "common.hpp"

#include <deque>

namespace rvloss::python {

std::atomic<std::int64_t> input_copies{0};

namespace {

std::string shape_of(const Array& a) {
  std::string s = "(";
  for (std::size_t i = 0; i < a.ndim(); ++i) s += (i ? ", " : "") + std::to_string(a.shape(i));
  return s + (a.ndim() == 1 ? ",)" : ")");
}

void check_cpu(const Array& a, const char* name) {
  if (a.device_type() != nb::device::cpu::value)
    type_error(name, "expected an array in CPU memory, got one on DLPack device type " +
                         std::to_string(a.device_type()) + " (copy it to the host, e.g. .cpu())");
}

}  // namespace

Array import_array(nb::handle obj, const char* name) {
  Array a;
  if (nb::try_cast(obj, a, false)) return a;
  const std::string type = detail::type_of(obj);
  if (nb::hasattr(obj, "is_meta") && PyObject_IsTrue(nb::getattr(obj, "is_meta").ptr()) == 1)
    type_error(name, "got a " + type + " on the meta device, which has no data");
  // numpy arrays DLPack cannot describe: non-native byte order, strides that are no multiple of
  // the item size (a field of a structured array). Numeric ones are converted once to a native
  // C-ordered copy; object, string and structured dtypes are refused.
  if (type == "numpy.ndarray") {
    const nb::object dtype = nb::getattr(obj, "dtype");
    const std::string kind = nb::str(nb::getattr(dtype, "kind")).c_str();
    if (kind != "f" && kind != "i" && kind != "u" && kind != "b" && kind != "c")
      type_error(name,
                 "expected a numeric array, got dtype " + std::string(nb::str(dtype).c_str()));
    const nb::object np = nb::module_::import_("numpy");
    const nb::object native =
        np.attr("ascontiguousarray")(obj, nb::arg("dtype") = dtype.attr("newbyteorder")("="));
    if (nb::try_cast(native, a, false)) {
      ++input_copies;
      return a;
    }
  }
  // Objects with only numpy's array protocol: numpy.asarray() views them (the array keeps the
  // view, and so the object, alive). Lists and other sequences have neither and are refused.
  if (nb::hasattr(obj, "__array_interface__") || nb::hasattr(obj, "__array__")) {
    try {
      const nb::object view = nb::module_::import_("numpy").attr("asarray")(obj);
      if (nb::try_cast(view, a, false)) return a;
    } catch (const nb::python_error&) {  // its __array__ failed: refused below
    }
  }
  if (nb::hasattr(obj, "requires_grad") && nb::hasattr(obj, "detach") &&
      PyObject_IsTrue(nb::getattr(obj, "requires_grad").ptr()) == 1)
    type_error(name, "got a " + type + " that requires grad; pass .detach()");
  type_error(name,
             "expected an array (numpy array, CPU tensor or any object with the DLPack or "
             "buffer protocol), got " +
                 type);
}

std::string dtype_name(const Array& a) {
  const nb::dlpack::dtype t = a.dtype();
  std::string prefix;
  switch (static_cast<nb::dlpack::dtype_code>(t.code)) {
    case nb::dlpack::dtype_code::Int:
      prefix = "int";
      break;
    case nb::dlpack::dtype_code::UInt:
      prefix = "uint";
      break;
    case nb::dlpack::dtype_code::Float:
      prefix = "float";
      break;
    case nb::dlpack::dtype_code::Bfloat:
      prefix = "bfloat";
      break;
    case nb::dlpack::dtype_code::Complex:
      prefix = "complex";
      break;
    case nb::dlpack::dtype_code::Bool:
      return "bool";
    default:
      prefix = "dtype code " + std::to_string(t.code) + " of ";
  }
  return prefix + std::to_string(t.bits) + (t.lanes != 1 ? "x" + std::to_string(t.lanes) : "");
}

int cloud_bytes(const Array& a, const char* name) {
  check_cpu(a, name);
  if (a.ndim() != 2 || a.shape(1) != 3)
    type_error(name, "expected shape (N, 3), got " + shape_of(a));
  const nb::dlpack::dtype t = a.dtype();
  if (t.code != static_cast<std::uint8_t>(nb::dlpack::dtype_code::Float) || t.lanes != 1 ||
      (t.bits != 32 && t.bits != 64))
    type_error(name, "expected float32 or float64, got " + dtype_name(a));
  return t.bits / 8;
}

Labels::Labels(nb::handle obj, const char* name, bool allow_bool)
    : array_(import_array(obj, name)) {
  const Array& a = array_;
  check_cpu(a, name);
  if (a.ndim() != 1) type_error(name, "expected a 1-D integer array, got shape " + shape_of(a));
  const nb::dlpack::dtype t = a.dtype();
  const bool is_signed = t.code == static_cast<std::uint8_t>(nb::dlpack::dtype_code::Int);
  const bool is_unsigned =
      t.code == static_cast<std::uint8_t>(nb::dlpack::dtype_code::UInt) ||
      (allow_bool && t.code == static_cast<std::uint8_t>(nb::dlpack::dtype_code::Bool));
  if (!(is_signed || is_unsigned) || t.lanes != 1 ||
      !(t.bits == 8 || t.bits == 16 || t.bits == 32 || t.bits == 64))
    type_error(name, "expected integer labels, got " + dtype_name(a));
  size_ = a.shape(0);
  const auto* base = static_cast<const unsigned char*>(a.data());
  if (is_signed && t.bits == 32 && (size_ <= 1 || a.stride(0) == 1) &&
      reinterpret_cast<std::uintptr_t>(base) % alignof(int) == 0) {
    data_ = reinterpret_cast<const int*>(base);
    return;
  }
  copy_.resize(static_cast<Eigen::Index>(size_));
  const std::size_t bytes = t.bits / 8;
  for (std::size_t i = 0; i < size_; ++i) {
    const unsigned char* p =
        base + static_cast<std::int64_t>(i) * a.stride(0) * static_cast<std::int64_t>(bytes);
    long long v = 0;
    bool fits = true;
    if (is_signed) {
      if (bytes == 1) {
        std::int8_t x;
        std::memcpy(&x, p, 1);
        v = x;
      }
      if (bytes == 2) {
        std::int16_t x;
        std::memcpy(&x, p, 2);
        v = x;
      }
      if (bytes == 4) {
        std::int32_t x;
        std::memcpy(&x, p, 4);
        v = x;
      }
      if (bytes == 8) {
        std::int64_t x;
        std::memcpy(&x, p, 8);
        v = x;
      }
    } else {
      std::uint64_t x = 0;
      if (bytes == 1) {
        std::uint8_t y;
        std::memcpy(&y, p, 1);
        x = y;
      }
      if (bytes == 2) {
        std::uint16_t y;
        std::memcpy(&y, p, 2);
        x = y;
      }
      if (bytes == 4) {
        std::uint32_t y;
        std::memcpy(&y, p, 4);
        x = y;
      }
      if (bytes == 8) {
        std::memcpy(&x, p, 8);
      }
      fits = x <= static_cast<std::uint64_t>(std::numeric_limits<int>::max());
      v = static_cast<long long>(fits ? x : 0);
    }
    fits = fits && v >= std::numeric_limits<int>::min() && v <= std::numeric_limits<int>::max();
    if (!fits) value_error(name, "label at " + std::to_string(i) + " does not fit in int32");
    copy_[static_cast<Eigen::Index>(i)] = static_cast<int>(v);
  }
  data_ = copy_.data();
  ++input_copies;
}

const ParamTable<rvloss::Options>& options_table() {
  static const ParamTable<rvloss::Options> table;
  return table;
}

const char* keep(std::string s) {
  static std::deque<std::string> kept;
  kept.push_back(std::move(s));
  return kept.back().c_str();
}

nb::dict timings_dict(const rvloss::Timings& t) {
  nb::dict d;
  d["trees"] = t.trees;
  d["stage1"] = t.stage1;
  d["vote1"] = t.vote1;
  d["stage2"] = t.stage2;
  d["free"] = t.free;
  d["se2"] = t.se2;
  d["backward_nn"] = t.backward_nn;
  d["loss"] = t.loss;
  d["total"] = t.total;
  d["nn_queries"] = t.nn_queries;
  return d;
}

}  // namespace rvloss::python
