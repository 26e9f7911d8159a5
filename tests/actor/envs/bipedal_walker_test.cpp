#include "actor/envs/bipedal_walker.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstring>
#include <numbers>
#include <optional>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "actor/render/canvas.h"
#include "common/rng.h"
#include "tests/actor/envs/reference_csv.h"
#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

using Obs = std::array<float, 24>;
using Action = std::array<float, 4>;
using Kind = BipedalWalker::TerrainKind;

// bipedal_walker.py: TERRAIN_STEP = 14 / SCALE, TERRAIN_STARTPAD = 20, TERRAIN_GRASS = 10.
constexpr double kTerrainStep = 14 / 30.0;
constexpr double kStartX = kTerrainStep * 20 / 2;  // init_x
constexpr double kFinishX = (200 - 10) * kTerrainStep;

// One step of an episode, as the environment returned it.
struct Step {
  Obs obs;
  StepResult result;
};

// Runs one episode from reset(seed) with actions drawn uniformly from [lo, hi]^4 by an Rng
// seeded with action_seed; the first entry is the reset observation.
std::vector<Step> random_episode(BipedalWalker& env, uint64_t seed, uint64_t action_seed,
                                 double lo = -1.0, double hi = 1.0) {
  std::vector<Step> steps(1);
  env.reset(seed, steps[0].obs);
  Rng rng(action_seed);
  Action action{};
  for (;;) {
    for (float& a : action) a = static_cast<float>(rng.uniform(lo, hi));
    Step s;
    s.result = env.step(action, s.obs);
    steps.push_back(s);
    if (s.result.terminated || s.result.truncated) return steps;
  }
}

// Holds both legs straight under the hull (hips to 0, knees against their upper limit,
// hull angle and vertical speed damped): stands for thousands of steps.
Action stand(const Obs& obs) {
  Action a{};
  for (int leg = 0; leg < 2; ++leg) {
    const int b = 4 + 5 * leg;
    const double hip = 0.9 * (0.0 - obs[b]) - 0.25 * obs[b + 1] + 0.9 * obs[0] + 1.5 * obs[1];
    const double knee = 4.0 * (0.9 - obs[b + 2]) - 0.25 * obs[b + 3] - 15.0 * obs[3];
    a[2 * leg] = static_cast<float>(std::clamp(0.5 * hip, -1.0, 1.0));
    a[2 * leg + 1] = static_cast<float>(std::clamp(0.5 * knee, -1.0, 1.0));
  }
  return a;
}


std::vector<double> numbers_in(const std::string& cell) {
  std::istringstream in(cell);
  std::vector<double> v;
  for (double x; in >> x;) v.push_back(x);
  return v;
}

// reset(seed) draws Gymnasium's terrain: NumPy's default_rng(seed) stream in Gymnasium's
// order (grass wobble, pits, stumps, stairs, the hardcore's obstacle choice, then clouds and
// the push). tests/data/BipedalWalker_resets.csv holds Gymnasium 1.4.0's own resets (made
// by tests/actor/envs/gymnasium_walker_resets.py), 10 seeds of each variant.
TEST(BipedalWalkerTest, ResetBuildsGymnasiumsTerrainForTheSameSeed) {
  const testing::Csv ref = testing::Csv::data("BipedalWalker_resets.csv");
  ASSERT_EQ(ref.rows(), 20u);
  for (std::size_t r = 0; r < ref.rows(); ++r) {
    const std::string id = ref.cell(r, "env");
    const uint64_t seed = uint64_t(ref.number(r, "seed"));
    SCOPED_TRACE(id + " seed " + std::to_string(seed));
    BipedalWalker env(id == "BipedalWalkerHardcore-v3");
    Obs obs{};
    env.reset(seed, obs);
    const std::vector<double> expected = numbers_in(ref.cell(r, "terrain_y"));
    ASSERT_EQ(env.terrain_y().size(), expected.size());
    for (std::size_t i = 0; i < expected.size(); ++i) {
      ASSERT_EQ(env.terrain_y()[i], expected[i]) << "terrain point " << i;  // bit for bit
    }
  }
}

