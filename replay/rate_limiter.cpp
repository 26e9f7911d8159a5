#include "replay/rate_limiter.h"

#include <fmt/format.h>

#include <algorithm>
#include <limits>
#include <stdexcept>
#include <string>

#include "common/rate_limit_rule.h"

namespace polyak::replay {
namespace {

std::optional<std::string> check_parameters(double samples_per_insert, int64_t min_size, double error_buffer) {
  if (!(samples_per_insert > 0)) return "samples_per_insert must be > 0, got " + std::to_string(samples_per_insert);
  if (min_size < 1) return "min_size must be >= 1, got " + std::to_string(min_size);
  if (!(error_buffer >= 0)) return "error_buffer must be >= 0, got " + std::to_string(error_buffer);
  return std::nullopt;
}

}  // namespace

std::optional<std::string> RateLimiter::check(double samples_per_insert, int64_t min_size, double error_buffer,
                                              RateLimit sides, const RequestSizes& sizes) {
  if (auto problem = check_parameters(samples_per_insert, min_size, error_buffer)) return problem;
  if (sides != RateLimit::kBoth) return std::nullopt;  // inserts never wait
  const double k = double(sizes.max_insert), m = sizes.max_sample;
  const DeadlockFreeErrorBuffer rule = smallest_deadlock_free_error_buffer(samples_per_insert, k, m);
  if (error_buffer < rule.while_sampling) {
    return fmt::format(
        "rate limiter error_buffer {} would let inserts and samples block each other forever: with inserts of up to {} "
        "and samples of up to {} at samples_per_insert {} it must be at least {} = ({} * {} + {}) / 2",
        error_buffer, k, m, samples_per_insert, rule.while_sampling, k, samples_per_insert, m);
  }
  if (error_buffer < rule.before_min_size) {
    return fmt::format(
        "rate limiter error_buffer {} would block an insert of {} before min_size {} is reached, while samples wait "
        "for it: at samples_per_insert {} it must be at least {} = ({} - 1) * {}",
        error_buffer, k, min_size, samples_per_insert, rule.before_min_size, k, samples_per_insert);
  }
  return std::nullopt;
}

RateLimiter::RateLimiter(double samples_per_insert, int64_t min_size, double error_buffer, RateLimit sides,
                         const RequestSizes& sizes)
    : RateLimiter(samples_per_insert, min_size, error_buffer, sides) {
  if (auto problem = check(samples_per_insert, min_size, error_buffer, sides, sizes)) {
    throw std::invalid_argument(*problem);
  }
}

RateLimiter::RateLimiter(double samples_per_insert, int64_t min_size, double error_buffer, RateLimit sides)
    : samples_per_insert_(samples_per_insert), min_size_(min_size) {
  if (auto problem = check_parameters(samples_per_insert, min_size, error_buffer)) {
    throw std::invalid_argument(*problem);
  }
  const double offset = samples_per_insert * static_cast<double>(min_size);
  constexpr double kInfinity = std::numeric_limits<double>::infinity();
  min_diff_ = sides == RateLimit::kOff ? -kInfinity : offset - error_buffer;
  max_diff_ = sides == RateLimit::kBoth ? offset + error_buffer : kInfinity;
}

double RateLimiter::forget_samples_beyond_inserts() {
  const double most = std::max(0.0, static_cast<double>(inserts_) * samples_per_insert_ - min_diff_);
  if (!(samples_ > most)) return 0;  // also when min_diff is -inf (samples never limited)
  const double excess = samples_ - most;
  samples_ = most;
  return excess;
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
