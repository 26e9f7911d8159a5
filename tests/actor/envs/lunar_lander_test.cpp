#include "actor/envs/lunar_lander.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include "actor/render/canvas.h"
#include "common/rng.h"
#include "tests/actor/envs/reference_csv.h"
#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

using Obs = std::array<float, 8>;
using Action = std::array<float, 2>;

Action uniform_action(Rng& rng) {
  return {static_cast<float>(rng.uniform(-1.0, 1.0)), static_cast<float>(rng.uniform(-1.0, 1.0))};
}

// A proportional-derivative pilot written for these tests: it tilts towards target_x,
// holds the height target_y (observation units: 0 is the helipad, 1 is half the screen
// above it) and corrects the tilt with the side engines.
Action pilot(const Obs& s, double target_x, double target_y) {
  const double tilt_target = std::clamp(0.6 * (s[0] - target_x) + 1.2 * s[2], -0.35, 0.35);
  const double tilt_error = (tilt_target - s[4]) * 0.6 - s[5] * 1.1;
  const double climb = (target_y - s[1]) * 0.6 - s[3] * 0.6;
  return {static_cast<float>(std::clamp(climb * 20 - 1, -1.0, 1.0)),
          static_cast<float>(std::clamp(-tilt_error * 20, -1.0, 1.0))};
}

struct Episode {
  std::vector<Obs> observations;  // [0] after reset
  std::vector<double> rewards;
  double total = 0;
  int length = 0;
  bool terminated = false;
  bool truncated = false;
};

template <typename Policy>
Episode run_episode(LunarLanderContinuous& env, uint64_t seed, Policy&& policy) {
  Episode episode;
  Obs obs{};
  env.reset(seed, obs);
  episode.observations.push_back(obs);
  for (;;) {
    const Action action = policy(obs);
    const StepResult r = env.step(action, obs);
    episode.observations.push_back(obs);
    episode.rewards.push_back(r.reward);
    episode.total += r.reward;
    ++episode.length;
    if (r.terminated || r.truncated) {
      episode.terminated = r.terminated;
      episode.truncated = r.truncated;
      return episode;
    }
  }
}

Episode random_episode(LunarLanderContinuous& env, uint64_t seed, uint64_t action_seed) {
  Rng rng(action_seed);
  return run_episode(env, seed, [&](const Obs&) { return uniform_action(rng); });
}

bool same_bits(const Obs& a, const Obs& b) {
  return std::memcmp(a.data(), b.data(), sizeof(Obs)) == 0;
}

// reset(seed) draws Gymnasium's: NumPy's default_rng(seed) stream in Gymnasium's order.
// tests/data/LunarLanderContinuous-v3_resets.csv holds Gymnasium 1.4.0's own resets (made by
// tests/actor/envs/gymnasium_lunar_resets.py): the terrain is the same to the last bit, and
// so are the wind offsets drawn after the push. The first observation comes from one world
// step of Box2D 2.4 (Gymnasium: 2.3) under the same push: over these 20 seeds at most
// 2.9e-7 / 1.5e-6 apart in x / y (a float32 ulp or two), 1.4e-5 / 2.8e-5 in vx / vy, 1.2e-5
// in the angle and 2.4e-4 in the (20/FPS-scaled) angular velocity; the leg flags equal.
TEST(LunarLanderTest, ResetDrawsGymnasiumsTerrainPushAndWindForTheSameSeed) {
  const testing::Csv ref = testing::Csv::data("LunarLanderContinuous-v3_resets.csv");
  ASSERT_EQ(ref.rows(), 20u);
  for (std::size_t r = 0; r < ref.rows(); ++r) {
    const uint64_t seed = uint64_t(ref.number(r, "seed"));
    SCOPED_TRACE("seed " + std::to_string(seed));
    LunarLanderContinuous env;
    std::array<float, 8> obs{};
    env.reset(seed, obs);
    for (int i = 0; i < LunarLanderContinuous::kChunks; ++i) {
      EXPECT_EQ(env.terrain_y()[size_t(i)], ref.number(r, "smooth_y_" + std::to_string(i))) << "chunk " << i;
    }
    for (int i = 0; i < 8; ++i) {
      constexpr std::array<double, 8> kTolerance = {2e-6, 4e-6, 1e-4, 1e-4, 1e-4, 1e-3, 0, 0};
      EXPECT_NEAR(obs[size_t(i)], ref.number(r, "obs_" + std::to_string(i)), kTolerance[size_t(i)]) << "obs " << i;
    }
    LunarLanderOptions windy;
    windy.enable_wind = true;
    LunarLanderContinuous with_wind(windy);
    with_wind.reset(seed, obs);
    // The reset's internal step advances neither index (only step() does).
    EXPECT_EQ(with_wind.wind_idx(), int64_t(ref.number(r, "wind_idx")));
    EXPECT_EQ(with_wind.torque_idx(), int64_t(ref.number(r, "torque_idx")));
  }
}

