// The spec registry: spaces, time limits and thresholds as Gymnasium registers them, read
// without constructing an environment.
#include "actor/envs/spec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <stdexcept>

namespace polyak {
namespace {

TEST(EnvSpecTest, TimeLimitsAndThresholdsAreGymnasiumsRegistrations) {
  // gymnasium/envs/__init__.py
  EXPECT_EQ(env_spec("Pendulum-v1").max_episode_steps, 200);
  EXPECT_FALSE(env_spec("Pendulum-v1").reward_threshold.has_value());
  EXPECT_EQ(env_spec("MountainCarContinuous-v0").max_episode_steps, 999);
  EXPECT_EQ(env_spec("MountainCarContinuous-v0").reward_threshold, 90.0);
  EXPECT_EQ(env_spec("LunarLanderContinuous-v3").max_episode_steps, 1000);
  EXPECT_EQ(env_spec("LunarLanderContinuous-v3").reward_threshold, 200.0);
  EXPECT_EQ(env_spec("BipedalWalker-v3").max_episode_steps, 1600);
  EXPECT_EQ(env_spec("BipedalWalkerHardcore-v3").max_episode_steps, 2000);
  EXPECT_EQ(env_spec("BipedalWalker-v3").reward_threshold, 300.0);
}

TEST(EnvSpecTest, SpacesHaveGymnasiumsSizesBoundsAndDtype) {
  const Space& pendulum = env_spec("Pendulum-v1").observation;
  EXPECT_EQ(pendulum.size(), 3);
  EXPECT_EQ(pendulum.high, (std::vector<float>{1.0f, 1.0f, 8.0f}));
  EXPECT_EQ(pendulum.dtype, Dtype::kFloat32);
  EXPECT_EQ(env_spec("Pendulum-v1").action.low, std::vector<float>{-2.0f});
  EXPECT_EQ(env_spec("MountainCarContinuous-v0").observation.high, (std::vector<float>{0.6f, 0.07f}));
  EXPECT_EQ(env_spec("LunarLanderContinuous-v3").observation.size(), 8);
  EXPECT_EQ(env_spec("LunarLanderContinuous-v3").action.size(), 2);
  const Space& walker = env_spec("BipedalWalker-v3").observation;
  ASSERT_EQ(walker.size(), 24);
  EXPECT_EQ(walker.high[0], float(std::numbers::pi));
  EXPECT_EQ(walker.low[8], 0.0f);  // contact, [-0.0, 5.0]
  EXPECT_TRUE(std::signbit(walker.low[8]));
  EXPECT_EQ(walker.high[23], 1.0f);  // the last lidar reading
  EXPECT_EQ(env_spec("BipedalWalker-v3").action.size(), 4);
  EXPECT_EQ(env_spec("BipedalWalker-v3").action.describe(), "Box(float32, [4])");
}

TEST(EnvSpecTest, IdsAreListedInTheRegistrysOrder) {
  EXPECT_EQ(env_ids(), (std::vector<std::string>{"Pendulum-v1", "MountainCarContinuous-v0", "LunarLanderContinuous-v3",
                                                 "BipedalWalker-v3", "BipedalWalkerHardcore-v3", "CarRacing-v3",
                                            "CarRacingDiscrete-v3"}));
  ASSERT_EQ(env_specs().size(), env_ids().size());
  for (size_t i = 0; i < env_specs().size(); ++i) EXPECT_EQ(env_specs()[i].id, env_ids()[i]);
}

TEST(EnvSpecTest, AnUnknownIdIsRefusedNamingTheKnownOnes) {
  try {
    (void)env_spec("CartPole-v1");
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_STREQ(e.what(),
                 "unknown environment 'CartPole-v1'; known: Pendulum-v1, MountainCarContinuous-v0, "
                 "LunarLanderContinuous-v3, BipedalWalker-v3, BipedalWalkerHardcore-v3, CarRacing-v3, "
                 "CarRacingDiscrete-v3");
  }
}

TEST(SpaceTest, DescribesBoxesAndDiscreteSpaces) {
  Space image;
  image.shape = {96, 96, 3};
  image.dtype = Dtype::kUint8;
  EXPECT_EQ(image.size(), 96 * 96 * 3);
  EXPECT_EQ(image.describe(), "Box(uint8, [96, 96, 3])");
  Space actions;
  actions.discrete_n = 5;
  EXPECT_TRUE(actions.is_discrete());
  EXPECT_EQ(actions.size(), 1);
  EXPECT_EQ(actions.describe(), "Discrete(5)");
}

}  // namespace
}  // namespace polyak
