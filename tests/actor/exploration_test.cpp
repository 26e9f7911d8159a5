// Exploration comes with the algorithm: TD3 and DDPG actors add their noise to the tanh
// action, SAC actors sample their own policy.
#include "actor/exploration.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "actor/noise.h"

namespace polyak {
namespace {

TEST(ExplorationTest, Td3AddsItsActorsNoiseToThePolicysActionAndClips) {
  RunConfig c;
  c.run.algo = Algo::kTd3;
  c.topology.actors = 2;
  c.actor.noise_sigma_per_actor = {0.1, 0.7};
  auto exploration = make_exploration(c, 1, 2, Rng(5));
  GaussianNoise same(2, 0.7, Rng(5));  // actor 1's scale, the same stream
  const std::vector<float> out = {0.2f, 0.95f};
  std::vector<float> a(2), eps(2);
  int clipped = 0;
  for (int step = 0; step < 50; ++step) {
    exploration->act(out, a);
    same.sample(eps);
    for (int i = 0; i < 2; ++i) EXPECT_EQ(a[size_t(i)], std::clamp(out[size_t(i)] + eps[size_t(i)], -1.0f, 1.0f));
    clipped += a[1] == 1.0f;
  }
  EXPECT_GT(clipped, 0);
}

// Over many draws, atanh(a) has the policy's mean and standard deviation exp(log-std),
// whatever actor.noise says.
TEST(ExplorationTest, SacSamplesTanhOfTheGaussianItsPolicyOutputs) {
  RunConfig c;
  c.run.algo = Algo::kSac;
  c.actor.noise = NoiseKind::kOu;  // not SAC's business
  auto exploration = make_exploration(c, 0, 2, Rng(11));
  const std::vector<float> out = {0.3f, -0.5f, std::log(0.4f), std::log(0.1f)};  // means, log-stds
  std::vector<float> a(2);
  const int n = 20000;
  double sum[2] = {0, 0}, sum_sq[2] = {0, 0};
  for (int k = 0; k < n; ++k) {
    exploration->act(out, a);
    for (int i = 0; i < 2; ++i) {
      ASSERT_GT(a[size_t(i)], -1.0f);
      ASSERT_LT(a[size_t(i)], 1.0f);
      const double u = std::atanh(double(a[size_t(i)]));
      sum[i] += u;
      sum_sq[i] += u * u;
    }
  }
  const double sigma[2] = {0.4, 0.1};
  for (int i = 0; i < 2; ++i) {
    const double mean = sum[i] / n, sd = std::sqrt(sum_sq[i] / n - mean * mean);
    EXPECT_NEAR(mean, out[size_t(i)], 4 * sigma[i] / std::sqrt(n)) << "dimension " << i;
    EXPECT_NEAR(sd, sigma[i], 0.03 * sigma[i]) << "dimension " << i;
  }
}

TEST(ExplorationTest, SacsSmallestStandardDeviationActsWithTheMean) {
  RunConfig c;
  c.run.algo = Algo::kSac;
  auto exploration = make_exploration(c, 0, 1, Rng(2));
  const std::vector<float> out = {0.8f, -50.0f};  // log-std clamped to -20
  std::vector<float> a(1);
  exploration->act(out, a);
  EXPECT_NEAR(a[0], std::tanh(0.8f), 1e-6f);
}

}  // namespace
}  // namespace polyak
