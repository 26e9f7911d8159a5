#include "common/nn/polyak.h"

#include <gtest/gtest.h>

#include <limits>
#include <stdexcept>
#include <vector>

namespace polyak::nn {
namespace {

TEST(PolyakAverageTest, MovesTargetTauOfTheWayToSource) {
  std::vector<float> target = {8.0f, 0.0f, -4.0f};
  const std::vector<float> source = {4.0f, 2.0f, 4.0f};
  polyak_average(target, source, 0.25f);
  // 0.25 * 4 + 0.75 * 8 = 7;  0.25 * 2 + 0 = 0.5;  0.25 * 4 + 0.75 * -4 = -2.
  EXPECT_EQ(target, (std::vector<float>{7.0f, 0.5f, -2.0f}));
}

TEST(PolyakAverageTest, TauOneCopiesTheSource) {
  std::vector<float> target = {1.0f, 2.0f, 3.0f};
  const std::vector<float> source = {0.1f, -0.2f, 1e-30f};
  polyak_average(target, source, 1.0f);
  EXPECT_EQ(target, source);
}

TEST(PolyakAverageTest, TauZeroLeavesTheTarget) {
  std::vector<float> target = {0.1f, -0.2f, 1e-30f};
  const std::vector<float> before = target;
  polyak_average(target, std::vector<float>{5.0f, 6.0f, 7.0f}, 0.0f);
  EXPECT_EQ(target, before);
}

TEST(PolyakAverageTest, HandlesLongSpans) {
  // Longer than any vector register, with a ragged tail: TD3's tau = 0.005 everywhere.
  std::vector<float> target(1001, 1.0f);
  const std::vector<float> source(1001, 3.0f);
  polyak_average(target, source, 0.005f);
  for (float t : target) ASSERT_NEAR(t, 1.01f, 1e-6f);
}

TEST(PolyakAverageTest, RefusesMismatchedSizes) {
  std::vector<float> target(3);
  const std::vector<float> source(4);
  EXPECT_THROW(polyak_average(target, source, 0.5f), std::invalid_argument);
}

TEST(PolyakAverageTest, RefusesTauOutsideZeroToOne) {
  std::vector<float> target(3);
  const std::vector<float> source(3);
  EXPECT_THROW(polyak_average(target, source, -0.01f), std::invalid_argument);
  EXPECT_THROW(polyak_average(target, source, 1.01f), std::invalid_argument);
  EXPECT_THROW(polyak_average(target, source, std::numeric_limits<float>::quiet_NaN()),
               std::invalid_argument);
}

}  // namespace
}  // namespace polyak::nn