TEST(LunarLanderTest, HasGymnasiumSpacesAndTimeLimit) {
  LunarLanderContinuous env;
  EXPECT_EQ(env.id(), "LunarLanderContinuous-v3");
  // LunarLander.__init__ (v3): float32 arrays.
  const float two_pi = static_cast<float>(2 * std::numbers::pi);
  EXPECT_EQ(env.observation_space().low,
            (std::vector<float>{-2.5f, -2.5f, -10, -10, -two_pi, -10, 0, 0}));
  EXPECT_EQ(env.observation_space().high,
            (std::vector<float>{2.5f, 2.5f, 10, 10, two_pi, 10, 1, 1}));
  EXPECT_EQ(env.action_space().low, (std::vector<float>{-1, -1}));
  EXPECT_EQ(env.action_space().high, (std::vector<float>{1, 1}));
  EXPECT_EQ(env.max_episode_steps(), 1000);
  EXPECT_EQ(env.frame_size(), (std::array<int, 2>{600, 400}));
}

TEST(LunarLanderTest, RefusesGravityOutsideGymnasiumsRange) {
  for (const double g : {-12.0, 0.0, 1.0, -20.0, std::nan("")}) {
    try {
      LunarLanderContinuous env(LunarLanderOptions{.gravity = g});
      FAIL() << "gravity " << g << " accepted";
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find("must be between -12 and 0"), std::string::npos)
          << e.what();
    }
  }
  EXPECT_NO_THROW(LunarLanderContinuous(LunarLanderOptions{.gravity = -11.99}));
  EXPECT_NO_THROW(LunarLanderContinuous(LunarLanderOptions{.gravity = -0.01}));
}

TEST(LunarLanderTest, OnlyWarnsAboutWindOutsideTheRecommendedRangesButRefusesNonFinite) {
  // Gymnasium only warns for these.
  EXPECT_NO_THROW(LunarLanderContinuous({.enable_wind = true, .wind_power = 25}));
  EXPECT_NO_THROW(LunarLanderContinuous({.enable_wind = true, .turbulence_power = -1}));
  EXPECT_THROW(LunarLanderContinuous({.wind_power = INFINITY}), std::invalid_argument);
  EXPECT_THROW(LunarLanderContinuous(LunarLanderOptions{.turbulence_power = std::nan("")}),
               std::invalid_argument);
}

TEST(LunarLanderTest, RefusesSetStateAndMisuse) {
  LunarLanderContinuous env;
  Obs obs{};
  EXPECT_TRUE(env.state_names().empty());
  const std::array<double, 2> state{1, 2};
  EXPECT_THROW(env.set_state(state, obs), std::invalid_argument);
  EXPECT_THROW(env.step(Action{}, obs), std::logic_error);  // before reset
  std::array<float, 7> short_obs{};
  EXPECT_THROW(env.reset(0, short_obs), std::invalid_argument);
  env.reset(0, obs);
  const std::array<float, 1> short_action{};
  EXPECT_THROW(env.step(short_action, obs), std::invalid_argument);
}