TEST(BipedalWalkerTest, HasGymnasiumIdsSpacesAndTimeLimits) {
  const float pi = static_cast<float>(std::numbers::pi);
  // BipedalWalker.__init__'s low/high arrays: hull, leg 0, leg 1, then 10 lidar readings.
  std::vector<float> low = {-pi, -5, -5, -5, -pi, -5, -pi, -5, -0.0f, -pi, -5, -pi, -5, -0.0f};
  std::vector<float> high = {pi, 5, 5, 5, pi, 5, pi, 5, 5, pi, 5, pi, 5, 5};
  low.insert(low.end(), 10, -1.0f);
  high.insert(high.end(), 10, 1.0f);
  for (const bool hardcore : {false, true}) {
    BipedalWalker env(hardcore);
    EXPECT_EQ(env.id(), hardcore ? "BipedalWalkerHardcore-v3" : "BipedalWalker-v3");
    EXPECT_EQ(env.hardcore(), hardcore);
    EXPECT_EQ(env.observation_space().low, low);
    EXPECT_EQ(env.observation_space().high, high);
    EXPECT_EQ(env.action_space().low, (std::vector<float>{-1, -1, -1, -1}));
    EXPECT_EQ(env.action_space().high, (std::vector<float>{1, 1, 1, 1}));
    EXPECT_EQ(env.max_episode_steps(), hardcore ? 2000 : 1600);  // gymnasium/envs/__init__.py
    EXPECT_EQ(env.frame_size(), (std::array<int, 2>{600, 400}));
    EXPECT_TRUE(env.state_names().empty());
  }
}

TEST(BipedalWalkerTest, RefusesSetStateAndNamesTheAlternative) {
  BipedalWalker env;
  Obs obs{};
  const std::array<double, 2> state{0.0, 0.0};
  try {
    env.set_state(state, obs);
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("BipedalWalker-v3"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("reset(seed)"), std::string::npos) << e.what();
  }
}

TEST(BipedalWalkerTest, RefusesStepBeforeResetAndSpansOfTheWrongSize) {
  BipedalWalker env;
  Obs obs{};
  const Action action{};
  EXPECT_THROW(env.step(action, obs), std::logic_error);
  std::array<float, 23> short_obs{};
  EXPECT_THROW(env.reset(0, short_obs), std::invalid_argument);
  env.reset(0, obs);
  const std::array<float, 3> short_action{};
  EXPECT_THROW(env.step(short_action, obs), std::invalid_argument);
  EXPECT_THROW(env.step(action, short_obs), std::invalid_argument);
}

TEST(BipedalWalkerTest, ResetStandsTheWalkerOnTheStartPadAfterOneZeroActionStep) {
  for (const bool hardcore : {false, true}) {
    BipedalWalker env(hardcore);
    Obs obs{};
    env.reset(3, obs);
    EXPECT_EQ(env.elapsed_steps(), 0);
    // The hull starts at init_x, pushed by at most INITIAL_RANDOM = 5 N for one step.
    EXPECT_NEAR(env.hull_position()[0], kStartX, 0.01);
    EXPECT_FALSE(env.game_over());
    // Both lower legs already touch the flat start pad, and the observation says so.
    EXPECT_EQ(env.leg_contacts(), (std::array<bool, 2>{true, true}));
    EXPECT_EQ(obs[8], 1.0f);
    EXPECT_EQ(obs[13], 1.0f);
    // reset's step set the shaping that the first real step's reward is measured from.
    EXPECT_DOUBLE_EQ(env.shaping(),
                     130 * env.hull_position()[0] / 30.0 - 5.0 * std::abs(env.hull_angle()));
    // The start pad is flat at TERRAIN_HEIGHT = 400 / 30 / 4 up to step 20.
    for (int i = 0; i <= 20; ++i) EXPECT_EQ(env.terrain_y()[i], 400 / 30.0 / 4) << i;
  }
}

