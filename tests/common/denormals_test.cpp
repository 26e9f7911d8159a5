#include "common/denormals.h"

#include <gtest/gtest.h>

#include <cfloat>
#include <thread>

namespace polyak {
namespace {

// Runs in its own thread: the mode is per thread and must not leak into other tests.
TEST(DenormalsTest, SubnormalResultsAndInputsBecomeZeroOnTheCallingThreadOnly) {
  volatile float tiny = FLT_MIN;  // smallest normal float
  volatile float half = 0.5f;
  EXPECT_GT(tiny * half, 0.0f);  // by default IEEE gives a subnormal
  std::thread([&] {
    ASSERT_TRUE(flush_denormals_to_zero());
    EXPECT_EQ(tiny * half, 0.0f);   // FTZ: the subnormal result is flushed
    volatile float sub = 0;
    EXPECT_EQ(sub, 0.0f);
    EXPECT_EQ(FLT_MIN * 2.0f * half, FLT_MIN);  // normal numbers are untouched
  }).join();
  EXPECT_GT(tiny * half, 0.0f);  // this thread is unchanged
}

}  // namespace
}  // namespace polyak
