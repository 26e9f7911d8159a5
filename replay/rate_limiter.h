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
// Which side is enforced is the config's replay.rate_limit (common/config_enums.h):
// RateLimit::kLearner drops the insert side (max_diff = +inf): actors never wait, and the
// learner still never samples more than the ratio allows. RateLimit::kOff drops both.
//
// It only decides; the shard's Admission (replay/admission.h) holds waiting requests and
// retries them when the other side moves. Not thread-safe (owned by the shard's event loop).
//
// Deadlock: with the insert side enforced, inserts of k and samples of m can wait for each
// other forever unless error_buffer >= (k * spi + m) / 2 and >= (k - 1) * spi (the rule is
// common/rate_limit_rule.h, shared with the config's validation). check() says whether a
// configuration obeys it for the largest requests it must serve; the constructor given
// those sizes refuses one that does not.
#pragma once

#include <cstdint>
#include <optional>
#include <string>

#include "common/config_enums.h"

namespace polyak::replay {

// The largest requests a limiter must let through: deadlock-freedom depends on them.
struct RequestSizes {
  int64_t max_insert = 1;   // transitions per insert message
  double max_sample = 1;    // transitions charged per sample request
};

class RateLimiter {
 public:
  // Throws std::invalid_argument for spi <= 0, min_size < 1 or buffer < 0. Checks nothing
  // about request sizes: a limiter made so may deadlock on large requests (tests of the
  // bounds use such); use the constructor below to have it refused.
  RateLimiter(double samples_per_insert, int64_t min_size, double error_buffer,
              RateLimit sides = RateLimit::kBoth);
  // As above, and throws std::invalid_argument with check()'s reason when inserts and
  // samples of up to `sizes` could wait for each other forever.
  RateLimiter(double samples_per_insert, int64_t min_size, double error_buffer, RateLimit sides,
              const RequestSizes& sizes);

  // Why a limiter with these settings is refused (bad parameters, or a deadlock on
  // requests of up to `sizes`, naming the numbers), or nullopt when it is sound.
  static std::optional<std::string> check(double samples_per_insert, int64_t min_size, double error_buffer,
                                          RateLimit sides, const RequestSizes& sizes);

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

  // After a recovery that lost inserts (a journal corruption accepted, a snapshot that
  // could not be read): the samples counter may be ahead of anything these inserts could
  // have allowed, and samples would then wait for inserts that will never come (with more
  // than one shard the learner needs every shard, so the whole run stalls: the actors wait
  // on the other shards' insert side). Lowers it to the most these inserts allow
  // (inserts * spi - min_diff, at least 0); returns by how much (0 when consistent, always
  // so after an intact recovery: every sample kept the counters within that bound).
  double forget_samples_beyond_inserts();

  // The samples a request may still be charged before the sample side waits:
  // inserts * spi - samples - min_diff (negative when it waits already, +inf with the
  // sample side off). The learner charges each shard in proportion to it (replay/sampler.h).
  double sample_credit() const { return double(inserts_) * samples_per_insert_ - samples_ - min_diff_; }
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