TEST(LunarLanderTest, ResetStartsAtTheTopCentreWithinBounds) {
  LunarLanderContinuous env;
  for (uint64_t seed = 0; seed < 20; ++seed) {
    Obs obs{};
    env.reset(seed, obs);
    // x = 10 units (the middle) after one step of the push; y ~ 13.3 units: (13.3 - 3.33 -
    // 0.6) / 6.67 = 1.4.
    EXPECT_NEAR(obs[0], 0.0, 0.02);
    EXPECT_NEAR(obs[1], 1.4, 0.05);
    for (int i = 0; i < 8; ++i) {
      EXPECT_GE(obs[i], env.observation_space().low[i]);
      EXPECT_LE(obs[i], env.observation_space().high[i]);
    }
    EXPECT_EQ(obs[6], 0.0f);
    EXPECT_EQ(obs[7], 0.0f);
    EXPECT_EQ(env.elapsed_steps(), 0);
    // The helipad chunks 4..6 are at 0.99 * H / 4 (smoothing by 0.33, not 1/3).
    for (int i = 4; i <= 6; ++i) EXPECT_NEAR(env.terrain_y()[i], 0.99 * 400.0 / 30 / 4, 1e-12);
    for (const double y : env.terrain_y()) {
      EXPECT_GE(y, 0.0);
      EXPECT_LE(y, 0.99 * 400.0 / 30 / 2);
    }
  }
}

TEST(LunarLanderTest, SameSeedGivesTheSameEpisodeBitForBit) {
  LunarLanderContinuous a, b;
  const Episode first = random_episode(a, 7, 100);
  random_episode(b, 3, 5);  // b has a different history before
  const Episode second = random_episode(b, 7, 100);
  const Episode again = random_episode(a, 7, 100);
  ASSERT_EQ(first.length, second.length);
  ASSERT_EQ(first.length, again.length);
  for (std::size_t t = 0; t < first.observations.size(); ++t) {
    EXPECT_TRUE(same_bits(first.observations[t], second.observations[t])) << "t = " << t;
    EXPECT_TRUE(same_bits(first.observations[t], again.observations[t])) << "t = " << t;
  }
  EXPECT_EQ(first.rewards, second.rewards);
  EXPECT_EQ(first.rewards, again.rewards);
}

TEST(LunarLanderTest, DifferentSeedsGiveDifferentTerrainAndStart) {
  LunarLanderContinuous env;
  Obs obs0{}, obs1{};
  env.reset(0, obs0);
  const auto terrain0 = env.terrain_y();
  env.reset(1, obs1);
  EXPECT_NE(env.terrain_y(), terrain0);
  EXPECT_FALSE(same_bits(obs0, obs1));
}

TEST(LunarLanderTest, ResetWithoutSeedContinuesTheStream) {
  LunarLanderContinuous a, b;
  Obs first{}, a_next{}, b_next{};
  a.reset(11, first);
  a.reset(std::nullopt, a_next);
  b.reset(11, b_next);
  b.reset(std::nullopt, b_next);
  EXPECT_TRUE(same_bits(a_next, b_next));
  EXPECT_FALSE(same_bits(first, a_next));
}

TEST(LunarLanderTest, ThrottlesFollowGymnasiumsContinuousSemantics) {
  LunarLanderContinuous env;
  Obs obs{};
  env.reset(0, obs);
  struct Case {
    Action action;
    double main, side;
  };
  const Case cases[] = {
      {{0.0f, 0.0f}, 0.0, 0.0},     // main needs a0 > 0, side |a1| > 0.5
      {{-0.7f, 0.5f}, 0.0, 0.0},    // a1 = 0.5 is not above 0.5
      {{0.5f, 0.75f}, 0.75, 0.75},  // (0.5 + 1) / 2; clip(|a1|, 0.5, 1)
      {{1e-6f, -0.6f}, (static_cast<double>(1e-6f) + 1) / 2, static_cast<double>(0.6f)},
      {{3.0f, -5.0f}, 1.0, 1.0},    // clipped to the box first
  };
  for (const Case& c : cases) {
    env.step(c.action, obs);
    EXPECT_DOUBLE_EQ(env.main_power(), c.main) << c.action[0];
    EXPECT_DOUBLE_EQ(env.side_power(), c.side) << c.action[1];
  }
}

