#pragma once
/// \file errors.hpp
/// Exception types and input checks. Every bad input raises rvloss::invalid_argument
/// (a std::invalid_argument) whose message starts with the argument's name.

#include <cmath>
#include <sstream>
#include <stdexcept>
#include <string>
#include <utility>

namespace rvloss {

/// Raised for bad input; `argument()` names the offending argument ("P0", "k", ...).
class invalid_argument : public std::invalid_argument {
 public:
  invalid_argument(std::string argument, const std::string& reason)
      : std::invalid_argument(argument + ": " + reason), argument_(std::move(argument)) {}
  const std::string& argument() const noexcept { return argument_; }

 private:
  std::string argument_;
};

namespace detail {

template <class... Parts>
[[noreturn]] void fail(const std::string& argument, const Parts&... parts) {
  std::ostringstream os;
  (os << ... << parts);
  throw invalid_argument(argument, os.str());
}

template <class... Parts>
void require(bool ok, const std::string& argument, const Parts&... parts) {
  if (!ok) fail(argument, parts...);
}

}  // namespace detail
}  // namespace rvloss
