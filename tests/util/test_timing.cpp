#include <doctest/doctest.h>

#include <chrono>
#include <rvloss/util/timing.hpp>
#include <thread>

TEST_CASE("StageTimer: adds its scope's seconds once, at stop() or at the end of the scope") {
  double slot = 1.0;
  {
    const rvloss::detail::StageTimer timer(slot);
    std::this_thread::sleep_for(std::chrono::milliseconds(2));
    CHECK(timer.elapsed() >= 0.002);
    CHECK(slot == 1.0);  // nothing is added before the stage ends
  }
  CHECK(slot >= 1.002);
  const double after_scope = slot;
  {
    rvloss::detail::StageTimer timer(slot);
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    timer.stop();
    const double stopped = slot;
    CHECK(stopped >= after_scope + 0.001);
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
    timer.stop();  // a second stop() adds nothing, nor does the end of the scope
    CHECK(slot == stopped);
  }
  CHECK(slot >= after_scope + 0.001);
  CHECK(slot < after_scope + 0.002 + 10.0);
}
