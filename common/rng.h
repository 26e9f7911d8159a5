// Random numbers and seed derivation. Every random stream in a run is derived from the
// run seed and a stream name/index, so runs are reproducible and streams independent.
#pragma once

#include <cmath>
#include <cstdint>
#include <istream>
#include <ostream>
#include <random>

namespace polyak {

// SplitMix64 (Steele, Lea, Flood 2014): a bijective mixer used to derive seeds.
inline uint64_t mix_seed(uint64_t x) {
  x += 0x9E3779B97F4A7C15ULL;
  x = (x ^ (x >> 30)) * 0xBF58476D1CE4E5B9ULL;
  x = (x ^ (x >> 27)) * 0x94D049BB133111EBULL;
  return x ^ (x >> 31);
}

// Seed of stream `index` of kind `kind`.
inline uint64_t derive_seed(uint64_t run_seed, uint64_t kind, uint64_t index) {
  return mix_seed(mix_seed(run_seed ^ mix_seed(kind)) + index);
}

// The kinds of random stream of a run, for derive_seed. The numbers are part of every
// run's reproducibility (a run seeded the same draws the same numbers): never renumber
// one; a new stream takes the next free number. The comment says what `index` is.
enum class SeedStream : uint64_t {
  kEnvironment = 1,           // an actor's environment resets; actor id | env slot << 32
  kReplayShard = 2,           // a replay shard's sampling; the shard
  kEvaluation = 3,            // evaluation episode resets; the episode
  kLearner = 4,               // the learner: 0 its networks (and target noise), 1 its sampler, 2 a shared encoder
  kExplorationNoise = 5,      // an actor environment's noise; as kEnvironment
  kRandomActions = 6,         // an actor's random phase (actor.random_steps); the actor id
  kRolloutRandomPolicy = 7,   // `polyak rollout --random`; 0
  kFreshEvaluation = 8,       // `polyak eval` without --seed: starts no learner evaluation used; the episode
};

inline uint64_t derive_seed(uint64_t run_seed, SeedStream stream, uint64_t index) {
  return derive_seed(run_seed, static_cast<uint64_t>(stream), index);
}

// A value type: copies are independent streams in the same state. Its whole state
// round-trips through operator<< / operator>> (used by checkpoints).
class Rng {
 public:
  explicit Rng(uint64_t seed = 0) : engine_(seed) {}

  uint64_t next_u64() { return engine_(); }
  // Uniform in [0, 1).
  double uniform() { return std::ldexp(static_cast<double>(engine_() >> 11), -53); }
  double uniform(double lo, double hi) { return lo + (hi - lo) * uniform(); }
  // Uniform integer in [0, n), n > 0 (Lemire's multiply-shift, bias below 2^-64 * n).
  uint64_t below(uint64_t n) {
    return static_cast<uint64_t>((static_cast<unsigned __int128>(engine_()) * n) >> 64);
  }
  // Standard normal (Marsaglia polar method; the spare is kept so state is exact).
  double normal() {
    if (has_spare_) {
      has_spare_ = false;
      return spare_;
    }
    double u, v, s;
    do {
      u = 2.0 * uniform() - 1.0;
      v = 2.0 * uniform() - 1.0;
      s = u * u + v * v;
    } while (s >= 1.0 || s == 0.0);
    const double f = std::sqrt(-2.0 * std::log(s) / s);
    spare_ = v * f;
    has_spare_ = true;
    return u * f;
  }

  friend std::ostream& operator<<(std::ostream& os, const Rng& r) {
    return os << r.engine_ << ' ' << r.has_spare_ << ' ' << std::hexfloat << r.spare_
              << std::defaultfloat;
  }
  friend std::istream& operator>>(std::istream& is, Rng& r) {
    return is >> r.engine_ >> r.has_spare_ >> std::hexfloat >> r.spare_ >> std::defaultfloat;
  }

 private:
  std::mt19937_64 engine_;
  bool has_spare_ = false;
  double spare_ = 0.0;
};

}  // namespace polyak
