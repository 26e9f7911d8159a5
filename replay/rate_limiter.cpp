#include "replay/rate_limiter.h"

#include <limits>
#include <stdexcept>
#include <string>

namespace polyak::replay {

RateLimiter::RateLimiter(double samples_per_insert, int64_t min_size, double error_buffer, Sides sides)
    : samples_per_insert_(samples_per_insert), min_size_(min_size) {
  if (!(samples_per_insert > 0)) throw std::invalid_argument("samples_per_insert must be > 0, got " + std::to_string(samples_per_insert));
  if (min_size < 1) throw std::invalid_argument("min_size must be >= 1, got " + std::to_string(min_size));
  if (!(error_buffer >= 0)) throw std::invalid_argument("error_buffer must be >= 0, got " + std::to_string(error_buffer));
  const double offset = samples_per_insert * static_cast<double>(min_size);
  constexpr double kInfinity = std::numeric_limits<double>::infinity();
  min_diff_ = sides == Sides::kNone ? -kInfinity : offset - error_buffer;
  max_diff_ = sides == Sides::kBoth ? offset + error_buffer : kInfinity;
}

bool RateLimiter::can_insert(int64_t count) const {
  if (inserts_ + count <= min_size_) return true;
  const double diff = static_cast<double>(inserts_ + count) * samples_per_insert_ - samples_;
  return diff <= max_diff_;
}

bool RateLimiter::can_sample(double count, int64_t stored) const {
  if (stored < min_size_) return false;
  const double diff = static_cast<double>(inserts_) * samples_per_insert_ - (samples_ + count);
  return diff >= min_diff_;
}

}  // namespace polyak::replay
