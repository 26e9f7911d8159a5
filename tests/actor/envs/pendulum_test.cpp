#include "actor/envs/pendulum.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "tests/actor/envs/reference_csv.h"

namespace polyak {
namespace {

using testing::Csv;


void expect_matches_reference(int seed) {
  Pendulum env;
  testing::expect_matches_gymnasium_reference(env, seed, [](std::size_t) {});
}

TEST(PendulumTest, MatchesGymnasiumReferenceFromRecordedStateSeed0) { expect_matches_reference(0); }
TEST(PendulumTest, MatchesGymnasiumReferenceFromRecordedStateSeed1) { expect_matches_reference(1); }
TEST(PendulumTest, MatchesGymnasiumReferenceFromRecordedStateSeed2) { expect_matches_reference(2); }

// reset(seed) draws NumPy's default_rng(seed) stream as Gymnasium does: the whole reference
// follows from the seed alone.
TEST(PendulumTest, MatchesGymnasiumReferenceFromItsSeedAlone) {
  for (int seed = 0; seed < 3; ++seed) {
    Pendulum env;
    testing::expect_matches_gymnasium_reference(env, seed, [](std::size_t) {}, testing::Start::kSeed);
  }
}

// Later resets without a seed go on in the same stream, as Gymnasium's do: the second
// episode after reset(seed=0) starts at the stream's third and fourth uniform draws
// (np::Generator, itself held to NumPy in tests/common/numpy_random_test.cpp).
TEST(PendulumTest, AnUnseededResetContinuesTheSeedsStream) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.reset(0, obs);
  env.reset(std::nullopt, obs);
  np::Generator g(0);
  g.uniform(-std::numbers::pi, std::numbers::pi);
  g.uniform(-1.0, 1.0);
  EXPECT_EQ(env.state()[0], g.uniform(-std::numbers::pi, std::numbers::pi));
  EXPECT_EQ(env.state()[1], g.uniform(-1.0, 1.0));
}

TEST(PendulumTest, HasGymnasiumSpacesAndTimeLimit) {
  Pendulum env;
  EXPECT_EQ(env.id(), "Pendulum-v1");
  EXPECT_EQ(env.observation_space().low, (std::vector<float>{-1, -1, -8}));
  EXPECT_EQ(env.observation_space().high, (std::vector<float>{1, 1, 8}));
  EXPECT_EQ(env.action_space().low, (std::vector<float>{-2}));
  EXPECT_EQ(env.action_space().high, (std::vector<float>{2}));
  EXPECT_EQ(env.max_episode_steps(), 200);
  EXPECT_EQ(env.state_names(), (std::vector<std::string>{"theta", "theta_dot"}));
}

TEST(PendulumTest, TruncatesAtStep200WithoutTerminating) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.reset(3, obs);
  const std::array<float, 1> action{0.0f};
  for (int t = 1; t <= 199; ++t) {
    const StepResult result = env.step(action, obs);
    ASSERT_FALSE(result.truncated) << "t = " << t;
    ASSERT_FALSE(result.terminated) << "t = " << t;
  }
  const StepResult last = env.step(action, obs);
  EXPECT_TRUE(last.truncated);
  EXPECT_FALSE(last.terminated);
}

TEST(PendulumTest, ResetRestartsTheTimeLimit) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.reset(3, obs);
  const std::array<float, 1> action{0.0f};
  for (int t = 1; t <= 150; ++t) env.step(action, obs);
  env.reset(std::nullopt, obs);
  for (int t = 1; t <= 199; ++t) ASSERT_FALSE(env.step(action, obs).truncated) << "t = " << t;
  EXPECT_TRUE(env.step(action, obs).truncated);
}

TEST(PendulumTest, ClipsTorqueToTwoBeforeDynamicsAndCost) {
  Pendulum clipped;
  Pendulum exact;
  std::array<float, 3> obs_clipped{};
  std::array<float, 3> obs_exact{};
  const std::array<double, 2> start{0.5, -0.3};
  clipped.set_state(start, obs_clipped);
  exact.set_state(start, obs_exact);

  const std::array<float, 1> too_much{5.0f};
  const std::array<float, 1> limit{2.0f};
  const StepResult r_clipped = clipped.step(too_much, obs_clipped);
  const StepResult r_exact = exact.step(limit, obs_exact);
  EXPECT_EQ(obs_clipped, obs_exact);
  EXPECT_EQ(r_clipped.reward, r_exact.reward);  // the cost has 0.001 * 2^2, not 0.001 * 5^2
  EXPECT_EQ(clipped.state(), exact.state());

  const std::array<float, 1> too_little{-7.0f};
  const std::array<float, 1> lower{-2.0f};
  EXPECT_EQ(clipped.step(too_little, obs_clipped).reward, exact.step(lower, obs_exact).reward);
  EXPECT_EQ(obs_clipped, obs_exact);
}

