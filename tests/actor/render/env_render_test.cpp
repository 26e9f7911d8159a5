// Frames of Pendulum-v1 and MountainCarContinuous-v0: Gymnasium's sizes and colours, drawn
// where the state says, the same bits every time, and without allocating.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <numbers>
#include <set>
#include <tuple>
#include <vector>

#include "actor/envs/mountain_car_continuous.h"
#include "actor/envs/pendulum.h"
#include "actor/render/canvas.h"
#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

constexpr Rgb kWhite{255, 255, 255};
constexpr Rgb kBlack{0, 0, 0};
constexpr Rgb kRod{204, 77, 77};        // pendulum.py
constexpr Rgb kWheel{128, 128, 128};    // continuous_mountain_car.py
constexpr Rgb kPennant{204, 204, 0};

std::vector<uint8_t> frame_of(const Env& env) {
  const auto [width, height] = env.frame_size();
  Canvas canvas(width, height);
  env.render(canvas);
  return {canvas.pixels().begin(), canvas.pixels().end()};
}

int distinct_colours(const Canvas& canvas) {
  std::set<std::tuple<int, int, int>> colours;
  for (int y = 0; y < canvas.height(); ++y) {
    for (int x = 0; x < canvas.width(); ++x) {
      const Rgb c = canvas.at(x, y);
      colours.emplace(c.r, c.g, c.b);
    }
  }
  return static_cast<int>(colours.size());
}

Canvas pendulum_frame(double theta) {
  Pendulum env;
  std::array<float, 3> obs{};
  const std::array<double, 2> state{theta, 0.0};
  env.set_state(state, obs);
  Canvas canvas(500, 500);
  env.render(canvas);
  return canvas;
}

TEST(PendulumRenderTest, FrameIs500By500WhiteWithTheRodAndTheAxle) {
  Pendulum env;
  EXPECT_EQ(env.frame_size(), (std::array<int, 2>{500, 500}));
  const Canvas canvas = pendulum_frame(0.3);
  EXPECT_EQ(canvas.at(0, 0), kWhite);
  EXPECT_EQ(canvas.at(250, 250), kBlack);  // the axle at the pivot, the centre
  EXPECT_EQ(distinct_colours(canvas), 3);  // white, rod, axle: no anti-aliasing
}

TEST(PendulumRenderTest, RodPointsUpAtThetaZeroAndTurnsCounterClockwise) {
  // Pixels 80 pixels (0.7 of the rod's 113.6-pixel length) from the pivot.
  const Canvas up = pendulum_frame(0.0);
  EXPECT_EQ(up.at(250, 170), kRod);     // above the pivot
  EXPECT_EQ(up.at(250, 330), kWhite);   // below it
  const Canvas left = pendulum_frame(std::numbers::pi / 2);
  EXPECT_EQ(left.at(170, 250), kRod);   // theta = pi/2: counter-clockwise, to the left
  EXPECT_EQ(left.at(250, 170), kWhite);
  const Canvas down = pendulum_frame(std::numbers::pi);
  EXPECT_EQ(down.at(250, 330), kRod);
  EXPECT_EQ(down.at(250, 170), kWhite);
  // The disc at the free end: rod length 1 world unit = 113.6 pixels from the pivot.
  EXPECT_EQ(down.at(250, 250 + 120), kRod);
  EXPECT_EQ(down.at(250, 250 + 130), kWhite);
}

TEST(PendulumRenderTest, RodPixelsMoveWhenThetaChanges) {
  const Canvas a = pendulum_frame(0.5);
  const Canvas b = pendulum_frame(0.6);
  int changed = 0;
  for (int y = 0; y < 500; ++y) {
    for (int x = 0; x < 500; ++x) changed += (a.at(x, y) == kRod) != (b.at(x, y) == kRod);
  }
  EXPECT_GT(changed, 500);  // 0.1 rad sweeps about 0.1 * 113.6^2 / 2 ~ 650 pixels each way
}

TEST(PendulumRenderTest, IsDeterministicAndAllocatesNothing) {
  Pendulum env;
  std::array<float, 3> obs{};
  env.reset(3, obs);
  EXPECT_EQ(frame_of(env), frame_of(env));
  Canvas canvas(500, 500);
  AllocationCounter counter;
  env.render(canvas);
  EXPECT_EQ(counter.count(), 0);
}

Canvas car_frame(double position) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  const std::array<double, 2> state{position, 0.0};
  env.set_state(state, obs);
  Canvas canvas(600, 400);
  env.render(canvas);
  return canvas;
}

// Centre column of the black pixels above the hill (the car body), or -1.
double car_column(const Canvas& canvas) {
  double sum = 0;
  int n = 0;
  for (int y = 0; y < canvas.height(); ++y) {
    for (int x = 0; x < 500; ++x) {  // left of the flag pole
      // Car body pixels have a black neighbour above or below (the 1-pixel hill has not).
      if (canvas.at(x, y) == kBlack && y > 0 && canvas.at(x, y - 1) == kBlack && y + 1 < canvas.height() &&
          canvas.at(x, y + 1) == kBlack) {
        sum += x;
        ++n;
      }
    }
  }
  return n > 0 ? sum / n : -1;
}

TEST(MountainCarRenderTest, FrameIs600By400WithHillCarWheelsAndFlag) {
  MountainCarContinuous env;
  EXPECT_EQ(env.frame_size(), (std::array<int, 2>{600, 400}));
  const Canvas canvas = car_frame(-0.5);
  EXPECT_EQ(canvas.at(0, 0), kWhite);
  EXPECT_GE(distinct_colours(canvas), 4);  // white, black, wheel grey, pennant yellow
  int wheel = 0, pennant = 0;
  for (int y = 0; y < 400; ++y) {
    for (int x = 0; x < 600; ++x) {
      wheel += canvas.at(x, y) == kWheel;
      pennant += canvas.at(x, y) == kPennant;
    }
  }
  // Two wheels of radius 8 (pi * 64 ~ 201 each), partly under the car body.
  EXPECT_GT(wheel, 150);
  // The pennant: a triangle 25 x 10 pixels (area 125), right of the pole at x = 550.
  EXPECT_NEAR(pennant, 125, 20);
  // The hill's lowest point, x = -pi/6 (column 225.5), at height 0.1 (row ~366.7).
  int hill = 0;
  for (int y = 360; y < 372; ++y) hill += canvas.at(225, y) == kBlack;
  EXPECT_GE(hill, 1);
}

TEST(MountainCarRenderTest, CarMovesWithThePosition) {
  // The middle of the car's bottom edge sits at column (p + 1.2) * 600 / 1.8; the body's
  // centre is 10 pixels above it, perpendicular to the car tilted by cos(3p) radians.
  for (const double p : {-0.9, -0.5, 0.2}) {
    const double expected = (p + 1.2) * 600 / 1.8 - 10 * std::sin(std::cos(3 * p));
    EXPECT_NEAR(car_column(car_frame(p)), expected, 3) << "position " << p;
  }
}

TEST(MountainCarRenderTest, IsDeterministicAndAllocatesNothing) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.reset(1, obs);
  EXPECT_EQ(frame_of(env), frame_of(env));
  Canvas canvas(600, 400);
  AllocationCounter counter;
  env.render(canvas);
  EXPECT_EQ(counter.count(), 0);
}

TEST(MountainCarRenderTest, FitsASmallerCanvas) {
  MountainCarContinuous env;
  std::array<float, 2> obs{};
  env.reset(1, obs);
  Canvas canvas(120, 80);
  env.render(canvas);
  EXPECT_GE(distinct_colours(canvas), 3);
}

}  // namespace
}  // namespace polyak
