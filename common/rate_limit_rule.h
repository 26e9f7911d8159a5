// When a samples-per-insert rate limiter (Reverb's SampleToInsertRatio, see
// replay/rate_limiter.h) can deadlock: the arithmetic alone, shared by the config's
// validate() (which words the reason in config keys) and RateLimiter::check (which words it
// in its own parameters). Pure: no replay types, no allocation.
//
// With spi samples per insert, k transitions per insert message and m transitions charged
// per sample request, an insert waits while (inserts + k) * spi - samples > offset + buffer
// and a sample while inserts * spi - samples - m < offset - buffer. Both can wait at once
// (deadlock) unless 2 * buffer >= k * spi + m.
// Below min_size no sample may run, so an insert that crosses min_size must fit under the
// upper bound by itself: with min_size - 1 stored, (min_size - 1 + k) * spi <= offset +
// buffer, i.e. buffer >= (k - 1) * spi. Otherwise both sides wait forever.
// Both rules concern a limiter whose insert side waits (RateLimit::kBoth); with only the sample
// side enforced, or neither, inserts never wait and nothing can deadlock.
#pragma once

namespace polyak {

struct DeadlockFreeErrorBuffer {
  double while_sampling;   // (k * spi + m) / 2: inserts and samples never block each other
  double before_min_size;  // (k - 1) * spi: the insert crossing min_size never blocks
};

// The smallest error buffers deadlock-free for inserts of up to `insert_batch` transitions
// and samples charged up to `sample_batch`, at `samples_per_insert`.
constexpr DeadlockFreeErrorBuffer smallest_deadlock_free_error_buffer(double samples_per_insert,
                                                                      double insert_batch,
                                                                      double sample_batch) {
  return {(insert_batch * samples_per_insert + sample_batch) / 2.0, (insert_batch - 1.0) * samples_per_insert};
}

}  // namespace polyak
