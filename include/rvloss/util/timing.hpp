#pragma once
/// \file timing.hpp
/// Wall-clock stage timing: seconds_since() and the scoped StageTimer.

#include <chrono>

namespace rvloss {
namespace detail {

/// Seconds from `t0` to now (steady clock).
inline double seconds_since(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

/// Adds the wall-clock seconds from its construction to stop() or the end of its scope,
/// whichever comes first, to `slot` (a field of rvloss::Timings).
class StageTimer {
 public:
  explicit StageTimer(double& slot) : slot_(slot), start_(std::chrono::steady_clock::now()) {}
  ~StageTimer() { stop(); }
  StageTimer(const StageTimer&) = delete;
  StageTimer& operator=(const StageTimer&) = delete;

  /// Seconds since the stage began.
  double elapsed() const { return seconds_since(start_); }

  /// Ends the stage (later calls do nothing).
  void stop() {
    if (running_) slot_ += elapsed();
    running_ = false;
  }

 private:
  double& slot_;
  std::chrono::steady_clock::time_point start_;
  bool running_ = true;
};

}  // namespace detail
}  // namespace rvloss