TEST(LunarLanderTest, RewardIsShapingProgressMinusFuelAndTerminalBonus) {
  LunarLanderContinuous env;
  for (uint64_t seed = 0; seed < 10; ++seed) {
    SCOPED_TRACE("seed " + std::to_string(seed));
    Rng rng(1000 + seed);
    Obs obs{};
    env.reset(seed, obs);
    double previous = env.shaping();
    for (int t = 0;; ++t) {
      const StepResult r = env.step(uniform_action(rng), obs);
      // The documented terms, from the observation (float32, so to 1e-4).
      const double from_obs = -100 * std::hypot(double(obs[0]), double(obs[1])) -
                              100 * std::hypot(double(obs[2]), double(obs[3])) -
                              100 * std::abs(double(obs[4])) + 10 * obs[6] + 10 * obs[7];
      EXPECT_NEAR(env.shaping(), from_obs, 1e-3);
      if (r.terminated) {
        // -100 for a crash or leaving the screen, +100 for coming to rest.
        EXPECT_TRUE(r.reward == -100 || r.reward == 100) << r.reward;
        if (r.reward == -100) {
          EXPECT_TRUE(env.game_over() || std::abs(obs[0]) >= 1.0f);
        }
        if (r.reward == 100) {
          EXPECT_FALSE(env.lander_awake());
        }
        break;
      }
      ASSERT_FALSE(r.truncated);
      // As Python rounds it (and the environment, built with -ffp-contract=off): each product
      // rounded before it is subtracted; volatile keeps this file's compiler from fusing them.
      const volatile double main_fuel = env.main_power() * 0.30, side_fuel = env.side_power() * 0.03;
      double expected = env.shaping() - previous;
      expected -= main_fuel;
      expected -= side_fuel;
      EXPECT_EQ(r.reward, expected) << "t = " << t;
      previous = env.shaping();
    }
  }
}

TEST(LunarLanderTest, ZeroActionCrashesWellBeforeTheTimeLimit) {
  LunarLanderContinuous env;
  for (uint64_t seed = 0; seed < 10; ++seed) {
    const Episode e = run_episode(env, seed, [](const Obs&) { return Action{0, 0}; });
    EXPECT_TRUE(e.terminated) << seed;
    EXPECT_FALSE(e.truncated) << seed;
    EXPECT_EQ(e.rewards.back(), -100.0) << seed;
    EXPECT_TRUE(env.game_over()) << seed;
    EXPECT_LT(e.length, 200) << seed;  // a free fall from 13 units takes about 1.6 s
  }
}

TEST(LunarLanderTest, FullMainEngineKeepsItAirborneLongerThanFreeFall) {
  LunarLanderContinuous env;
  struct Flight {
    int airborne_steps;  // until the first ground contact or the end of the episode
    float start_y, highest_y;
    bool touched_ground;  // else it left the screen sideways (|x| >= 1) or ran out of time
  };
  const auto fly = [&](uint64_t seed, Action action) {
    Obs obs{};
    env.reset(seed, obs);
    Flight flight{0, obs[1], obs[1], false};
    for (;;) {
      const StepResult r = env.step(action, obs);
      ++flight.airborne_steps;
      flight.highest_y = std::max(flight.highest_y, obs[1]);
      flight.touched_ground = obs[6] > 0 || obs[7] > 0 || env.game_over();
      if (r.terminated || r.truncated || flight.touched_ground) return flight;
    }
  };
  for (uint64_t seed = 0; seed < 10; ++seed) {
    const Flight falling = fly(seed, {0, 0});
    const Flight thrusting = fly(seed, {1, 0});  // throttle 1: 13 * 4/30 per step lifts ~2 g
    EXPECT_TRUE(falling.touched_ground) << seed;
    // Under full thrust it either stays up longer or, pushed sideways by the initial random
    // force and the engine's dispersion, climbs out of the screen without landing.
    if (thrusting.touched_ground) {
      EXPECT_GT(thrusting.airborne_steps, falling.airborne_steps + 10) << seed;
    }
    EXPECT_GT(thrusting.highest_y, thrusting.start_y + 0.5f) << seed;  // it climbs
    EXPECT_LT(falling.highest_y, falling.start_y + 0.2f) << seed;      // the push barely lifts it
  }
}

