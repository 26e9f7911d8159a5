// LogLimiter: the first event of a kind is logged, then at most one a second, the next
// logged line saying how many went unmentioned.
#include "common/log_limiter.h"

#include <gtest/gtest.h>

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

TEST(LogLimiterTest, AFloodLogsOneLineAnInterval) {
  LogLimiter limiter(1.0);
  int lines = 0;
  for (int i = 0; i < 100000; ++i) lines += limiter.admit(i * 1e-4);  // 100k events over 10 s
  EXPECT_EQ(lines, 10);                      // at 0, 1, ..., 9 s
  EXPECT_EQ(limiter.events(), 100000u);
}

}  // namespace
}  // namespace polyak