void expect_identical(const std::vector<Step>& a, const std::vector<Step>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t t = 0; t < a.size(); ++t) {
    ASSERT_EQ(std::memcmp(a[t].obs.data(), b[t].obs.data(), sizeof(Obs)), 0) << "t = " << t;
    ASSERT_EQ(a[t].result.reward, b[t].result.reward) << "t = " << t;
    ASSERT_EQ(a[t].result.terminated, b[t].result.terminated) << "t = " << t;
    ASSERT_EQ(a[t].result.truncated, b[t].result.truncated) << "t = " << t;
  }
}

TEST(BipedalWalkerTest, SameSeedGivesTheSameEpisodeBitForBitWhateverCameBefore) {
  for (const bool hardcore : {false, true}) {
    SCOPED_TRACE(hardcore ? "hardcore" : "normal");
    BipedalWalker fresh(hardcore);
    const std::vector<Step> first = random_episode(fresh, 7, 100);
    BipedalWalker again(hardcore);
    expect_identical(first, random_episode(again, 7, 100));
    // An environment with other episodes behind it (another world, other contacts).
    BipedalWalker used(hardcore);
    random_episode(used, 8, 101);
    random_episode(used, 9, 102);
    expect_identical(first, random_episode(used, 7, 100));
  }
}

TEST(BipedalWalkerTest, DifferentSeedsGiveDifferentTerrain) {
  for (const bool hardcore : {false, true}) {
    BipedalWalker a(hardcore), b(hardcore);
    Obs obs{};
    a.reset(0, obs);
    b.reset(1, obs);
    const std::vector<double> ya(a.terrain_y().begin(), a.terrain_y().end());
    const std::vector<double> yb(b.terrain_y().begin(), b.terrain_y().end());
    EXPECT_NE(ya, yb);
  }
}

TEST(BipedalWalkerTest, ResetWithoutSeedContinuesTheStream) {
  BipedalWalker a, b;
  Obs obs{};
  a.reset(5, obs);
  const std::vector<double> first(a.terrain_y().begin(), a.terrain_y().end());
  a.reset(std::nullopt, obs);
  const std::vector<double> second(a.terrain_y().begin(), a.terrain_y().end());
  EXPECT_NE(first, second);
  b.reset(5, obs);
  b.reset(std::nullopt, obs);
  EXPECT_EQ(std::vector<double>(b.terrain_y().begin(), b.terrain_y().end()), second);
}

TEST(BipedalWalkerTest, ZeroTorqueMakesNoProgressAndEndsByFallOrTimeLimit) {
  // With maxMotorTorque = 0 every joint swings freely: the walker folds up and tips over a
  // few metres from the start, far from the finish at 190 terrain steps.
  for (const bool hardcore : {false, true}) {
    for (uint64_t seed = 0; seed < 5; ++seed) {
      SCOPED_TRACE((hardcore ? "hardcore seed " : "seed ") + std::to_string(seed));
      BipedalWalker env(hardcore);
      Obs obs{};
      env.reset(seed, obs);
      const Action zero{};
      StepResult r;
      double ret = 0;
      do {
        r = env.step(zero, obs);
        ret += r.reward;
        EXPECT_EQ(env.torque_cost(), 0.0);
      } while (!r.terminated && !r.truncated);
      EXPECT_LT(std::abs(env.hull_position()[0] - kStartX), 3.0);
      EXPECT_LT(ret, 0.0);
      if (r.terminated) {
        EXPECT_TRUE(env.game_over());
        EXPECT_EQ(r.reward, -100.0);
      } else {
        EXPECT_EQ(env.elapsed_steps(), env.max_episode_steps());
      }
    }
  }
}

TEST(BipedalWalkerTest, ObservationsStayInTheirRangesOverRandomEpisodes) {
  for (const bool hardcore : {false, true}) {
    BipedalWalker env(hardcore);
    for (uint64_t seed = 0; seed < 5; ++seed) {
      for (const Step& s : random_episode(env, seed, 200 + seed)) {
        for (int i = 14; i < 24; ++i) {  // lidar fractions
          ASSERT_GE(s.obs[i], 0.0f) << "lidar " << i - 14;
          ASSERT_LE(s.obs[i], 1.0f) << "lidar " << i - 14;
        }
        ASSERT_TRUE(s.obs[8] == 0.0f || s.obs[8] == 1.0f);
        ASSERT_TRUE(s.obs[13] == 0.0f || s.obs[13] == 1.0f);
        for (float v : s.obs) ASSERT_TRUE(std::isfinite(v));
      }
    }
  }
}

