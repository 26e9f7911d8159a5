// Monotonic time in seconds, for rates, timeouts and wall-clock columns.
#pragma once

#include <chrono>

namespace polyak {

inline double now_seconds() {
  using namespace std::chrono;
  return duration<double>(steady_clock::now().time_since_epoch()).count();
}

}  // namespace polyak
