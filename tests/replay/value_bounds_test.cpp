// The bounds a shard checks inserts against, as derived from an environment's spec and the
// config (replay/value_bounds.h).
#include "replay/value_bounds.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <limits>
#include <stdexcept>

namespace polyak::replay {
namespace {

using ::testing::ElementsAre;
using ::testing::FloatNear;
using ::testing::HasSubstr;

TEST(ValueBoundsTest, PendulumsRewardBoundIsTenTimesItsDocumentedWorstStep) {
  const ValueBounds b = derive_value_bounds(env_spec("Pendulum-v1"), 0, 0, /*n_step=*/1, /*gamma=*/0.99);
  EXPECT_NEAR(b.max_abs_reward, 162.736044, 1e-3);  // 10 x 16.2736044 (Gymnasium's pendulum docs)
}

TEST(ValueBoundsTest, AnNStepRewardBoundGrowsWithTheDiscountedWeightOfNRewards) {
  const ValueBounds b = derive_value_bounds(env_spec("Pendulum-v1"), 0, 0, /*n_step=*/3, /*gamma=*/0.5);
  EXPECT_NEAR(b.max_abs_reward, 162.736044 * (1 + 0.5 + 0.25), 1e-3);
}

TEST(ValueBoundsTest, AnEnvironmentWithoutADocumentedRangeGetsTheGenerousDefault) {
  const ValueBounds b = derive_value_bounds(env_spec("BipedalWalker-v3"), 0, 0, 1, 0.99);
  EXPECT_FLOAT_EQ(b.max_abs_reward, float(kBoundMargin * kDefaultMaxAbsStepReward));  // 10 x 1000
  EXPECT_EQ(max_abs_step_reward(env_spec("MountainCarContinuous-v0")), 100.0);          // the goal's +100
}

TEST(ValueBoundsTest, ObservationBoundsAreTenTimesEachColumnsWidestBound) {
  const ValueBounds b = derive_value_bounds(env_spec("Pendulum-v1"), 0, 0, 1, 0.99);
  // Pendulum's observation space: cos, sin in [-1, 1], angular velocity in [-8, 8].
  EXPECT_THAT(b.max_abs_obs, ElementsAre(10.0f, 10.0f, 80.0f));
}

TEST(ValueBoundsTest, AnUnboundedObservationColumnGetsAFiniteBound) {
  EnvSpec spec = env_spec("Pendulum-v1");
  spec.observation.low[1] = -std::numeric_limits<float>::infinity();
  const ValueBounds b = derive_value_bounds(spec, 0, 0, 1, 0.99);
  EXPECT_THAT(b.max_abs_obs, ElementsAre(10.0f, float(kUnboundedObsBound), 80.0f));
}

TEST(ValueBoundsTest, ConfiguredBoundsAreUsedAsGivenForEveryColumn) {
  const ValueBounds b = derive_value_bounds(env_spec("Pendulum-v1"), /*max_abs_reward=*/5, /*max_abs_obs=*/2, 3, 0.99);
  EXPECT_FLOAT_EQ(b.max_abs_reward, 5.0f);  // the n-step return's bound, not scaled again
  EXPECT_THAT(b.max_abs_obs, ElementsAre(2.0f, 2.0f, 2.0f));
}

TEST(ValueBoundsTest, RefusesANegativeOrNonFiniteBoundNamingTheKey) {
  const EnvSpec& spec = env_spec("Pendulum-v1");
  try {
    derive_value_bounds(spec, -1, 0, 1, 0.99);
    FAIL() << "accepted a negative bound";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("replay.max_abs_reward = -1"));
    EXPECT_THAT(e.what(), HasSubstr("allowed: 0 (derived from the environment) or a finite bound > 0"));
  }
  EXPECT_THROW(derive_value_bounds(spec, 0, std::numeric_limits<double>::infinity(), 1, 0.99), std::invalid_argument);
}

}  // namespace
}  // namespace polyak::replay