TEST(BipedalWalkerTest, RewardIsTheShapingDifferenceMinusTheTorqueCostOrMinus100OnAFall) {
  // Actions in [-1.5, 1.5] also exercise the clip of |a| to 1 in the torque cost.
  for (const bool hardcore : {false, true}) {
    BipedalWalker env(hardcore);
    for (uint64_t seed = 0; seed < 3; ++seed) {
      Obs obs{};
      env.reset(seed, obs);
      Rng rng(300 + seed);
      double prev_shaping = env.shaping();
      for (;;) {
        Action action{};
        for (float& a : action) a = static_cast<float>(rng.uniform(-1.5, 1.5));
        const StepResult r = env.step(action, obs);
        const auto [x, y] = env.hull_position();
        // shaping = 130 * pos.x / SCALE - 5 * |hull angle|
        ASSERT_DOUBLE_EQ(env.shaping(), 130 * x / 30.0 - 5.0 * std::abs(env.hull_angle()));
        double cost = 0;
        for (float a : action) cost += 0.00035 * 80 * std::min(std::abs(static_cast<double>(a)), 1.0);
        ASSERT_NEAR(env.torque_cost(), cost, 1e-15);
        if (env.game_over() || x < 0) {
          ASSERT_TRUE(r.terminated);
          ASSERT_EQ(r.reward, -100.0);
        } else {
          ASSERT_NEAR(r.reward, env.shaping() - prev_shaping - cost, 1e-12);
          ASSERT_EQ(r.terminated, x > kFinishX);
        }
        prev_shaping = env.shaping();
        if (r.terminated || r.truncated) break;
      }
    }
  }
}

TEST(BipedalWalkerTest, NormalTerrainIsGrassOnly) {
  BipedalWalker env(false);
  Obs obs{};
  for (uint64_t seed = 0; seed < 20; ++seed) {
    env.reset(seed, obs);
    for (Kind k : env.terrain_kinds()) ASSERT_EQ(k, Kind::kGrass) << "seed " << seed;
  }
}

TEST(BipedalWalkerTest, HardcoreTerrainHasStumpsStairsAndPitsBetweenGrass) {
  BipedalWalker env(true);
  Obs obs{};
  std::array<bool, 4> seen{};
  for (uint64_t seed = 0; seed < 20; ++seed) {
    env.reset(seed, obs);
    const auto kinds = env.terrain_kinds();
    // The start pad (TERRAIN_STARTPAD = 20 steps) is grass; obstacles follow grass only.
    for (int i = 0; i < 20; ++i) ASSERT_EQ(kinds[i], Kind::kGrass) << "seed " << seed;
    for (std::size_t i = 1; i < kinds.size(); ++i) {
      if (kinds[i] != Kind::kGrass && kinds[i] != kinds[i - 1]) {
        ASSERT_EQ(kinds[i - 1], Kind::kGrass) << "seed " << seed << ", step " << i;
      }
    }
    for (Kind k : kinds) seen[static_cast<int>(k)] = true;
  }
  EXPECT_TRUE(seen[static_cast<int>(Kind::kStump)]);
  EXPECT_TRUE(seen[static_cast<int>(Kind::kStairs)]);
  EXPECT_TRUE(seen[static_cast<int>(Kind::kPit)]);
}