TEST(LunarLanderTest, WindChangesTheTrajectory) {
  // wind_power = turbulence_power = 0 draws the same random numbers as real wind, so the
  // only difference is the force.
  LunarLanderContinuous calm({.enable_wind = true, .wind_power = 0, .turbulence_power = 0});
  LunarLanderContinuous windy({.enable_wind = true});
  LunarLanderContinuous still;
  const auto hover = [](const Obs& s) { return pilot(s, 0.0, 0.8); };
  const Episode a = run_episode(calm, 4, hover);
  const Episode b = run_episode(windy, 4, hover);
  EXPECT_EQ(calm.terrain_y(), windy.terrain_y());
  Obs obs{};
  still.reset(4, obs);
  EXPECT_EQ(still.terrain_y(), windy.terrain_y());  // the wind offsets are drawn after the terrain
  const std::size_t n = std::min(a.observations.size(), b.observations.size());
  ASSERT_GT(n, 50u);
  double max_dx = 0;
  for (std::size_t t = 0; t < n; ++t) {
    max_dx = std::max(max_dx, std::abs(double(a.observations[t][0]) - b.observations[t][0]));
  }
  EXPECT_GT(max_dx, 0.01);
}

TEST(LunarLanderTest, LeavingTheScreenSidewaysTerminatesWithMinus100) {
  LunarLanderContinuous env;
  for (uint64_t seed = 0; seed < 5; ++seed) {
    for (const double target : {-1.5, 1.5}) {
      const Episode e = run_episode(env, seed, [&](const Obs& s) { return pilot(s, target, 0.8); });
      EXPECT_TRUE(e.terminated) << seed;
      EXPECT_EQ(e.rewards.back(), -100.0) << seed;
      EXPECT_FALSE(env.game_over()) << seed;
      const float x = e.observations.back()[0];
      EXPECT_GE(std::abs(x), 1.0f) << seed;
      EXPECT_EQ(x > 0, target > 0) << seed;
    }
  }
}

TEST(LunarLanderTest, HoveringIsTruncatedAtStep1000) {
  LunarLanderContinuous env;
  for (uint64_t seed = 0; seed < 3; ++seed) {
    const Episode e = run_episode(env, seed, [](const Obs& s) { return pilot(s, 0.0, 0.8); });
    EXPECT_EQ(e.length, 1000) << seed;
    EXPECT_TRUE(e.truncated) << seed;
    EXPECT_FALSE(e.terminated) << seed;
    EXPECT_EQ(env.elapsed_steps(), 1000);
  }
}

TEST(LunarLanderTest, ASoftLandingComesToRestWithPlus100) {
  LunarLanderContinuous env;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    bool touched = false;
    const Episode e = run_episode(env, seed, [&](const Obs& s) {
      touched = touched || s[6] > 0 || s[7] > 0;
      if (touched) return Action{0, 0};             // engines off from the first touch
      return pilot(s, 0.0, 0.4 * std::abs(s[0]));  // descend over the helipad
    });
    EXPECT_TRUE(e.terminated) << seed;
    EXPECT_EQ(e.rewards.back(), 100.0) << seed;
    EXPECT_FALSE(env.lander_awake()) << seed;
    EXPECT_FALSE(env.game_over()) << seed;
    EXPECT_GT(e.total, 100.0) << seed;
  }
}

