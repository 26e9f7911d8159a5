// Samples-per-insert rate limiting with Reverb's SampleToInsertRatio semantics.
//
// With spi = samples_per_insert, the limiter keeps
//   diff = inserts * spi - samples
// within [min_diff, max_diff], where offset = spi * min_size, min_diff = offset - buffer,
// max_diff = offset + buffer. Until `min_size` transitions are stored, inserts always
// proceed and samples wait. A sample of m waits while diff - m < min_diff (the learner
// is too far ahead); an insert of k waits while (inserts + k) * spi - samples > max_diff
// (the actors are too far ahead). The result: learner updates per environment step stay
// at the configured ratio however fast either side runs.
//
// Sides::kSamples drops the insert side (max_diff = +inf): actors never wait, and the
// learner still never samples more than the ratio allows. Sides::kNone drops both.
//
// It only decides; the shard server holds waiting requests and retries them when the
// other side moves. Not thread-safe (owned by the shard's event loop).
#pragma once

#include <cstdint>

namespace polyak::replay {

// Which side of the ratio is enforced.
enum class Sides { kBoth, kSamples, kNone };

class RateLimiter {
 public:
  // Throws std::invalid_argument for spi <= 0, min_size < 1 or buffer < 0.
  RateLimiter(double samples_per_insert, int64_t min_size, double error_buffer,
              Sides sides = Sides::kBoth);

  // Whether an insert of `count` transitions may proceed now.
  bool can_insert(int64_t count) const;
  // Whether a sample charged `count` transitions may proceed now, with `stored`
  // transitions in the table. (Charges can be fractional: see SampleRequest.limiterCost.)
  bool can_sample(double count, int64_t stored) const;

  void record_insert(int64_t count) { inserts_ += count; }
  void record_sample(double count) { samples_ += count; }
  // Restores the counters (snapshot recovery).
  void restore(int64_t inserts, double samples) {
    inserts_ = inserts;
    samples_ = samples;
  }

  int64_t inserts() const { return inserts_; }
  double samples() const { return samples_; }
  double min_diff() const { return min_diff_; }
  double max_diff() const { return max_diff_; }

 private:
  double samples_per_insert_;
  int64_t min_size_;
  double min_diff_;
  double max_diff_;
  int64_t inserts_ = 0;
  double samples_ = 0;
};

}  // namespace polyak::replay
