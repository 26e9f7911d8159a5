#include "common/numpy_random.h"

#include <stdexcept>

namespace polyak::np {
namespace {

// SeedSequence's constants (numpy/random/bit_generator.pyx).
constexpr uint32_t kInitA = 0x43b0d7e5, kMultA = 0x931e8875, kInitB = 0x8b51f9dd, kMultB = 0x58f38ded;
constexpr uint32_t kMixMultL = 0xca01f9dd, kMixMultR = 0x4973f715;
constexpr int kXShift = 16;  // half of 32 bits
constexpr size_t kPoolSize = 4;

uint32_t hashmix(uint32_t value, uint32_t& hash_const) {
  value ^= hash_const;
  hash_const *= kMultA;
  value *= hash_const;
  return value ^ (value >> kXShift);
}

uint32_t mix_words(uint32_t x, uint32_t y) {
  uint32_t r = kMixMultL * x - kMixMultR * y;
  return r ^ (r >> kXShift);
}

// A non-negative integer as NumPy's _int_to_uint32_array: its 32-bit words, lowest first
// (0 is one word).
void append_words(uint64_t n, std::vector<uint32_t>& out) {
  out.push_back(uint32_t(n));
  if (n >> 32) out.push_back(uint32_t(n >> 32));
}

// The run entropy, then (if any) the spawn key, with the entropy padded to the pool size
// first when a spawn key follows (NumPy 1.19's fix of gh-16539).
std::vector<uint32_t> assemble(std::vector<uint32_t> entropy, const std::vector<uint32_t>& spawn_key) {
  if (!spawn_key.empty() && entropy.size() < kPoolSize) entropy.resize(kPoolSize, 0);
  entropy.insert(entropy.end(), spawn_key.begin(), spawn_key.end());
  return entropy;
}

// PCG64's multiplier (pcg64.h: PCG_DEFAULT_MULTIPLIER_128).
constexpr unsigned __int128 kMultiplier = (unsigned __int128)2549297995355413924ULL << 64 | 4865540595714422341ULL;

}  // namespace

SeedSequence::SeedSequence(uint64_t entropy, std::vector<uint32_t> spawn_key) {
  std::vector<uint32_t> words;
  append_words(entropy, words);
  mix(assemble(std::move(words), spawn_key));
}

SeedSequence::SeedSequence(const std::vector<uint64_t>& entropy, std::vector<uint32_t> spawn_key) {
  std::vector<uint32_t> words;
  for (uint64_t e : entropy) append_words(e, words);
  mix(assemble(std::move(words), spawn_key));
}

void SeedSequence::mix(const std::vector<uint32_t>& entropy) {
  pool_.assign(kPoolSize, 0);
  uint32_t hash_const = kInitA;
  for (size_t i = 0; i < kPoolSize; ++i) pool_[i] = hashmix(i < entropy.size() ? entropy[i] : 0, hash_const);
  for (size_t src = 0; src < kPoolSize; ++src) {
    for (size_t dst = 0; dst < kPoolSize; ++dst) {
      if (src != dst) pool_[dst] = mix_words(pool_[dst], hashmix(pool_[src], hash_const));
    }
  }
  for (size_t src = kPoolSize; src < entropy.size(); ++src) {
    for (size_t dst = 0; dst < kPoolSize; ++dst) pool_[dst] = mix_words(pool_[dst], hashmix(entropy[src], hash_const));
  }
}

std::vector<uint32_t> SeedSequence::generate_state32(size_t words) const {
  std::vector<uint32_t> state(words);
  uint32_t hash_const = kInitB;
  for (size_t i = 0; i < words; ++i) {
    uint32_t v = pool_[i % pool_.size()];
    v ^= hash_const;
    hash_const *= kMultB;
    v *= hash_const;
    state[i] = v ^ (v >> kXShift);
  }
  return state;
}

std::vector<uint64_t> SeedSequence::generate_state64(size_t words) const {
  const std::vector<uint32_t> w = generate_state32(2 * words);
  std::vector<uint64_t> out(words);
  for (size_t i = 0; i < words; ++i) out[i] = uint64_t(w[2 * i]) | uint64_t(w[2 * i + 1]) << 32;
  return out;
}

Pcg64::Pcg64(const SeedSequence& seed) {
  // _pcg64.pyx: generate_state(4, uint64) = (state high, state low, inc high, inc low);
  // pcg_setseq_128_srandom_r: increment 2 * inc + 1, one step, add the state, one step.
  const std::vector<uint64_t> v = seed.generate_state64(4);
  const unsigned __int128 init_state = (unsigned __int128)v[0] << 64 | v[1];
  const unsigned __int128 init_seq = (unsigned __int128)v[2] << 64 | v[3];
  inc_ = init_seq << 1 | 1;
  state_ = 0;
  state_ = state_ * kMultiplier + inc_;
  state_ += init_state;
  state_ = state_ * kMultiplier + inc_;
}

uint64_t Pcg64::next_uint64() {
  state_ = state_ * kMultiplier + inc_;
  const uint64_t x = uint64_t(state_ >> 64) ^ uint64_t(state_);
  const unsigned rot = unsigned(state_ >> 122);
  return (x >> rot) | (x << ((64 - rot) & 63));
}

uint32_t Pcg64::next_uint32() {
  if (has_uint32_) {
    has_uint32_ = false;
    return uinteger_;
  }
  const uint64_t next = next_uint64();
  has_uint32_ = true;
  uinteger_ = uint32_t(next >> 32);
  return uint32_t(next);
}

double Pcg64::next_double() { return double(next_uint64() >> 11) * (1.0 / 9007199254740992.0); }

double Generator::uniform(double low, double high) {
  const double range = high - low;
  return low + range * bits_.next_double();
}

int64_t Generator::integers(int64_t low, int64_t high) {
  if (high <= low) throw std::invalid_argument("integers: high must be greater than low");
  // _bounded_integers.pyx (_rand_int64): the inclusive range high - 1 - low, offset low.
  const uint64_t rng = uint64_t(high) - 1 - uint64_t(low), off = uint64_t(low);
  if (rng == 0) return low;
  if (rng <= 0xFFFFFFFFULL) {
    if (rng == 0xFFFFFFFFULL) return int64_t(off + bits_.next_uint32());
    // Lemire's rejection on 32-bit draws (distributions.c: buffered_bounded_lemire_uint32).
    const uint32_t excl = uint32_t(rng) + 1;
    uint64_t m = uint64_t(bits_.next_uint32()) * excl;
    if (uint32_t(m) < excl) {
      const uint32_t threshold = (UINT32_MAX - uint32_t(rng)) % excl;
      while (uint32_t(m) < threshold) m = uint64_t(bits_.next_uint32()) * excl;
    }
    return int64_t(off + (m >> 32));
  }
  if (rng == UINT64_MAX) return int64_t(off + bits_.next_uint64());
  // The same on 64-bit draws (bounded_lemire_uint64).
  const uint64_t excl = rng + 1;
  unsigned __int128 m = (unsigned __int128)bits_.next_uint64() * excl;
  if (uint64_t(m) < excl) {
    const uint64_t threshold = (UINT64_MAX - rng) % excl;
    while (uint64_t(m) < threshold) m = (unsigned __int128)bits_.next_uint64() * excl;
  }
  return int64_t(off + uint64_t(m >> 64));
}

}  // namespace polyak::np
