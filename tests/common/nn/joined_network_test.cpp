// Two chains joined into a third (a critic Q(s, a)): gradients with respect to the
// parameters, the action and the observation against central finite differences in double,
// with both branches and with the action joining as it is (DDPG's critic); refusals naming
// the branch (the CarRacing document's critic is checked from its config in model_test.cpp).
#include "common/nn/joined_network.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <string>
#include <vector>

#include "common/rng.h"
#include "tests/support/gradient_check.h"

namespace polyak::nn {
namespace {

using Eigen::MatrixXd;
using K = LayerSpec::Kind;
using ::testing::HasSubstr;

void expect_gradients_match(const std::vector<LayerSpec>& obs_layers, const std::vector<LayerSpec>& action_layers) {
  const std::vector<LayerSpec> joint = {{.kind = K::kDense, .size = 6}, {.kind = K::kRelu}, {.kind = K::kDense, .size = 1}};
  BasicJoinedNetwork<double> net({5, 5, 1}, obs_layers, 2, action_layers, joint, 4);
  OwnedLayerParams<double> p(net.num_params(), net.num_state());
  Rng rng(1);
  net.init_default(p.values, p.state, rng);
  const std::vector<double> state = p.state;
  MatrixXd obs = test::random_normal(rng, 25, 4), action = test::random_normal(rng, 2, 4);
  const MatrixXd r = test::random_normal(rng, 1, 4);
  auto loss = [&] {
    p.state = state;
    return (net.forward(p.view(), obs, action, Mode::kTrain).array() * r.array()).sum();
  };
  (void)loss();
  const MatrixXd d_action = net.backward_input(p.view(), r, ParamGrads::kCompute);
  const MatrixXd d_obs = net.observation_grad();
  const std::vector<double> grads = p.grads;
  test::expect_central_differences(grads.data(), p.values.data(), grads.size(), loss, "parameter");
  test::expect_central_differences(d_action.data(), action.data(), std::size_t(action.size()), loss, "action");
  test::expect_central_differences(d_obs.data(), obs.data(), std::size_t(obs.size()), loss, "obs");
}

TEST(JoinedNetworkTest, GradientsThroughBothBranchesMatchFiniteDifferences) {
  expect_gradients_match({{.kind = K::kConv2d, .size = 2, .kernel = 2, .stride = 2}, {.kind = K::kFlatten},
                          {.kind = K::kBatchNorm, .epsilon = 1e-3}, {.kind = K::kDense, .size = 5}, {.kind = K::kTanh}},
                         {{.kind = K::kBatchNorm, .epsilon = 1e-3}, {.kind = K::kDense, .size = 3}, {.kind = K::kRelu}});
}

// The actor's update asks only for dL/d(action): the same values without the parameter
// gradients and without back-propagating the observation branch.
TEST(JoinedNetworkTest, WithoutParameterGradientsTheActionGradientIsTheSameAndTheObservationBranchIsLeftOut) {
  const std::vector<LayerSpec> obs = {{.kind = K::kConv2d, .size = 2, .kernel = 2, .stride = 2}, {.kind = K::kFlatten},
                                      {.kind = K::kDense, .size = 5}, {.kind = K::kTanh}};
  const std::vector<LayerSpec> action = {{.kind = K::kDense, .size = 3}, {.kind = K::kRelu}};
  const std::vector<LayerSpec> joint = {{.kind = K::kDense, .size = 6}, {.kind = K::kRelu}, {.kind = K::kDense, .size = 1}};
  BasicJoinedNetwork<double> net({5, 5, 1}, obs, 2, action, joint, 4);
  OwnedLayerParams<double> p(net.num_params(), net.num_state());
  Rng rng(2);
  net.init_default(p.values, p.state, rng);
  const MatrixXd o = test::random_normal(rng, 25, 4), a = test::random_normal(rng, 2, 4), r = test::random_normal(rng, 1, 4);
  (void)net.forward(p.view(), o, a, Mode::kEval);
  const MatrixXd full = net.backward_input(p.view(), r, ParamGrads::kCompute);
  (void)net.forward(p.view(), o, a, Mode::kEval);
  const std::vector<double> before = p.grads;
  const MatrixXd skipped = net.backward_input(p.view(), r, ParamGrads::kSkip);
  EXPECT_EQ(skipped, full);
  EXPECT_EQ(p.grads, before);  // untouched
  EXPECT_THROW((void)net.observation_grad(), std::logic_error);
}

// The critic's own update reads no input gradient: backward() gives backward_input's
// parameter gradients bit for bit, with both branches, with none, and computes no
// observation gradient.
TEST(JoinedNetworkTest, BackwardGivesTheSameParameterGradientsWithoutTheInputGradients) {
  const std::vector<LayerSpec> obs = {{.kind = K::kPixels}, {.kind = K::kConv2d, .size = 2, .kernel = 2, .stride = 2},
                                      {.kind = K::kFlatten}, {.kind = K::kDense, .size = 5}, {.kind = K::kTanh}};
  const std::vector<LayerSpec> action = {{.kind = K::kDense, .size = 3}, {.kind = K::kRelu}};
  const std::vector<LayerSpec> joint = {{.kind = K::kDense, .size = 6}, {.kind = K::kRelu}, {.kind = K::kDense, .size = 1}};
  for (const bool branches : {true, false}) {
    BasicJoinedNetwork<double> net({5, 5, 1}, branches ? obs : std::vector<LayerSpec>{}, 2,
                                   branches ? action : std::vector<LayerSpec>{}, joint, 4);
    OwnedLayerParams<double> p(net.num_params(), net.num_state());
    Rng rng(5);
    net.init_default(p.values, p.state, rng);
    const MatrixXd o = test::random_normal(rng, 25, 4) * 50.0, a = test::random_normal(rng, 2, 4);
    const MatrixXd r = test::random_normal(rng, 1, 4);
    (void)net.forward(p.view(), o, a, Mode::kEval);
    (void)net.backward_input(p.view(), r, ParamGrads::kCompute);
    const std::vector<double> expected = p.grads;
    std::fill(p.grads.begin(), p.grads.end(), -7.0);
    (void)net.forward(p.view(), o, a, Mode::kEval);
    net.backward(p.view(), r);
    EXPECT_EQ(p.grads, expected) << (branches ? "with branches" : "without");
    EXPECT_THROW((void)net.observation_grad(), std::logic_error);
  }
}

TEST(JoinedNetworkTest, AnEmptyActionBranchJoinsTheActionAsItIsAsDdpgsCriticDoes) {
  expect_gradients_match({{.kind = K::kDense, .size = 7}, {.kind = K::kRelu}}, {});
}

TEST(JoinedNetworkTest, RefusalsNameTheBranch) {
  auto refusal = [](std::vector<LayerSpec> obs, std::vector<LayerSpec> action, std::vector<LayerSpec> joint) {
    try {
      JoinedNetwork net({4, 4, 1}, obs, 2, action, joint, 4);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  const std::vector<LayerSpec> q = {{.kind = K::kDense, .size = 1}};
  EXPECT_THAT(refusal({{.kind = K::kFlatten}}, {}, q), HasSubstr("observation branch: Network: layer 0, flatten"));
  EXPECT_THAT(refusal({}, {{.kind = K::kConv2d, .size = 1, .kernel = 1}}, q), HasSubstr("action branch: Network: layer 0, conv2d"));
  EXPECT_THAT(refusal({}, {}, {}), HasSubstr("joint: Network: no layers"));
  JoinedNetwork net({4, 4, 1}, {}, 2, {}, q, 4);
  OwnedLayerParams<float> p(net.num_params(), net.num_state());
  EXPECT_EQ(net.num_params(), 19);  // 18 inputs joined into one unit
  EXPECT_THROW(net.backward_input(p.view(), Eigen::MatrixXf::Zero(1, 2)), std::logic_error);
  EXPECT_THROW(net.forward(p.view(), Eigen::MatrixXf::Zero(16, 2), Eigen::MatrixXf::Zero(2, 3), Mode::kEval),
               std::invalid_argument);
}

}  // namespace
}  // namespace polyak::nn
