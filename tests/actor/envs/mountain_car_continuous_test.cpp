#include "actor/envs/mountain_car_continuous.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/actor/envs/reference_csv.h"

namespace polyak {
namespace {

using testing::Csv;


// Gymnasium stores MountainCar's state as float32 after a step: the values are float32 exactly.
void expect_matches_reference(int seed) {
  MountainCarContinuous env;
  testing::expect_matches_gymnasium_reference(env, seed, [&](std::size_t) {
    EXPECT_EQ(env.state()[0], static_cast<double>(static_cast<float>(env.state()[0])));
    EXPECT_EQ(env.state()[1], static_cast<double>(static_cast<float>(env.state()[1])));
  });
}

TEST(MountainCarContinuousTest, MatchesGymnasiumReferenceFromRecordedStateSeed0) {
  expect_matches_reference(0);
}
TEST(MountainCarContinuousTest, MatchesGymnasiumReferenceFromRecordedStateSeed1) {
  expect_matches_reference(1);
}
TEST(MountainCarContinuousTest, MatchesGymnasiumReferenceFromRecordedStateSeed2) {
  expect_matches_reference(2);
}
// reset(seed) draws NumPy's default_rng(seed) stream as Gymnasium does.
TEST(MountainCarContinuousTest, MatchesGymnasiumReferenceFromItsSeedAlone) {
  for (int seed = 0; seed < 3; ++seed) {
    MountainCarContinuous env;
    testing::expect_matches_gymnasium_reference(env, seed, [](std::size_t) {}, testing::Start::kSeed);
  }
}

TEST(MountainCarContinuousTest, HasGymnasiumSpacesAndTimeLimit) {
  MountainCarContinuous env;
  EXPECT_EQ(env.id(), "MountainCarContinuous-v0");
  EXPECT_EQ(env.observation_space().low, (std::vector<float>{-1.2f, -0.07f}));
  EXPECT_EQ(env.observation_space().high, (std::vector<float>{0.6f, 0.07f}));
  EXPECT_EQ(env.action_space().low, (std::vector<float>{-1.0f}));
  EXPECT_EQ(env.action_space().high, (std::vector<float>{1.0f}));
  EXPECT_EQ(env.max_episode_steps(), 999);
  EXPECT_EQ(env.state_names(), (std::vector<std::string>{"position", "velocity"}));
}

TEST(MountainCarContinuousTest, TruncatesAtStep999WithoutTerminating) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.reset(5, obs);
  const std::array<float, 1> coast{0.0f};  // without power the car never leaves the valley
  for (int t = 1; t <= 998; ++t) {
    const StepResult result = env.step(coast, obs);
    ASSERT_FALSE(result.truncated) << "t = " << t;
    ASSERT_FALSE(result.terminated) << "t = " << t;
    ASSERT_EQ(result.reward, 0.0) << "t = " << t;
  }
  const StepResult last = env.step(coast, obs);
  EXPECT_TRUE(last.truncated);
  EXPECT_FALSE(last.terminated);
}

TEST(MountainCarContinuousTest, ReachingTheGoalTerminatesWithReward100) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.set_state(std::array<double, 2>{0.44, 0.02}, obs);
  const std::array<float, 1> push{0.5f};
  const StepResult result = env.step(push, obs);
  EXPECT_TRUE(result.terminated);
  EXPECT_FALSE(result.truncated);
  EXPECT_DOUBLE_EQ(result.reward, 100.0 - 0.1 * 0.25);
  EXPECT_GE(obs[0], 0.45f);
}

TEST(MountainCarContinuousTest, GoalNeedsNonNegativeVelocity) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  // Past the flag but rolling back: 0.5 - 0.0025 cos(1.5) - ... stays >= 0.45, velocity < 0.
  env.set_state(std::array<double, 2>{0.5, -0.01}, obs);
  const std::array<float, 1> none{0.0f};
  const StepResult result = env.step(none, obs);
  EXPECT_GE(obs[0], 0.45f);
  EXPECT_LT(obs[1], 0.0f);
  EXPECT_FALSE(result.terminated);
  EXPECT_EQ(result.reward, 0.0);
}

