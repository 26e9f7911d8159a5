// CarRacing-v3's rules: spaces and dtypes as Gymnasium's, determinism, a lap that pays 1000
// over its tiles, the off-playfield -100 termination, the time limit, refused actions.
#include "actor/envs/car_racing.h"

#include <box2d/box2d.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>
#include <vector>

#include "actor/envs/registry.h"
#include "actor/render/canvas.h"
#include "common/rng.h"
#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

using Obs = std::vector<float>;

// A pure-pursuit driver: steers towards the track point `lead` tiles ahead of the nearest
// one, keeping the speed near `speed` units/s. (The same driver finishes the lap of seeds
// 0-5 in Gymnasium in 1153-1371 steps.)
std::array<float, 3> drive(const CarRacing& env, int lead = 5, double speed = 40) {
  const b2Body* hull = env.car().hull();
  const b2Vec2 p = hull->GetPosition();
  const auto& pts = env.track().points;
  std::size_t nearest = 0;
  double best = 1e300;
  for (std::size_t i = 0; i < pts.size(); ++i) {
    const double d = std::hypot(pts[i].x - p.x, pts[i].y - p.y);
    if (d < best) {
      best = d;
      nearest = i;
    }
  }
  const auto& target = pts[(nearest + static_cast<std::size_t>(lead)) % pts.size()];
  // The car's forward axis is its local +y: (-sin a, cos a).
  const double a = hull->GetAngle();
  const double desired = std::atan2(target.y - p.y, target.x - p.x);
  double err = desired - (a + std::numbers::pi / 2);
  while (err > std::numbers::pi) err -= 2 * std::numbers::pi;
  while (err < -std::numbers::pi) err += 2 * std::numbers::pi;
  const b2Vec2 v = hull->GetLinearVelocity();
  const double s = std::hypot(v.x, v.y);
  // Positive steer turns right (clockwise), i.e. towards negative err.
  const float steer = static_cast<float>(std::clamp(-2.0 * err, -1.0, 1.0));
  return {steer, s < speed ? 0.4f : 0.0f, s > speed + 5 ? 0.3f : 0.0f};
}

// The observation drawn by area coverage at 96 x 96 against the one drawn exactly at 1000 x
// 800 and smooth-scaled (pygame's pixels, tests/actor/render/pygame_surface_test.cpp), on
// the same episodes: driving the lap (the zoom-in, turns, kerbs) and random controls that
// leave the road for the grass. The largest mean absolute difference is printed.
TEST(CarRacingTest, TheCoverageObservationIsWithinAGreyLevelOfTheExactOneOnAverage) {
  double worst = 0, total = 0;
  int frames = 0;
  for (uint64_t seed : {0u, 1u, 2u, 3u}) {
    CarRacingOptions exact_options;
    exact_options.exact_pixels = true;
    CarRacing fast, exact(exact_options);
    Obs a(CarRacing::kObservationSize), b(CarRacing::kObservationSize);
    fast.reset(seed, a);
    exact.reset(seed, b);
    Rng rng(seed);
    for (int t = 0; t < 300; ++t) {
      std::array<float, 3> action = drive(fast);
      if (seed == 3) action = {float(rng.uniform(-1, 1)), float(rng.uniform(0, 1)), float(rng.uniform(0, 0.2))};
      if (t > 0) {
        const StepResult ra = fast.step(action, a), rb = exact.step(action, b);
        ASSERT_EQ(ra.reward, rb.reward) << "seed " << seed << " step " << t;  // the same physics
        if (ra.terminated || ra.truncated) break;
      }
      double sum = 0;
      for (std::size_t i = 0; i < a.size(); ++i) sum += std::abs(double(a[i]) - double(b[i]));
      const double mad = sum / double(a.size());
      ASSERT_LE(mad, 1.0) << "seed " << seed << " frame " << t;
      worst = std::max(worst, mad);
      total += mad;
      ++frames;
    }
  }
  std::printf("coverage vs exact observation: mean absolute difference %.3f on average, %.3f at most (%d frames)\n",
              total / frames, worst, frames);
}

