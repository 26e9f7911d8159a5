#include "actor/noise.h"

#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <stdexcept>
#include <string>
#include <vector>

namespace polyak {
namespace {

struct Moments {
  double mean = 0.0;
  double std = 0.0;
  double lag1_correlation = 0.0;
};

// Sample moments of `steps` draws of every dimension (pooled over dimensions), after
// discarding `burn_in` draws.
Moments measure(ActionNoise& noise, int burn_in, int steps) {
  std::vector<float> x(static_cast<std::size_t>(noise.dim()));
  std::vector<float> prev(x.size());
  for (int i = 0; i < burn_in; ++i) noise.sample(x);
  prev = x;
  double sum = 0, sum_sq = 0, sum_lag = 0;
  for (int i = 0; i < steps; ++i) {
    noise.sample(x);
    for (std::size_t d = 0; d < x.size(); ++d) {
      sum += x[d];
      sum_sq += double(x[d]) * x[d];
      sum_lag += double(x[d]) * prev[d];
    }
    prev = x;
  }
  const double n = double(steps) * double(x.size());
  Moments m;
  m.mean = sum / n;
  const double var = sum_sq / n - m.mean * m.mean;
  m.std = std::sqrt(var);
  m.lag1_correlation = (sum_lag / n - m.mean * m.mean) / var;
  return m;
}

TEST(GaussianNoiseTest, HasZeroMeanAndStdSigma) {
  GaussianNoise noise(4, 0.3, Rng(1));
  const Moments m = measure(noise, 0, 50'000);  // 200k draws: standard errors ~7e-4 and ~5e-4
  EXPECT_NEAR(m.mean, 0.0, 0.003);
  EXPECT_NEAR(m.std, 0.3, 0.003);
  EXPECT_NEAR(m.lag1_correlation, 0.0, 0.01);  // independent from step to step
}

TEST(GaussianNoiseTest, SameSeedGivesSameSequence) {
  GaussianNoise a(2, 0.1, Rng(7));
  GaussianNoise b(2, 0.1, Rng(7));
  GaussianNoise c(2, 0.1, Rng(8));
  std::array<float, 2> xa{}, xb{}, xc{};
  a.sample(xa);
  b.sample(xb);
  c.sample(xc);
  EXPECT_EQ(xa, xb);
  EXPECT_NE(xa, xc);
}

TEST(OrnsteinUhlenbeckNoiseTest, StartsAtZeroAndRevertsToMuWithoutDiffusion) {
  // sigma = 0: x_k = mu (1 - a^k) with a = 1 - theta dt.
  OrnsteinUhlenbeckNoise noise(1, {.theta = 0.15, .sigma = 0.0, .dt = 0.01, .mu = 0.5}, Rng(1));
  const double a = 1 - 0.15 * 0.01;
  std::array<float, 1> x{};
  noise.sample(x);
  EXPECT_FLOAT_EQ(x[0], 0.5 * (1 - a));  // one step from x0 = 0: theta * mu * dt
  for (int k = 2; k <= 5000; ++k) noise.sample(x);
  EXPECT_NEAR(x[0], 0.5 * (1 - std::pow(a, 5000)), 1e-6);
  EXPECT_NEAR(x[0], 0.5, 0.001);  // a^5000 = 5.5e-4
}

TEST(OrnsteinUhlenbeckNoiseTest, ResetReturnsTheProcessToZero) {
  OrnsteinUhlenbeckNoise noise(2, {.theta = 0.15, .sigma = 0.0, .dt = 0.01, .mu = 1.0}, Rng(1));
  std::array<float, 2> first{}, x{};
  noise.sample(first);
  for (int k = 0; k < 1000; ++k) noise.sample(x);
  ASSERT_GT(x[0], 10 * first[0]);
  noise.reset();
  noise.sample(x);
  EXPECT_EQ(x, first);  // the same single step from x0 = 0
}

// x' = a x + sigma sqrt(dt) e with a = 1 - theta dt has stationary variance
// sigma^2 dt / (1 - a^2) = sigma^2 / (2 theta - theta^2 dt) and lag-1 correlation a. With
// theta dt = 0.5 this is far from the continuous process's sigma^2 / (2 theta).
TEST(OrnsteinUhlenbeckNoiseTest, StationaryStdIsThatOfTheDiscreteRecursion) {
  const double theta = 1.0, sigma = 0.4, dt = 0.5;
  OrnsteinUhlenbeckNoise noise(1, {.theta = theta, .sigma = sigma, .dt = dt, .mu = 0.0}, Rng(3));
  const Moments m = measure(noise, 100, 200'000);
  const double expected_std = sigma / std::sqrt(2 * theta - theta * theta * dt);  // 0.3266
  EXPECT_NEAR(m.std, expected_std, 0.01 * expected_std);  // standard error ~0.2%
  EXPECT_GT(std::fabs(m.std - sigma / std::sqrt(2 * theta)), 0.1 * expected_std);
  EXPECT_NEAR(m.lag1_correlation, 1 - theta * dt, 0.01);
  EXPECT_NEAR(m.mean, 0.0, 0.01);
}

TEST(OrnsteinUhlenbeckNoiseTest, DefaultsOfDdpgHaveStationaryStdNear0365) {
  OrnsteinUhlenbeckParams params;  // theta 0.15, sigma 0.2, dt 0.01, mu 0
  OrnsteinUhlenbeckNoise noise(8, params, Rng(5));
  // a = 0.9985: the burn-in of 5000 steps leaves a^10000 = 3e-7 of the initial variance
  // deficit; 8 x 400k correlated draws give a standard error of ~1% on the std.
  const Moments m = measure(noise, 5000, 400'000);
  const double expected_std = 0.2 / std::sqrt(2 * 0.15 - 0.15 * 0.15 * 0.01);  // 0.36529
  EXPECT_NEAR(m.std, expected_std, 0.04 * expected_std);
  EXPECT_NEAR(m.mean, 0.0, 0.03);
  EXPECT_NEAR(m.lag1_correlation, 1 - 0.15 * 0.01, 0.001);
}

TEST(OrnsteinUhlenbeckNoiseTest, RefusesParametersThatDoNotRevert) {
  EXPECT_THROW(OrnsteinUhlenbeckNoise(1, {.theta = 0.0}, Rng(1)), std::invalid_argument);
  EXPECT_THROW(OrnsteinUhlenbeckNoise(1, {.theta = 300, .dt = 0.01}, Rng(1)), std::invalid_argument);
  EXPECT_THROW(OrnsteinUhlenbeckNoise(1, {.dt = 0.0}, Rng(1)), std::invalid_argument);
  EXPECT_THROW(OrnsteinUhlenbeckNoise(1, {.sigma = -0.1}, Rng(1)), std::invalid_argument);
  EXPECT_THROW(OrnsteinUhlenbeckNoise(0, {}, Rng(1)), std::invalid_argument);
}

TEST(MakeNoiseTest, BuildsEachKind) {
  std::array<float, 3> x{1, 1, 1};
  auto none = make_noise({.kind = NoiseKind::kNone}, 3, Rng(1));
  none->sample(x);
  EXPECT_EQ(x, (std::array<float, 3>{0, 0, 0}));

  auto gaussian = make_noise({.kind = NoiseKind::kGaussian, .sigma = 0.1}, 3, Rng(1));
  EXPECT_NE(dynamic_cast<GaussianNoise*>(gaussian.get()), nullptr);
  EXPECT_EQ(gaussian->dim(), 3);

  auto ou = make_noise({.kind = NoiseKind::kOu, .sigma = 0.0, .theta = 0.15, .dt = 0.01}, 3, Rng(1));
  ASSERT_NE(dynamic_cast<OrnsteinUhlenbeckNoise*>(ou.get()), nullptr);
  ou->sample(x);
  EXPECT_EQ(x, (std::array<float, 3>{0, 0, 0}));  // mu = 0, x0 = 0, no diffusion
}

TEST(MakeNoiseTest, RefusesNegativeSigma) {
  EXPECT_THROW(make_noise({.kind = NoiseKind::kGaussian, .sigma = -1.0}, 1, Rng(1)), std::invalid_argument);
}

TEST(ActionNoiseTest, RefusesASpanOfTheWrongSize) {
  GaussianNoise noise(2, 0.1, Rng(1));
  std::array<float, 3> x{};
  EXPECT_THROW(noise.sample(x), std::invalid_argument);
}

}  // namespace
}  // namespace polyak
