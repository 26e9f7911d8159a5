// Policy heads: what each algorithm's policy network outputs and which deterministic action
// evaluation, rollouts and the ONNX export take from it.
#include "common/policy_head.h"
#include "tests/support/models.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>

#include "common/network_policy.h"
#include "common/rng.h"

namespace polyak {
namespace {

TEST(PolicyHeadTest, EachAlgorithmHasItsHead) {
  EXPECT_EQ(policy_head(Algo::kTd3, 0), PolicyHead::kTanh);
  EXPECT_EQ(policy_head(Algo::kDdpg, 0), PolicyHead::kTanh);
  EXPECT_EQ(policy_head(Algo::kSac, 0), PolicyHead::kTanhGaussian);
  EXPECT_EQ(policy_output_size(PolicyHead::kTanh, 3), 3);
  EXPECT_EQ(policy_output_size(PolicyHead::kTanhGaussian, 3), 6);  // mean and log-std
  const nn::Mlp net = make_policy_network(PolicyHead::kTanhGaussian, 5, {8}, 3, 2);
  EXPECT_EQ(net.layer_sizes(), (std::vector<int>{5, 8, 6}));
  EXPECT_EQ(net.output_activation(), nn::Activation::kIdentity);
}

TEST(PolicyHeadTest, DqnsBranchingHeadHasBinsOutputsPerDimensionAndNeedsTwoBins) {
  EXPECT_EQ(policy_head(Algo::kDqn, 7), PolicyHead::branching_q(7));
  EXPECT_THROW(policy_head(Algo::kDqn, 1), std::invalid_argument);
  EXPECT_EQ(policy_output_size(PolicyHead::branching_q(7), 4), 28);
  const nn::Mlp net = make_policy_network(PolicyHead::branching_q(7), 24, {8}, 4, 2);
  EXPECT_EQ(net.layer_sizes(), (std::vector<int>{24, 8, 28}));
  EXPECT_EQ(net.output_activation(), nn::Activation::kIdentity);  // Q values
  EXPECT_THROW(deterministic_network(PolicyHead::branching_q(7), net, 4), std::invalid_argument);
}

TEST(PolicyHeadTest, TheBranchingHeadsDeterministicActionIsEachDimensionsBestBin) {
  // 5 bins (-1, -0.5, 0, 0.5, 1) for each of 3 dimensions, Q values row d * 5 + j.
  const std::vector<float> out = {0, 1, 9, 2, 3, /**/ 7, -1, 0, 0, 6.9f, /**/ -4, -3, -2, -1, 0};
  std::vector<float> a(3);
  deterministic_action(PolicyHead::branching_q(5), out, a);
  EXPECT_EQ(a[0], 0.0f);
  EXPECT_EQ(a[1], -1.0f);
  EXPECT_EQ(a[2], 1.0f);
  EXPECT_EQ(bin_value(0, 2), -1.0f);
  EXPECT_EQ(bin_value(1, 2), 1.0f);
  EXPECT_FLOAT_EQ(bin_value(3, 11), -0.4f);
}

TEST(PolicyHeadTest, TheGaussiansDeterministicActionIsTanhOfTheMean) {
  const std::vector<float> out = {0.5f, -3.0f, 1.0f, -19.0f};  // mean 0.5, -3; log-std 1, -19
  std::vector<float> a(2);
  deterministic_action(PolicyHead::kTanhGaussian, out, a);
  EXPECT_FLOAT_EQ(a[0], std::tanh(0.5f));
  EXPECT_FLOAT_EQ(a[1], std::tanh(-3.0f));
  deterministic_action(PolicyHead::kTanh, out, a);
  EXPECT_EQ(a[0], 0.5f);
  EXPECT_EQ(a[1], -3.0f);
}

// What the ONNX export writes for SAC: the network of tanh(mean), which must give the
// actions NetworkPolicy gives (both deterministic).
TEST(PolicyHeadTest, TheDeterministicNetworkComputesTheDeterministicAction) {
  const Space box{{-2.0f, 0.0f}, {2.0f, 1.0f}};
  NetworkPolicy sac(4, {7, 5}, box, 3, PolicyHead::kTanhGaussian);
  Rng rng(8);
  sac.network().init(rng, std::nullopt);
  nn::Mlp mean = deterministic_network(PolicyHead::kTanhGaussian, testing::mlp(sac.network()), 2);
  EXPECT_EQ(mean.layer_sizes(), (std::vector<int>{4, 7, 5, 2}));
  EXPECT_EQ(mean.output_activation(), nn::Activation::kTanh);
  Eigen::MatrixXf obs(4, 3);
  for (Eigen::Index i = 0; i < obs.size(); ++i) obs.data()[i] = float(rng.uniform(-2, 2));
  const Eigen::MatrixXf expected = sac.deterministic(obs);
  for (int j = 0; j < 3; ++j) {
    const Eigen::VectorXf a = mean.forward(obs.col(j));
    EXPECT_NEAR(a(0), expected(0, j), 1e-6f);
    EXPECT_NEAR(a(1), expected(1, j), 1e-6f);
    const Eigen::VectorXf out = sac.forward(obs.col(j));
    EXPECT_NEAR(a(0), std::tanh(out(0)), 1e-6f);  // the mean rows, not the log-std ones
  }
  // act(): tanh(mean) mapped onto the box.
  std::vector<float> env_action(2);
  sac.act({obs.col(0).data(), 4}, env_action);
  EXPECT_NEAR(env_action[0], -2.0f + (expected(0, 0) + 1.0f) * 2.0f, 1e-5f);
  EXPECT_NEAR(env_action[1], (expected(1, 0) + 1.0f) * 0.5f, 1e-5f);
}

TEST(PolicyHeadTest, ADeterministicNetworkOfTheWrongSizeIsRefused) {
  const nn::Mlp td3 = make_policy_network(PolicyHead::kTanh, 3, {4}, 2, 1);
  EXPECT_THROW(deterministic_network(PolicyHead::kTanhGaussian, td3, 2), std::invalid_argument);
  const nn::Mlp copy = deterministic_network(PolicyHead::kTanh, td3, 2);
  EXPECT_TRUE(std::ranges::equal(copy.params(), td3.params()));
}

}  // namespace
}  // namespace polyak