TEST(CarRacingTest, HasGymnasiumsSpacesDtypesAndLimits) {
  CarRacing env;
  EXPECT_EQ(env.id(), "CarRacing-v3");
  EXPECT_EQ(env.observation_space().dtype, Dtype::kUint8);
  EXPECT_EQ(env.observation_space().shape, (std::vector<int>{96, 96, 3}));
  EXPECT_EQ(env.observation_space().size(), 96 * 96 * 3);
  EXPECT_EQ(env.observation_space().low.front(), 0.0f);
  EXPECT_EQ(env.observation_space().high.back(), 255.0f);
  EXPECT_EQ(env.action_space().low, (std::vector<float>{-1, 0, 0}));
  EXPECT_EQ(env.action_space().high, (std::vector<float>{1, 1, 1}));
  EXPECT_EQ(env.max_episode_steps(), 1000);  // gymnasium/envs/__init__.py
  EXPECT_EQ(env.spec().reward_threshold, 900.0);
  EXPECT_EQ(env.frame_size(), (std::array<int, 2>{600, 400}));
  EXPECT_EQ(env.render_fps(), 50);

  CarRacingOptions discrete;
  discrete.continuous = false;
  CarRacing d(discrete);
  EXPECT_EQ(d.id(), "CarRacingDiscrete-v3");
  EXPECT_EQ(d.action_space().discrete_n, 5);
  EXPECT_EQ(make_env("CarRacingDiscrete-v3")->action_space().discrete_n, 5);
}

TEST(CarRacingTest, ASeedAndActionsGiveTheSameEpisodeBitForBit) {
  CarRacing a, b;
  Obs oa(CarRacing::kObservationSize), ob(CarRacing::kObservationSize);
  a.reset(5, oa);
  b.reset(4, ob);  // another episode first: nothing of it may leak into the next
  b.reset(5, ob);
  EXPECT_EQ(oa, ob);
  for (int t = 0; t < 60; ++t) {
    const std::array<float, 3> act = {std::sin(0.1f * t), 0.5f, t % 7 == 0 ? 0.5f : 0.0f};
    const StepResult ra = a.step(act, oa), rb = b.step(act, ob);
    ASSERT_EQ(ra.reward, rb.reward);
    ASSERT_EQ(oa, ob) << "step " << t;
  }
  // The observation through the float interface is the bytes' values.
  for (std::size_t i = 0; i < oa.size(); i += 997) EXPECT_EQ(oa[i], float(a.pixels()[i]));
}

TEST(CarRacingTest, ALapVisitsEveryTileForAThousandAndTerminates) {
  CarRacing env;
  Obs obs(CarRacing::kObservationSize);
  env.reset(3, obs);
  const auto n = static_cast<int>(env.track().points.size());
  // The car starts on tile 0 (and the last tile): the check for an early lap end at tile 0
  // has fired with 1 or 2 tiles visited, i.e. never ends the episode (Gymnasium #1269).
  EXPECT_TRUE(env.tile_visited(0));
  EXPECT_LE(env.tile_visited_count(), 3);
  EXPECT_FALSE(env.new_lap());
  // This driver needs more than the 1000 steps of the time limit for a lap: it drives on
  // through the truncation (as a caller of Gymnasium's TimeLimit may).
  double total = 0;
  int steps = 0;
  StepResult r;
  for (; steps < 3000; ++steps) {
    r = env.step(drive(env), obs);
    total += r.reward;
    if (r.terminated) break;
  }
  ASSERT_TRUE(r.terminated) << "the driver did not finish the lap: " << env.tile_visited_count() << " of " << n;
  EXPECT_EQ(env.tile_visited_count(), n);
  EXPECT_EQ(env.lap_finished(), true);
  // Every tile paid 1000 / N once, every step cost 0.1.
  EXPECT_NEAR(total, 1000.0 - 0.1 * (steps + 1), 1e-9);
  EXPECT_NEAR(env.total_reward(), total, 1e-9);
}

TEST(CarRacingTest, LeavingThePlayfieldPaysMinusAHundredAndTerminates) {
  CarRacing env;
  Obs obs(CarRacing::kObservationSize);
  env.reset(0, obs);
  StepResult r;
  int steps = 0;
  for (; steps < 1000; ++steps) {
    // Gas 0.2, straight on: off the road and off the playfield within ~350 steps (in
    // Gymnasium, seed 0: step 352). Full gas would only spin the rear wheels.
    r = env.step(std::array<float, 3>{0.0f, 0.2f, 0.0f}, obs);
    if (r.terminated || r.truncated) break;
  }
  ASSERT_TRUE(r.terminated);
  EXPECT_EQ(r.reward, -100.0);
  EXPECT_EQ(env.lap_finished(), false);
  const b2Vec2 p = env.car().hull()->GetPosition();
  EXPECT_GT(std::max(std::abs(p.x), std::abs(p.y)), 2000.0 / 6.0);
}

