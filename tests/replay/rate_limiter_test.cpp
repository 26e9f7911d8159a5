// The samples-per-insert rate limiter (Reverb's SampleToInsertRatio). With spi samples per
// insert it keeps diff = inserts * spi - samples within
// [spi * min_size - buffer, spi * min_size + buffer] once min_size transitions are stored.
#include "replay/rate_limiter.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <utility>

namespace polyak::replay {
namespace {

using ::testing::HasSubstr;

TEST(RateLimiterTest, BlocksSamplesUntilMinSizeReached) {
  RateLimiter limiter(/*samples_per_insert=*/1.0, /*min_size=*/3, /*error_buffer=*/100.0);
  EXPECT_FALSE(limiter.can_sample(1, /*stored=*/0));
  limiter.record_insert(1);                           // inserts 1
  EXPECT_FALSE(limiter.can_sample(1, /*stored=*/1));
  limiter.record_insert(1);                           // inserts 2
  EXPECT_FALSE(limiter.can_sample(1, /*stored=*/2));
  limiter.record_insert(1);                           // inserts 3 = min_size
  EXPECT_TRUE(limiter.can_sample(1, /*stored=*/3));
}

TEST(RateLimiterTest, SampleCreditIsWhatASampleMayBeChargedBeforeTheSampleSideWaits) {
  // spi 2, min_size 10, buffer 30: offset 20, min_diff -10.
  RateLimiter limiter(/*samples_per_insert=*/2.0, /*min_size=*/10, /*error_buffer=*/30.0);
  limiter.record_insert(20);                              // diff 40
  EXPECT_DOUBLE_EQ(limiter.sample_credit(), 50.0);        // 40 - (-10)
  EXPECT_TRUE(limiter.can_sample(50.0, /*stored=*/20));   // exactly the credit: allowed
  EXPECT_FALSE(limiter.can_sample(50.5, /*stored=*/20));  // beyond it: waits
  limiter.record_sample(60);                              // diff -20: the learner ran ahead
  EXPECT_DOUBLE_EQ(limiter.sample_credit(), -10.0);       // negative: waits for inserts
  EXPECT_EQ(RateLimiter(2.0, 10, 30.0, RateLimit::kOff).sample_credit(), std::numeric_limits<double>::infinity());
}

TEST(RateLimiterTest, SamplesAheadOfWhatTheInsertsAllowAreForgottenAfterALoss) {
  RateLimiter limiter(/*spi=*/2.0, /*min_size=*/10, /*error_buffer=*/5.0);  // min_diff = 20 - 5 = 15
  limiter.restore(/*inserts=*/100, /*samples=*/185);   // diff 15: the most a sample ever leaves
  EXPECT_EQ(limiter.forget_samples_beyond_inserts(), 0.0);
  EXPECT_EQ(limiter.samples(), 185.0);
  limiter.restore(/*inserts=*/40, /*samples=*/185);    // 60 inserts lost: diff -105
  EXPECT_FALSE(limiter.can_sample(1, 40));              // would wait for 53 inserts that are gone
  EXPECT_EQ(limiter.forget_samples_beyond_inserts(), 120.0);
  EXPECT_EQ(limiter.samples(), 65.0);                   // 40 * 2 - 15
  EXPECT_FALSE(limiter.can_sample(1, 40));              // at the bound, as after the last sample
  limiter.record_insert(1);                             // one more insert: diff 17
  EXPECT_TRUE(limiter.can_sample(2, 41));
}

TEST(RateLimiterTest, ForgettingSamplesNeverGoesBelowZeroNorTouchesAnUnlimitedSide) {
  RateLimiter limiter(2.0, 10, 5.0);
  limiter.restore(/*inserts=*/3, /*samples=*/50);       // 3 * 2 - 15 < 0
  EXPECT_EQ(limiter.forget_samples_beyond_inserts(), 50.0);
  EXPECT_EQ(limiter.samples(), 0.0);
  RateLimiter off(2.0, 10, 5.0, RateLimit::kOff);       // samples never limited: nothing to fix
  off.restore(3, 50);
  EXPECT_EQ(off.forget_samples_beyond_inserts(), 0.0);
  EXPECT_EQ(off.samples(), 50.0);
}

TEST(RateLimiterTest, MinSizeCountsStoredTransitionsNotInserts) {
  RateLimiter limiter(1.0, /*min_size=*/3, 100.0);
  limiter.record_insert(10);                          // inserts 10, diff 10
  EXPECT_FALSE(limiter.can_sample(1, /*stored=*/2));  // the table holds fewer than min_size
  EXPECT_TRUE(limiter.can_sample(1, /*stored=*/3));
}

TEST(RateLimiterTest, InsertsAlwaysAllowedBelowMinSize) {
  // No buffer at all: the ratio leaves no slack, yet filling up to min_size never waits.
  RateLimiter limiter(/*samples_per_insert=*/50.0, /*min_size=*/10, /*error_buffer=*/0.0);
  EXPECT_TRUE(limiter.can_insert(10));                // one insert of exactly min_size
  for (int i = 0; i < 10; ++i) {
    EXPECT_TRUE(limiter.can_insert(1)) << "insert " << i;
    limiter.record_insert(1);                         // inserts i + 1, samples 0
  }
  EXPECT_FALSE(limiter.can_insert(1));                // 11 * 50 - 0 = 550 > max_diff 500
}

TEST(RateLimiterTest, BlocksInsertsWhenTooFarAheadOfSamples) {
  // offset = 1 * 2 = 2, min_diff = 0, max_diff = 4.
  RateLimiter limiter(1.0, /*min_size=*/2, /*error_buffer=*/2.0);
  limiter.record_insert(4);                           // inserts 4, samples 0, diff 4
  EXPECT_FALSE(limiter.can_insert(1));                // would make diff 5 > 4
  EXPECT_TRUE(limiter.can_sample(1, 4));              // the other side may move
}

TEST(RateLimiterTest, ReleasesInsertsWhenSamplesCatchUp) {
  RateLimiter limiter(1.0, 2, 2.0);                   // max_diff 4
  limiter.record_insert(4);                           // diff 4
  ASSERT_FALSE(limiter.can_insert(1));
  limiter.record_sample(1);                           // inserts 4, samples 1, diff 3
  EXPECT_TRUE(limiter.can_insert(1));                 // would make diff 4 <= 4
  EXPECT_FALSE(limiter.can_insert(2));                // would make diff 5 > 4
}

TEST(RateLimiterTest, BlocksSamplesWhenTooFarAheadOfInserts) {
  RateLimiter limiter(1.0, /*min_size=*/2, /*error_buffer=*/2.0);  // min_diff 0
  limiter.record_insert(2);                           // inserts 2, diff 2
  EXPECT_TRUE(limiter.can_sample(2, 2));              // would make diff 0 >= 0
  limiter.record_sample(2);                           // samples 2, diff 0
  EXPECT_FALSE(limiter.can_sample(1, 2));             // would make diff -1 < 0
  EXPECT_TRUE(limiter.can_insert(1));                 // the other side may move
}

TEST(RateLimiterTest, ReleasesSamplesWhenInsertsArrive) {
  RateLimiter limiter(1.0, 2, 2.0);                   // min_diff 0
  limiter.record_insert(2);
  limiter.record_sample(2);                           // diff 0
  ASSERT_FALSE(limiter.can_sample(1, 2));
  limiter.record_insert(1);                           // inserts 3, diff 1
  EXPECT_TRUE(limiter.can_sample(1, 3));              // would make diff 0
  EXPECT_FALSE(limiter.can_sample(2, 3));             // would make diff -1
}

TEST(RateLimiterTest, SampleSizeCountsAgainstTheRatio) {
  // spi 4: one inserted transition pays for four sampled ones.
  RateLimiter limiter(4.0, /*min_size=*/1, /*error_buffer=*/4.0);  // offset 4, min_diff 0
  limiter.record_insert(1);                           // diff 4
  EXPECT_TRUE(limiter.can_sample(4, 1));              // diff 0
  EXPECT_FALSE(limiter.can_sample(5, 1));             // diff -1
}

TEST(RateLimiterTest, DiffBoundsAreTheOffsetPlusMinusTheBuffer) {
  RateLimiter limiter(/*samples_per_insert=*/2.5, /*min_size=*/8, /*error_buffer=*/3.0);
  EXPECT_DOUBLE_EQ(limiter.min_diff(), 17.0);         // 2.5 * 8 - 3
  EXPECT_DOUBLE_EQ(limiter.max_diff(), 23.0);         // 2.5 * 8 + 3
}

TEST(RateLimiterTest, CountsWhatIsRecorded) {
  RateLimiter limiter(1.0, 1, 10.0);
  limiter.record_insert(3);
  limiter.record_insert(4);
  limiter.record_sample(5);
  EXPECT_EQ(limiter.inserts(), 7);
  EXPECT_EQ(limiter.samples(), 5);
}

// A greedy inserter (k transitions per message) and a greedy sampler (m per request) take
// turns; each does as much as the limiter allows, `insert_tries` and `sample_tries` times
// per round, so either side can be the faster one.
struct Simulation {
  double spi;
  int64_t min_size;
  double buffer;
  int64_t k;
  int64_t m;
  int insert_tries;
  int sample_tries;
};

struct Outcome {
  int64_t inserts = 0;
  int64_t samples = 0;
  bool deadlocked = false;
  bool left_bounds = false;  // diff outside [min_diff, max_diff] after sampling began
};

Outcome simulate(const Simulation& s, int64_t target_inserts) {
  RateLimiter limiter(s.spi, s.min_size, s.buffer);
  Outcome out;
  bool sampling = false;
  while (limiter.inserts() < target_inserts) {
    bool moved = false;
    for (int i = 0; i < s.insert_tries && limiter.can_insert(s.k); ++i) {
      limiter.record_insert(s.k);
      moved = true;
    }
    for (int i = 0; i < s.sample_tries && limiter.can_sample(s.m, limiter.inserts()); ++i) {
      limiter.record_sample(s.m);
      sampling = moved = true;
    }
    const double diff = double(limiter.inserts()) * s.spi - double(limiter.samples());
    if (sampling && (diff < limiter.min_diff() || diff > limiter.max_diff())) out.left_bounds = true;
    if (!moved) {
      out.deadlocked = true;
      break;
    }
  }
  out.inserts = limiter.inserts();
  out.samples = limiter.samples();
  return out;
}

TEST(RateLimiterTest, KeepsTheConfiguredRatioOverALongRun) {
  // Learner-like numbers: spi 8, inserts of 16, samples of 32, the buffer at twice the
  // smallest deadlock-free value (k * spi + m) / 2 = 80.
  for (const auto& [insert_tries, sample_tries] :
       std::initializer_list<std::pair<int, int>>{{1, 1}, {10, 1}, {1, 10}}) {
    const Simulation s{8.0, 256, 160.0, 16, 32, insert_tries, sample_tries};
    const Outcome o = simulate(s, 200000);
    SCOPED_TRACE(::testing::Message() << insert_tries << " insert tries, " << sample_tries << " sample tries");
    ASSERT_FALSE(o.deadlocked);
    EXPECT_FALSE(o.left_bounds);
    // inserts * spi - samples stays within offset +- buffer = 2048 +- 160 ...
    const double diff = double(o.inserts) * s.spi - double(o.samples);
    EXPECT_NEAR(diff, s.spi * double(s.min_size), s.buffer);
    // ... so the observed ratio converges to spi: here within (2048 + 160) / 200000.
    EXPECT_NEAR(double(o.samples) / double(o.inserts), s.spi, 0.012);
  }
}

TEST(RateLimiterTest, KeepsAFractionalRatioOverALongRun) {
  // Fewer samples than inserts: spi 0.25, inserts of 8, samples of 4; needed buffer (2 + 4) / 2 = 3.
  const Simulation s{0.25, 100, 8.0, 8, 4, 3, 1};
  const Outcome o = simulate(s, 100000);
  ASSERT_FALSE(o.deadlocked);
  EXPECT_FALSE(o.left_bounds);
  EXPECT_NEAR(double(o.samples) / double(o.inserts), 0.25, 0.001);  // (25 + 8) / 100000
}

TEST(RateLimiterTest, BothSidesCanWaitForeverWhenTheBufferIsTooSmall) {
  // The reason config refuses error_buffer < (k * spi + m) / 2: here 0 < (8 + 8) / 2.
  const Simulation s{1.0, /*min_size=*/8, /*buffer=*/0.0, /*k=*/8, /*m=*/8, 1, 1};
  const Outcome o = simulate(s, 1000);
  EXPECT_TRUE(o.deadlocked);
  EXPECT_EQ(o.inserts, 8);  // min_size reached, then (8 + 8) * 1 - 0 > max_diff 8
  EXPECT_EQ(o.samples, 0);  // 8 * 1 - (0 + 8) = 0 < min_diff 8
}

TEST(RateLimiterTest, AnInsertCrossingMinSizeMustFitUnderMaxDiff) {
  // Why config also asks for error_buffer >= (k - 1) * spi: (8 * 1 + 1) / 2 = 4.5 covers the
  // steady state, yet with 8 of min_size 10 stored the next insert of 8 waits (diff would
  // be 16 > max_diff 14.5) while samples wait for min_size.
  RateLimiter limiter(/*samples_per_insert=*/1.0, /*min_size=*/10, /*error_buffer=*/4.5);
  limiter.record_insert(8);                           // inserts 8, stored 8
  EXPECT_FALSE(limiter.can_insert(8));                // 16 > 10 and 16 * 1 - 0 > 14.5
  EXPECT_FALSE(limiter.can_sample(1, /*stored=*/8));  // 8 < min_size
  RateLimiter wide(1.0, 10, /*error_buffer=*/7.0);    // (8 - 1) * 1
  wide.record_insert(9);                              // the worst case: min_size - 1 stored
  EXPECT_TRUE(wide.can_insert(8));                    // 17 * 1 - 0 <= 10 + 7
}

TEST(RateLimiterTest, RejectsNonPositiveSamplesPerInsert) {
  EXPECT_THROW(RateLimiter(0.0, 1, 1.0), std::invalid_argument);
  EXPECT_THROW(RateLimiter(-1.0, 1, 1.0), std::invalid_argument);
  EXPECT_THROW(RateLimiter(std::nan(""), 1, 1.0), std::invalid_argument);
}

TEST(RateLimiterTest, RejectsMinSizeBelowOne) {
  EXPECT_THROW(RateLimiter(1.0, 0, 1.0), std::invalid_argument);
  EXPECT_THROW(RateLimiter(1.0, -3, 1.0), std::invalid_argument);
}

TEST(RateLimiterTest, RejectsNegativeErrorBuffer) {
  EXPECT_THROW(RateLimiter(1.0, 1, -0.5), std::invalid_argument);
  EXPECT_THROW(RateLimiter(1.0, 1, std::nan("")), std::invalid_argument);
}

TEST(RateLimiterTest, AcceptsAZeroErrorBuffer) {
  EXPECT_NO_THROW(RateLimiter(1.0, 1, 0.0));  // legal, if deadlock-prone (config refuses it)
}

TEST(RateLimiterTest, RejectionNamesTheOffendingValue) {
  try {
    RateLimiter limiter(1.0, 0, 1.0);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("min_size"), std::string::npos) << e.what();
  }
}

TEST(RateLimiterTest, LearnerSideOnlyNeverHoldsInsertsButStillPacesSamples) {
  // offset = 2, min_diff = 0; the insert side is gone.
  RateLimiter limiter(1.0, /*min_size=*/2, /*error_buffer=*/2.0, RateLimit::kLearner);
  limiter.record_insert(1000000);                     // far beyond any max_diff
  EXPECT_TRUE(limiter.can_insert(1000000));
  EXPECT_TRUE(limiter.can_sample(999998, 1000000));   // diff 1000000 - 999998 = 2 >= 0
  EXPECT_FALSE(limiter.can_sample(1000001, 1000000)); // diff -1 < 0: the learner waits
  limiter.record_sample(1000000);                     // diff 0
  EXPECT_FALSE(limiter.can_sample(1, 1000000));
  limiter.record_insert(1);                           // diff 1
  EXPECT_TRUE(limiter.can_sample(1, 1000001));
}

TEST(RateLimiterTest, OffHoldsNeitherSideOnceMinSizeIsStored) {
  RateLimiter limiter(1.0, /*min_size=*/2, /*error_buffer=*/0.0, RateLimit::kOff);
  EXPECT_FALSE(limiter.can_sample(1, /*stored=*/1));  // min_size still holds
  limiter.record_insert(2);
  limiter.record_sample(1e9);                         // far ahead of the ratio
  EXPECT_TRUE(limiter.can_sample(1e9, 2));
  EXPECT_TRUE(limiter.can_insert(1000000));
}

TEST(RateLimiterTest, RefusesAConfigurationThatWouldDeadlock) {
  // Inserts of 8, samples of 8, spi 1: the buffer must be (8 * 1 + 8) / 2 = 8; 0 deadlocks
  // (the simulation above shows how).
  const RequestSizes sizes{/*max_insert=*/8, /*max_sample=*/8};
  try {
    RateLimiter limiter(1.0, /*min_size=*/8, /*error_buffer=*/0.0, RateLimit::kBoth, sizes);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("block each other forever"));
    EXPECT_THAT(e.what(), HasSubstr("at least 8 = (8 * 1 + 8) / 2"));
  }
  EXPECT_NO_THROW(RateLimiter(1.0, 8, /*error_buffer=*/8.0, RateLimit::kBoth, sizes));  // the smallest sound one
}

