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

// DQN actors are epsilon-greedy over the bins, with Ape-X's epsilon per actor: the greedy
// action 1 - epsilon of the time (and a random action that lands on it by chance), else a
// uniform bin per dimension.
TEST(ExplorationTest, DqnIsEpsilonGreedyOverTheBinsWithEachActorsEpsilon) {
  RunConfig c;
  c.run.algo = Algo::kDqn;
  c.learner.dqn_bins = 5;
  c.topology.actors = 3;
  c.actor.epsilon = 0.4;
  c.actor.epsilon_spread = 7;
  EXPECT_DOUBLE_EQ(c.epsilon(0), 0.4);
  EXPECT_DOUBLE_EQ(c.epsilon(1), std::pow(0.4, 4.5));
  EXPECT_DOUBLE_EQ(c.epsilon(2), std::pow(0.4, 8.0));
  // Greedy: bin 3 (0.5) in dimension 0, bin 0 (-1) in dimension 1.
  const std::vector<float> out = {0, 1, 2, 3, 1, /**/ 5, 4, 3, 2, 1};
  for (int actor : {0, 1}) {
    auto exploration = make_exploration(c, actor, 2, Rng(uint64_t(17 + actor)));
    const int n = 40000;
    int greedy = 0;
    std::vector<int> bins0(5, 0);
    std::vector<float> a(2);
    for (int k = 0; k < n; ++k) {
      exploration->act(out, a);
      const int j0 = int(std::lround((a[0] + 1) * 2)), j1 = int(std::lround((a[1] + 1) * 2));
      ASSERT_FLOAT_EQ(a[0], -1 + 0.5f * float(j0));  // always a bin's value
      ASSERT_FLOAT_EQ(a[1], -1 + 0.5f * float(j1));
      ++bins0[size_t(j0)];
      greedy += j0 == 3 && j1 == 0;
    }
    const double eps = c.epsilon(actor);
    const double p_greedy = (1 - eps) + eps / 25;  // a random action is greedy 1 time in 25
    EXPECT_NEAR(double(greedy) / n, p_greedy, 4 * std::sqrt(p_greedy * (1 - p_greedy) / n)) << "actor " << actor;
    if (actor == 0) {
      for (int j : {0, 1, 2, 4}) EXPECT_NEAR(double(bins0[size_t(j)]) / n, eps / 5, 0.006) << "bin " << j;
    }
  }
  c.actor.epsilon_spread = 0;
  EXPECT_DOUBLE_EQ(c.epsilon(2), 0.4);
}

}  // namespace
}  // namespace polyak