TEST(BipedalWalkerTest, PitsAreFourTerrainStepsDeep) {
  // PIT: the ground drops to original_y - 4 * TERRAIN_STEP while counter > 1.
  BipedalWalker env(true);
  Obs obs{};
  int pits = 0;
  for (uint64_t seed = 0; seed < 10; ++seed) {
    env.reset(seed, obs);
    const auto kinds = env.terrain_kinds();
    const auto y = env.terrain_y();
    for (std::size_t i = 1; i < kinds.size(); ++i) {
      if (kinds[i] == Kind::kPit && kinds[i - 1] == Kind::kGrass) {
        ++pits;
        EXPECT_EQ(y[i], y[i - 1]);  // the oneshot step keeps the height
        if (i + 1 < kinds.size()) {
          EXPECT_DOUBLE_EQ(y[i + 1], y[i] - 4 * kTerrainStep);
        }
      }
    }
  }
  EXPECT_GT(pits, 0);
}

TEST(BipedalWalkerTest, TruncatesAtTheTimeLimitWhileStanding) {
  for (const bool hardcore : {false, true}) {
    BipedalWalker env(hardcore);
    Obs obs{};
    env.reset(1, obs);
    const int limit = hardcore ? 2000 : 1600;
    for (int t = 1; t < limit; ++t) {
      const StepResult r = env.step(stand(obs), obs);
      ASSERT_FALSE(r.terminated) << "t = " << t;
      ASSERT_FALSE(r.truncated) << "t = " << t;
    }
    const StepResult last = env.step(stand(obs), obs);
    EXPECT_TRUE(last.truncated);
    EXPECT_FALSE(last.terminated);
    EXPECT_NEAR(env.hull_position()[0], kStartX, 0.5);
    // reset() restarts the count.
    env.reset(std::nullopt, obs);
    EXPECT_EQ(env.elapsed_steps(), 0);
    EXPECT_FALSE(env.step(stand(obs), obs).truncated);
  }
}

TEST(BipedalWalkerTest, StepAllocatesNothing) {
  for (const bool hardcore : {false, true}) {
    BipedalWalker env(hardcore);
    Obs obs{};
    {
      AllocationCounter counter;
      env.reset(4, obs);
      EXPECT_GT(counter.count(), 0);  // reset builds a world: the counter sees Box2D
    }
    Rng rng(5);
    Action action{};
    AllocationCounter counter;
    for (int t = 0; t < 1000; ++t) {
      for (float& a : action) a = static_cast<float>(rng.uniform(-1, 1));
      const StepResult r = env.step(action, obs);
      if (r.terminated || r.truncated) break;
    }
    EXPECT_EQ(counter.count(), 0);
  }
}

// Pixel (x right, y down) of world point p in a 600x400 frame whose window starts at x0.
Rgb pixel_at(const Canvas& canvas, double x0, double x, double y) {
  return canvas.at(static_cast<int>((x - x0) * 30), static_cast<int>(400 - y * 30));
}

TEST(BipedalWalkerTest, RendersSkyGroundFlagAndHullInGymnasiumColours) {
  BipedalWalker env;
  Obs obs{};
  env.reset(2, obs);
  Canvas canvas(600, 400);
  {
    AllocationCounter counter;
    env.render(canvas);
    EXPECT_EQ(counter.count(), 0);
  }
  // The window starts at floor(scroll * SCALE) pixels, scroll = hull x - 4 m.
  const double x0 = std::floor((env.hull_position()[0] - 4.0) * 30) / 30;
  const auto [hx, hy] = env.hull_position();
  EXPECT_EQ(pixel_at(canvas, x0, hx, hy), (Rgb{127, 51, 229}));           // hull color1
  EXPECT_EQ(pixel_at(canvas, x0, x0 + 19, 6.0), (Rgb{215, 215, 255}));    // sky
  EXPECT_EQ(pixel_at(canvas, x0, x0 + 19, 0.2), (Rgb{102, 153, 76}));     // terrain fill
  EXPECT_EQ(pixel_at(canvas, x0, 3 * kTerrainStep + 0.25, 400 / 30.0 / 4 + 50 / 30.0 - 0.17),
            (Rgb{230, 51, 0}));  // the flag's pennant
}

TEST(BipedalWalkerTest, RenderRefusesBeforeReset) {
  BipedalWalker env;
  Canvas canvas(600, 400);
  EXPECT_THROW(env.render(canvas), std::logic_error);
}

}  // namespace
}  // namespace polyak
