// At most one log line an interval for one kind of event, the next line saying how many
// went unmentioned: anything that reaches a port can send garbage as fast as it likes, and a
// warning per request would grow the log as fast (55 MB after one sample flood). While the
// events keep coming the interval doubles after every line, from 1 s up to 60 s, so a flood
// of an hour writes ~70 lines of a kind, not 3600; a whole quiet interval sets it back to 1 s.
//
//   if (limiter.admit()) spdlog::warn("rejected {} request: {}{}", kind, reason, limiter.unmentioned());
//
// One limiter per kind of line (the owner keeps one per key it logs under). Not
// thread-safe: each belongs to the one thread that logs through it. Allocates nothing
// unless a line is admitted with events unmentioned (unmentioned() formats the count).
#pragma once

#include <algorithm>
#include <cstdint>
#include <limits>
#include <string>

#include "common/clock.h"

namespace polyak {

class LogLimiter {
 public:
  explicit LogLimiter(double interval_s = 1.0, double max_interval_s = 60.0)
      : interval_s_(interval_s), max_interval_s_(max_interval_s), current_s_(interval_s) {}

  // Counts one event; true if it is to be logged now (the first, then at most one per
  // interval). When true, unmentioned() describes the events dropped since the last line.
  bool admit(double now = now_seconds()) {
    ++events_;
    if (now - last_s_ < current_s_) {
      ++pending_;
      return false;
    }
    // Events dropped since the last line: the flood goes on, the next line waits twice as
    // long. None: the kind was quiet for a whole interval, back to the base interval.
    current_s_ = pending_ == 0 ? interval_s_ : std::min(2 * current_s_, max_interval_s_);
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
  double interval_s_, max_interval_s_;
  double current_s_;  // the interval now: interval_s_, doubled while a flood lasts
  double last_s_ = -std::numeric_limits<double>::infinity();
  uint64_t events_ = 0;
  uint64_t pending_ = 0;   // dropped since the last logged line
  uint64_t reported_ = 0;  // dropped before the line admit() last allowed
};

}  // namespace polyak