TEST(CarRacingTest, StandingStillIsTruncatedAfterAThousandSteps) {
  CarRacing env;
  Obs obs(CarRacing::kObservationSize);
  env.reset(1, obs);
  for (int t = 1; t <= 1000; ++t) {
    const StepResult r = env.step(std::array<float, 3>{0, 0, 0}, obs);
    ASSERT_FALSE(r.terminated);
    ASSERT_EQ(r.truncated, t == 1000) << "step " << t;
    // -0.1 a step; the first step also pays for the tiles touched on reset.
    if (t > 1) {
      ASSERT_NEAR(r.reward, -0.1, 1e-9);
    }
  }
}

TEST(CarRacingTest, RefusesActionsGymnasiumWouldRefuseOrCannotMean) {
  CarRacing env;
  Obs obs(CarRacing::kObservationSize);
  EXPECT_THROW(env.step(std::array<float, 3>{0, 0, 0}, obs), std::logic_error);  // before reset
  env.reset(0, obs);
  EXPECT_THROW(env.step(std::array<float, 2>{0, 0}, obs), std::invalid_argument);
  EXPECT_THROW(env.step(std::array<float, 3>{NAN, 0, 0}, obs), std::invalid_argument);
  Obs small(10);
  EXPECT_THROW(env.step(std::array<float, 3>{0, 0, 0}, small), std::invalid_argument);
  EXPECT_THROW(env.reset(0, false, obs), std::logic_error);  // randomize=False without domain_randomize

  CarRacingOptions discrete;
  discrete.continuous = false;
  CarRacing d(discrete);
  d.reset(0, obs);
  for (float bad : {-1.0f, 5.0f, 1.5f}) {
    EXPECT_THROW(d.step(std::array<float, 1>{bad}, obs), std::invalid_argument) << bad;
  }
  EXPECT_NO_THROW(d.step(std::array<float, 1>{3.0f}, obs));
}

TEST(CarRacingTest, DomainRandomisationDrawsColoursOnResetAndCanKeepThem) {
  CarRacingOptions o;
  o.domain_randomize = true;
  CarRacing env(o);
  Obs obs(CarRacing::kObservationSize);
  env.reset(11, obs);
  const Rgbd road = env.road_color(), bg = env.bg_color();
  for (double c : road) EXPECT_TRUE(c >= 0 && c < 210);
  int raised = 0;
  for (int i = 0; i < 3; ++i) raised += env.grass_color()[i] == bg[i] + 20;
  EXPECT_EQ(raised, 1);  // one channel of the background, 20 brighter
  env.reset(std::nullopt, false, obs);  // options={"randomize": False}
  EXPECT_EQ(env.road_color(), road);
  env.reset(std::nullopt, obs);
  EXPECT_NE(env.road_color(), road);
}

TEST(CarRacingTest, RendersTheHumanViewAtSixHundredByFourHundred) {
  CarRacing env;
  Obs obs(CarRacing::kObservationSize);
  env.reset(2, obs);
  for (int t = 0; t < 60; ++t) env.step(std::array<float, 3>{0.3f, 0.6f, 0.0f}, obs);
  Canvas canvas(600, 400);
  env.render(canvas);
  // The car sits centred horizontally, a quarter of the height up from the bottom (the view
  // is flipped): its hull is red.
  int red = 0;
  for (int y = 250; y < 330; ++y) {
    for (int x = 270; x < 330; ++x) red += canvas.at(x, y).r > 150 && canvas.at(x, y).g < 60;
  }
  EXPECT_GT(red, 20);
  Canvas wrong(100, 100);
  EXPECT_THROW(env.render(wrong), std::invalid_argument);
}

TEST(CarRacingTest, StepsAllocateOnlyBox2DBlockChunks) {
  // The frame is drawn into buffers kept from step to step; Box2D's block allocator takes a
  // chunk the first time a contact of a size class is made in a world, then recycles.
  CarRacing env;
  Obs obs(CarRacing::kObservationSize);
  env.reset(6, obs);
  env.step(std::array<float, 3>{0.0f, 0.0f, 0.0f}, obs);  // the first frame sizes the scratch
  long allocations;
  {
    AllocationCounter counter;
    for (int t = 0; t < 200; ++t) env.step(drive(env), obs);
    allocations = counter.count();
  }
  EXPECT_LE(allocations, 4);
}

}  // namespace
}  // namespace polyak
