// LogLimiter: the first event of a kind is logged, then at most one an interval (doubling
// while the events keep coming), the next logged line saying how many went unmentioned.
#include "common/log_limiter.h"

#include <gtest/gtest.h>

#include <vector>

namespace polyak {
namespace {

TEST(LogLimiterTest, LogsTheFirstEventThenAtMostOneAnIntervalCountingTheRest) {
  LogLimiter limiter(1.0);
  EXPECT_TRUE(limiter.admit(100.0));         // the first: logged
  EXPECT_EQ(limiter.unmentioned(), "");      // nothing dropped before it
  EXPECT_FALSE(limiter.admit(100.1));        // within the second: dropped
  EXPECT_FALSE(limiter.admit(100.9));        // dropped
  EXPECT_TRUE(limiter.admit(101.0));         // a second after the last line: logged ...
  EXPECT_EQ(limiter.unmentioned_count(), 2u);
  EXPECT_EQ(limiter.unmentioned(), " (2 more since the last warning)");  // ... naming the 2 dropped
  EXPECT_TRUE(limiter.admit(5000.0));        // long after: logged, none dropped since
  EXPECT_EQ(limiter.unmentioned(), "");
  EXPECT_EQ(limiter.events(), 5u);           // every event counted
}

TEST(LogLimiterTest, AFloodThatGoesOnIsLoggedEverTwiceAsRarelyUpToTheMaximumInterval) {
  LogLimiter limiter(1.0, 60.0);
  std::vector<double> lines;
  for (int i = 0; i < 600 * 1024; ++i) {  // 1024 events a second for 600 s (exact binary times)
    const double t = i / 1024.0;
    if (limiter.admit(t)) lines.push_back(t);
  }
  // At 0, then intervals 1, 2, 4, 8, 16, 32, then 60 s: 0, 1, 3, 7, 15, 31, 63, 123, ..., 543.
  const std::vector<double> expected = {0, 1, 3, 7, 15, 31, 63, 123, 183, 243, 303, 363, 423, 483, 543};
  ASSERT_EQ(lines.size(), expected.size());
  for (size_t k = 0; k < lines.size(); ++k) EXPECT_EQ(lines[k], expected[k]) << "line " << k;
  EXPECT_EQ(limiter.events(), 600u * 1024u);
}

TEST(LogLimiterTest, AWholeQuietIntervalAfterAFloodSetsTheIntervalBackToItsBase) {
  LogLimiter limiter(1.0, 60.0);
  for (int i = 0; i < 8 * 1024; ++i) limiter.admit(i / 1024.0);  // lines at 0, 1, 3, 7: the interval is now 8 s
  EXPECT_FALSE(limiter.admit(14.0));   // within 8 s of the line at 7
  EXPECT_TRUE(limiter.admit(15.0));    // 8 s after it, with one dropped: the interval doubles to 16
  EXPECT_EQ(limiter.unmentioned_count(), 1023u + 1u);  // those after 7 s, and 14.0
  EXPECT_TRUE(limiter.admit(100.0));   // quiet since 15: logged, nothing dropped ...
  EXPECT_EQ(limiter.unmentioned(), "");
  EXPECT_FALSE(limiter.admit(100.5));  // ... and the interval is 1 s again
  EXPECT_TRUE(limiter.admit(101.0));
}

}  // namespace
}  // namespace polyak
