// Seed derivation: the named streams keep the numbers runs were seeded with before they
// had names, and derive_seed itself still gives the seeds it always gave.
#include "common/rng.h"

#include <gtest/gtest.h>

#include <cstdint>

namespace polyak {
namespace {

TEST(SeedStreamTest, EveryStreamKeepsItsHistoricalNumber) {
  // The bare numbers the call sites passed before SeedStream existed (actor_loop.cpp,
  // replay/main.cpp, learner/evaluator.h, learner/learner.cpp, learner/td3.cpp, deploy/main.cpp).
  EXPECT_EQ(uint64_t(SeedStream::kEnvironment), 1u);
  EXPECT_EQ(uint64_t(SeedStream::kReplayShard), 2u);
  EXPECT_EQ(uint64_t(SeedStream::kEvaluation), 3u);
  EXPECT_EQ(uint64_t(SeedStream::kLearner), 4u);
  EXPECT_EQ(uint64_t(SeedStream::kExplorationNoise), 5u);
  EXPECT_EQ(uint64_t(SeedStream::kRandomActions), 6u);
  EXPECT_EQ(uint64_t(SeedStream::kRolloutRandomPolicy), 7u);
}

TEST(SeedStreamTest, ANamedStreamDerivesTheSeedOfItsNumber) {
  for (uint64_t kind = 1; kind <= 7; ++kind) {
    EXPECT_EQ(derive_seed(42, SeedStream(kind), 9), derive_seed(42, kind, 9)) << "stream " << kind;
  }
}

TEST(DeriveSeedTest, GivesTheSeedsItAlwaysGave) {
  // From a one-off python3 transcription of SplitMix64 and derive_seed (mod 2^64).
  EXPECT_EQ(derive_seed(1, SeedStream::kEnvironment, 0), 0x5775264a9a7e1b09u);
  EXPECT_EQ(derive_seed(42, SeedStream::kExplorationNoise, 3 | uint64_t{2} << 32), 0x74670ba171a400aeu);
}

}  // namespace
}  // namespace polyak
