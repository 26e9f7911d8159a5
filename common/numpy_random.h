// NumPy's random streams, bit for bit, so that an environment's reset(seed) draws what
// Gymnasium's does. Gymnasium seeds every environment with np.random.default_rng(seed)
// (gymnasium/utils/seeding.py), which is Generator(PCG64(SeedSequence(seed))):
//
// - SeedSequence (numpy/random/bit_generator.pyx; after O'Neill's seed_seq alternative):
//   the seed as little-endian 32-bit words, hashed into a pool of 4 words, every word mixed
//   into every other; generate_state hashes the pool out cyclically.
// - PCG64 (numpy/random/src/pcg64/pcg64.h; O'Neill 2014, "PCG-XSL-RR 128/64"): a 128-bit
//   LCG, state and increment from 4 words of generate_state(uint64); each output is the
//   xor of the state's halves rotated right by its top 6 bits. 32-bit draws take the low
//   half of a 64-bit draw, then its high half.
// - Generator methods (numpy/random/_generator.pyx, src/distributions/distributions.c):
//   random() = (next64 >> 11) * 2^-53; uniform(low, high) = low + (high - low) * random();
//   integers(low, high) by Lemire's bounded rejection, on 32-bit draws when high - low - 1
//   fits 32 bits, else on 64-bit draws.
//
// Written from those descriptions; checked against Debian's python3-numpy draw for draw in
// tests/common/numpy_random_test.cpp.
#pragma once

#include <cstddef>
#include <cstdint>
#include <vector>

namespace polyak::np {

class SeedSequence {
 public:
  // SeedSequence(entropy, spawn_key=spawn_key) with entropy as NumPy reads a Python int
  // or a sequence of them: each value as its 32-bit words, lowest first.
  explicit SeedSequence(uint64_t entropy, std::vector<uint32_t> spawn_key = {});
  explicit SeedSequence(const std::vector<uint64_t>& entropy, std::vector<uint32_t> spawn_key = {});

  std::vector<uint32_t> generate_state32(size_t words) const;
  std::vector<uint64_t> generate_state64(size_t words) const;  // pairs of 32-bit words, low first
  const std::vector<uint32_t>& pool() const { return pool_; }

 private:
  void mix(const std::vector<uint32_t>& entropy);
  std::vector<uint32_t> pool_;
};

class Pcg64 {
 public:
  explicit Pcg64(const SeedSequence& seed);
  explicit Pcg64(uint64_t seed) : Pcg64(SeedSequence(seed)) {}

  uint64_t next_uint64();
  uint32_t next_uint32();
  double next_double();  // in [0, 1), 53 bits

 private:
  unsigned __int128 state_ = 0, inc_ = 0;
  bool has_uint32_ = false;
  uint32_t uinteger_ = 0;
};

class Generator {
 public:
  explicit Generator(uint64_t seed) : bits_(seed) {}
  explicit Generator(const SeedSequence& seed) : bits_(seed) {}

  double random() { return bits_.next_double(); }
  // low + (high - low) * random(), rounded as NumPy rounds it: a product, then a sum (this
  // file is compiled with -ffp-contract=off, so no fused multiply-add changes the last bit).
  double uniform(double low, double high);
  // integers(low, high): uniform on [low, high), high > low (as NumPy's default int64).
  int64_t integers(int64_t low, int64_t high);

  Pcg64& bit_generator() { return bits_; }

 private:
  Pcg64 bits_;
};

}  // namespace polyak::np