TEST(MountainCarContinuousTest, LeftWallStopsALeftwardCar) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.set_state(std::array<double, 2>{-1.19, -0.05}, obs);
  const std::array<float, 1> left{-1.0f};
  const StepResult result = env.step(left, obs);
  EXPECT_EQ(obs[0], -1.2f);
  EXPECT_EQ(obs[1], 0.0f);
  EXPECT_EQ(env.state()[1], 0.0);
  EXPECT_FALSE(result.terminated);
}

TEST(MountainCarContinuousTest, ClipsVelocityToMaxSpeed) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.set_state(std::array<double, 2>{-0.5, 0.0699}, obs);
  const std::array<float, 1> push{1.0f};
  env.step(push, obs);
  EXPECT_EQ(obs[1], 0.07f);
  EXPECT_EQ(env.state()[1], static_cast<double>(0.07f));
}

TEST(MountainCarContinuousTest, ClipsForceButPenalisesTheUnclippedAction) {
  MountainCarContinuous big;
  MountainCarContinuous unit;
  std::array<float, 2> obs_big{};
  std::array<float, 2> obs_unit{};
  const std::array<double, 2> start{-0.5, 0.0};
  big.set_state(start, obs_big);
  unit.set_state(start, obs_unit);
  const std::array<float, 1> three{3.0f};
  const std::array<float, 1> one{1.0f};
  const StepResult r_big = big.step(three, obs_big);
  const StepResult r_unit = unit.step(one, obs_unit);
  EXPECT_EQ(obs_big, obs_unit);               // the force is clipped to 1
  EXPECT_DOUBLE_EQ(r_big.reward, -0.1 * 9);   // the penalty is 0.1 * 3^2
  EXPECT_DOUBLE_EQ(r_unit.reward, -0.1 * 1);
}

TEST(MountainCarContinuousTest, ResetDrawsPositionInGymnasiumRangeAtRest) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.reset(9, obs);
  for (int episode = 0; episode < 1000; ++episode) {
    env.reset(std::nullopt, obs);
    ASSERT_GE(env.state()[0], -0.6);
    ASSERT_LT(env.state()[0], -0.4);
    ASSERT_EQ(env.state()[1], 0.0);
    ASSERT_EQ(obs[0], static_cast<float>(env.state()[0]));
    ASSERT_EQ(obs[1], 0.0f);
  }
}

std::vector<float> episode_trace(MountainCarContinuous& env, uint64_t seed) {
  std::vector<float> trace;
  std::array<float, 2> obs{};
  env.reset(seed, obs);
  trace.insert(trace.end(), obs.begin(), obs.end());
  const std::array<float, 1> action{0.3f};
  for (int t = 0; t < 300; ++t) {
    const StepResult result = env.step(action, obs);
    trace.insert(trace.end(), obs.begin(), obs.end());
    trace.push_back(static_cast<float>(result.reward));
  }
  return trace;
}

TEST(MountainCarContinuousTest, SameSeedGivesSameEpisode) {
  MountainCarContinuous a;
  MountainCarContinuous b;
  EXPECT_EQ(episode_trace(a, 42), episode_trace(b, 42));
  EXPECT_EQ(episode_trace(a, 42), episode_trace(a, 42));  // reseeding restarts the stream
}

TEST(MountainCarContinuousTest, DifferentSeedsGiveDifferentResetStates) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.reset(1, obs);
  const auto first = env.state();
  env.reset(2, obs);
  EXPECT_NE(env.state(), first);
}

TEST(MountainCarContinuousTest, RefusesWrongSizesAndStepBeforeReset) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  const std::array<float, 1> action{0.0f};
  EXPECT_THROW(env.step(action, obs), std::logic_error);
  try {
    const std::array<double, 3> three{0, 0, 0};
    env.set_state(three, obs);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("position, velocity"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace polyak
