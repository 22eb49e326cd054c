#pragma once
/// \file util/scratch.hpp
/// Storage kept across calls: an uninitialised array (Scratch) and one object of a type chosen
/// by the caller (AnySlot).

#include <cstddef>
#include <memory>

namespace rvloss {
namespace detail {

/// An array of `T` that keeps its storage across calls and leaves new elements uninitialised.
template <class T>
class Scratch {
 public:
  /// Storage for `n` elements (contents unspecified).
  T* get(std::size_t n) {
    if (n > size_) {
      data_.reset(new T[n]);
      size_ = n;
    }
    return data_.get();
  }

 private:
  std::unique_ptr<T[]> data_;
  std::size_t size_ = 0;
};

/// One object of any default-constructible type, kept across calls (for the policy's vote
/// containers, whose type the storage does not know in advance).
class AnySlot {
 public:
  template <class T>
  T& get() {
    static const char tag = 0;
    if (tag_ != &tag) {
      object_ = Holder(new T(), [](void* p) { delete static_cast<T*>(p); });
      tag_ = &tag;
    }
    return *static_cast<T*>(object_.get());
  }

 private:
  using Holder = std::unique_ptr<void, void (*)(void*)>;
  Holder object_{nullptr, [](void*) {}};
  const void* tag_ = nullptr;
};

}  // namespace detail
}  // namespace rvloss
