#pragma once
// The daemon's host time base: seconds on the steady clock. Real-time safe.
#include <chrono>

namespace arcloop::daemon {

inline double SteadySeconds() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

}  // namespace arcloop::daemon
