// Test helper: ReplayWriter::flush() with a deadline.
#pragma once

#include <atomic>
#include <chrono>
#include <thread>

#include "replay/writer.h"

namespace polyak::replay {

// A watchdog sets flush()'s stop flag after `ms`. True when every message was acknowledged.
inline bool flush_within(ReplayWriter& writer, int ms) {
  std::atomic<bool> stop{false}, done{false};
  std::thread watchdog([&] {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::milliseconds(ms);
    while (!done && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    stop = true;
  });
  writer.flush(stop);
  done = true;
  watchdog.join();
  return writer.in_flight() == 0;
}

}  // namespace polyak::replay