TEST(LunarLanderTest, UniformRandomPolicyHasGymnasiumsReturnAndLength) {
  // Gymnasium's uniform random LunarLanderContinuous-v3 returns about -180 on average
  // (episodes of about 90-110 steps, almost all crashes). The bounds are wide: this checks
  // the scale of the port, the exact comparison with Gymnasium's statistics is made
  // separately.
  LunarLanderContinuous env;
  double total = 0, length = 0;
  for (uint64_t seed = 0; seed < 100; ++seed) {
    const Episode e = random_episode(env, seed, 10'000 + seed);
    total += e.total;
    length += e.length;
  }
  const double mean_return = total / 100, mean_length = length / 100;
  RecordProperty("mean_return", std::to_string(mean_return));
  RecordProperty("mean_length", std::to_string(mean_length));
  std::printf("uniform random, 100 episodes: mean return %.2f, mean length %.2f\n", mean_return,
              mean_length);
  EXPECT_GT(mean_return, -350.0);
  EXPECT_LT(mean_return, -80.0);
  EXPECT_GT(mean_length, 60.0);
  EXPECT_LT(mean_length, 200.0);
}

TEST(LunarLanderTest, AirborneStepsAllocateNothing) {
  LunarLanderContinuous env;
  Obs obs{};
  env.reset(3, obs);
  Rng rng(3);
  long allocations;
  {
    AllocationCounter counter;
    for (int t = 0; t < 15; ++t) env.step(uniform_action(rng), obs);  // far above the terrain
    allocations = counter.count();
  }
  EXPECT_EQ(allocations, 0);
}

TEST(LunarLanderTest, AnEpisodeAllocatesOnlyBox2DBlockChunks) {
  // Box2D's block allocator takes a 16 KiB chunk from the heap the first time it needs
  // memory of a size class in a world (contacts), then recycles: a handful per episode.
  LunarLanderContinuous env;
  for (uint64_t seed = 0; seed < 5; ++seed) {
    Obs obs{};
    env.reset(seed, obs);
    Rng rng(seed);
    long allocations;
    {
      AllocationCounter counter;
      for (int t = 0; t < 1000; ++t) {
        const StepResult r = env.step(uniform_action(rng), obs);
        if (r.terminated || r.truncated) break;
      }
      allocations = counter.count();
    }
    EXPECT_LE(allocations, 4) << seed;
  }
}

TEST(LunarLanderTest, RendersSkyGroundLanderAndFlags) {
  LunarLanderContinuous env;
  Obs obs{};
  env.reset(2, obs);
  Canvas canvas(600, 400);
  env.render(canvas);
  const Rgb black{0, 0, 0}, white{255, 255, 255};
  EXPECT_EQ(canvas.at(5, 5), black);      // sky at the top left
  EXPECT_EQ(canvas.at(300, 395), white);  // ground under the helipad
  // The lander body's centre: x = 300 px, y = 400 - 30 * y_world from the top.
  const double y_world = obs[1] * (400.0 / 30 / 2) + (400.0 / 30 / 4 + 18.0 / 30);
  const int lander_row = 400 - static_cast<int>(std::lround(y_world * 30));
  EXPECT_EQ(canvas.at(300 + static_cast<int>(std::lround(obs[0] * 300)), lander_row + 5),
            (Rgb{128, 102, 230}));
  // Flag at the left helipad end: x = 4 * 2 units = 240 px, its yellow triangle 45..50 px
  // above the helipad (y = 100 px from the bottom).
  EXPECT_EQ(canvas.at(243, 400 - 100 - 45), (Rgb{204, 204, 0}));
  EXPECT_EQ(canvas.at(363, 400 - 100 - 45), (Rgb{204, 204, 0}));
  // Scales with the canvas.
  Canvas big(1200, 800);
  env.render(big);
  EXPECT_EQ(big.at(486, 800 - 200 - 90), (Rgb{204, 204, 0}));
}

}  // namespace
}  // namespace polyak