TEST(PendulumTest, CostsTheNormalisedAngleOfTheStateBeforeTheStep) {
  Pendulum env;
  std::array<float, 3> obs{};
  const std::array<float, 1> action{1.0f};
  // theta = 0.5 + 4 pi is 0.5 after angle_normalize; the step costs 0.5^2 + 0.1 * 0.2^2 + 0.001.
  env.set_state(std::array<double, 2>{0.5 + 4 * std::numbers::pi, 0.2}, obs);
  EXPECT_NEAR(env.step(action, obs).reward, -(0.25 + 0.1 * 0.04 + 0.001), 1e-12);
  // theta = -3 pi normalises to -pi or pi: the cost is pi^2.
  env.set_state(std::array<double, 2>{-3 * std::numbers::pi, 0.0}, obs);
  EXPECT_NEAR(env.step(action, obs).reward, -(std::numbers::pi * std::numbers::pi + 0.001), 1e-9);
}

TEST(PendulumTest, ClipsAngularVelocityToEight) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.set_state(std::array<double, 2>{std::numbers::pi / 2, 7.9}, obs);
  const std::array<float, 1> action{2.0f};
  env.step(action, obs);
  EXPECT_EQ(env.state()[1], 8.0);
  EXPECT_EQ(obs[2], 8.0f);
  EXPECT_DOUBLE_EQ(env.state()[0], std::numbers::pi / 2 + 8.0 * 0.05);
}

TEST(PendulumTest, ResetDrawsStateFromGymnasiumBounds) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.reset(11, obs);
  for (int episode = 0; episode < 1000; ++episode) {
    env.reset(std::nullopt, obs);
    ASSERT_GE(env.state()[0], -std::numbers::pi);
    ASSERT_LE(env.state()[0], std::numbers::pi);
    ASSERT_GE(env.state()[1], -1.0);
    ASSERT_LE(env.state()[1], 1.0);
    ASSERT_FLOAT_EQ(obs[0], std::cos(env.state()[0]));
    ASSERT_FLOAT_EQ(obs[1], std::sin(env.state()[0]));
    ASSERT_FLOAT_EQ(obs[2], env.state()[1]);
  }
}

std::vector<float> episode_trace(Pendulum& env, uint64_t seed) {
  std::vector<float> trace;
  std::array<float, 3> obs{};
  env.reset(seed, obs);
  trace.insert(trace.end(), obs.begin(), obs.end());
  const std::array<float, 1> action{0.7f};
  for (int t = 0; t < 200; ++t) {
    const StepResult result = env.step(action, obs);
    trace.insert(trace.end(), obs.begin(), obs.end());
    trace.push_back(static_cast<float>(result.reward));
  }
  return trace;
}

TEST(PendulumTest, SameSeedGivesSameEpisode) {
  Pendulum a;
  Pendulum b;
  EXPECT_EQ(episode_trace(a, 42), episode_trace(b, 42));
  EXPECT_EQ(episode_trace(a, 42), episode_trace(a, 42));  // reseeding restarts the stream
}

TEST(PendulumTest, DifferentSeedsGiveDifferentResetStates) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.reset(1, obs);
  const auto first = env.state();
  env.reset(2, obs);
  EXPECT_NE(env.state(), first);
  env.reset(std::nullopt, obs);  // continuing the stream also gives a new state
  EXPECT_NE(env.state(), first);
}

TEST(PendulumTest, RefusesWrongSizesAndStepBeforeReset) {
  Pendulum env;
  std::array<float, 3> obs{};
  const std::array<float, 1> action{0.0f};
  EXPECT_THROW(env.step(action, obs), std::logic_error);
  const std::array<double, 3> three{0, 0, 0};
  EXPECT_THROW(env.set_state(three, obs), std::invalid_argument);
  try {
    const std::array<double, 1> one{0};
    env.set_state(one, obs);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("theta, theta_dot"), std::string::npos) << e.what();
  }
  env.reset(0, obs);
  const std::array<float, 2> two_actions{0, 0};
  EXPECT_THROW(env.step(two_actions, obs), std::invalid_argument);
  std::array<float, 2> small_obs{};
  EXPECT_THROW(env.step(action, small_obs), std::invalid_argument);
}

}  // namespace
}  // namespace polyak