TEST(RateLimiterTest, RefusesABufferThatBlocksTheInsertCrossingMinSize) {
  // Inserts of 8, samples of 1, spi 1: 4.5 covers the steady state, the fill needs 7.
  const auto reason = RateLimiter::check(1.0, /*min_size=*/10, /*error_buffer=*/4.5, RateLimit::kBoth, {8, 1});
  ASSERT_TRUE(reason);
  EXPECT_THAT(*reason, HasSubstr("before min_size 10"));
  EXPECT_THAT(*reason, HasSubstr("at least 7 = (8 - 1) * 1"));
  EXPECT_FALSE(RateLimiter::check(1.0, 10, /*error_buffer=*/7.0, RateLimit::kBoth, {8, 1}));
}

TEST(RateLimiterTest, AOneSidedLimiterCannotDeadlock) {
  // Inserts never wait: any buffer is sound however large the requests.
  EXPECT_FALSE(RateLimiter::check(1.0, 8, 0.0, RateLimit::kLearner, {4096, 65536}));
  EXPECT_FALSE(RateLimiter::check(1.0, 8, 0.0, RateLimit::kOff, {4096, 65536}));
}

TEST(RateLimiterTest, CheckNamesBadParametersToo) {
  const auto reason = RateLimiter::check(1.0, /*min_size=*/0, 1.0, RateLimit::kBoth, {});
  ASSERT_TRUE(reason);
  EXPECT_THAT(*reason, HasSubstr("min_size"));
}

}  // namespace
}  // namespace polyak::replay
