// At most one log line a second for one kind of event, the next line saying how many went
// unmentioned: anything that reaches a port can send garbage as fast as it likes, and a
// warning per request would grow the log as fast (55 MB after one sample flood).
//
//   if (limiter.admit()) spdlog::warn("rejected {} request: {}{}", kind, reason, limiter.unmentioned());
//
// One limiter per kind of line (the owner keeps one per key it logs under). Not
// thread-safe: each belongs to the one thread that logs through it. Allocates nothing
// unless a line is admitted with events unmentioned (unmentioned() formats the count).
#pragma once

#include <cstdint>
#include <limits>
#include <string>

#include "common/clock.h"

namespace polyak {

class LogLimiter {
 public:
  explicit LogLimiter(double interval_s = 1.0) : interval_s_(interval_s) {}

  // Counts one event; true if it is to be logged now (the first, then at most one per
  // interval). When true, unmentioned() describes the events dropped since the last line.
  bool admit(double now = now_seconds()) {
    ++events_;
    if (now - last_s_ < interval_s_) {
      ++pending_;
      return false;
    }
    last_s_ = now;
    reported_ = pending_;
    pending_ = 0;
    return true;
  }

  // " (N more since the last warning)" for the line admit() just allowed, or "" when none.
  std::string unmentioned() const {
    return reported_ == 0 ? std::string() : " (" + std::to_string(reported_) + " more since the last warning)";
  }
  uint64_t unmentioned_count() const { return reported_; }  // the count unmentioned() names
  uint64_t events() const { return events_; }               // every event admit() counted

 private:
  double interval_s_;
  double last_s_ = -std::numeric_limits<double>::infinity();
  uint64_t events_ = 0;
  uint64_t pending_ = 0;   // dropped since the last logged line
  uint64_t reported_ = 0;  // dropped before the line admit() last allowed
};

}  // namespace polyak
