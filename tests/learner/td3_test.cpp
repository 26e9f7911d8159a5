// TD3 / DDPG update rule: target computation, delays, Polyak averaging, and that it learns.
#include "learner/td3.h"

#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "common/rng.h"
#include "tests/support/image_bandit.h"
#include "tests/support/models.h"
#include "tests/learner/random_batch.h"

namespace polyak::learner {
namespace {

Td3Options small_options() {
  Td3Options o;
  o.obs_dim = 3;
  o.action_dim = 2;
  o.hidden = {16, 16};
  o.batch_size = 8;
  o.seed = 7;
  return o;
}

// min_i Q'_i(s', a') computed column by column through the public networks.
float min_target_q(Td3& td3, const replay::Batch& b, int col, const Eigen::VectorXf& next_action) {
  Eigen::MatrixXf in(b.obs.rows() + next_action.size(), 1);
  in << b.next_obs.col(col), next_action;
  float q = testing::q_of(td3.critic_target(0), in)(0, 0);
  for (int i = 1; i < td3.options().num_critics; ++i) q = std::min(q, testing::q_of(td3.critic_target(i), in)(0, 0));
  return q;
}

TEST(Td3Test, TargetIsRewardPlusDiscountTimesMinOfTwinTargetCritics) {
  auto o = small_options();
  o.target_noise = 0;  // deterministic target action mu'(s')
  Td3 td3(o);
  const auto b = random_batch(o, 1);
  Eigen::RowVectorXf y(o.batch_size);
  td3.compute_target(b, y);
  int twins_differ = 0;
  for (int j = 0; j < o.batch_size; ++j) {
    const Eigen::VectorXf a = td3.actor_target().forward(b.next_obs.col(j), nn::Mode::kEval);
    Eigen::MatrixXf in(o.obs_dim + o.action_dim, 1);
    in << b.next_obs.col(j), a;
    const float q1 = testing::q_of(td3.critic_target(0), in)(0, 0);
    const float q2 = testing::q_of(td3.critic_target(1), in)(0, 0);
    twins_differ += q1 != q2;
    EXPECT_NEAR(y[j], b.rewards[j] + 0.99f * std::min(q1, q2), 1e-5f) << "column " << j;
  }
  EXPECT_GT(twins_differ, 0);  // the two critics are initialised independently
}

TEST(Td3Test, TerminatedTransitionsDoNotBootstrap) {
  auto o = small_options();
  o.target_noise = 0;
  Td3 td3(o);
  auto b = random_batch(o, 2);
  b.discounts.setZero();  // terminated: the actor stores discount 0
  Eigen::RowVectorXf y(o.batch_size);
  td3.compute_target(b, y);
  for (int j = 0; j < o.batch_size; ++j) EXPECT_FLOAT_EQ(y[j], b.rewards[j]);
}

TEST(Td3Test, TruncatedTransitionsBootstrapFromNextObservation) {
  auto o = small_options();
  o.target_noise = 0;
  Td3 td3(o);
  auto b = random_batch(o, 3);
  b.discounts.setConstant(0.98f);  // truncated: the actor keeps gamma
  Eigen::RowVectorXf y(o.batch_size);
  td3.compute_target(b, y);
  for (int j = 0; j < o.batch_size; ++j) {
    const Eigen::VectorXf a = td3.actor_target().forward(b.next_obs.col(j), nn::Mode::kEval);
    EXPECT_NEAR(y[j], b.rewards[j] + 0.98f * min_target_q(td3, b, j, a), 1e-5f);
  }
}

TEST(Td3Test, SmoothingNoiseIsClippedAndActionsStayInBounds) {
  Rng rng(11);
  Eigen::MatrixXf a = Eigen::MatrixXf::Zero(1, 20000);
  Td3::smooth_target_actions(a, 10.0f, 0.5f, rng);  // huge sigma: almost all noise clipped
  EXPECT_LE(a.maxCoeff(), 0.5f);
  EXPECT_GE(a.minCoeff(), -0.5f);
  EXPECT_GT((a.array().abs() == 0.5f).count(), 19000);

  Eigen::MatrixXf near_bound = Eigen::MatrixXf::Constant(1, 20000, 0.9f);
  Td3::smooth_target_actions(near_bound, 0.2f, 0.5f, rng);
  EXPECT_LE(near_bound.maxCoeff(), 1.0f);  // clipped to the action bound
  EXPECT_GE(near_bound.minCoeff(), 0.4f - 1e-6f);  // 0.9 - clip

  Eigen::MatrixXf small = Eigen::MatrixXf::Zero(1, 20000);
  Td3::smooth_target_actions(small, 0.1f, 0.5f, rng);  // clip at 5 sigma: nearly N(0, 0.1)
  const float mean = small.mean();
  const float std = std::sqrt((small.array() - mean).square().mean());
  EXPECT_NEAR(mean, 0.0f, 0.005f);
  EXPECT_NEAR(std, 0.1f, 0.005f);
}

TEST(Td3Test, TargetSmoothingChangesTheTargetAction) {
  auto o = small_options();
  o.target_noise = 0.2;
  Td3 noisy(o);
  o.target_noise = 0;
  Td3 clean(o);  // same seed: same networks
  const auto b = random_batch(o, 4);
  Eigen::RowVectorXf y_noisy(o.batch_size), y_clean(o.batch_size);
  noisy.compute_target(b, y_noisy);
  clean.compute_target(b, y_clean);
  EXPECT_GT((y_noisy - y_clean).cwiseAbs().maxCoeff(), 0.0f);
}

TEST(Td3Test, ActorAndTargetsUpdateOnlyEveryPolicyDelaySteps) {
  auto o = small_options();
  o.policy_delay = 2;
  o.tau = 0.1;
  Td3 td3(o);
  const auto b = random_batch(o, 5);
  const std::vector<float> actor0(td3.actor().params().begin(), td3.actor().params().end());
  const std::vector<float> target0(td3.critic_target(0).params().begin(), td3.critic_target(0).params().end());

  const auto s1 = td3.update(b);  // update 1: critics only
  EXPECT_FALSE(s1.actor_updated);
  EXPECT_TRUE(std::equal(actor0.begin(), actor0.end(), td3.actor().params().begin()));
  EXPECT_TRUE(std::equal(target0.begin(), target0.end(), td3.critic_target(0).params().begin()));

  const auto s2 = td3.update(b);  // update 2: actor, then Polyak averaging of every target
  EXPECT_TRUE(s2.actor_updated);
  EXPECT_FALSE(std::equal(actor0.begin(), actor0.end(), td3.actor().params().begin()));
  const auto critic = td3.critic(0).params();
  const auto target = td3.critic_target(0).params();
  for (size_t i = 0; i < target0.size(); ++i) {
    ASSERT_NEAR(target[i], 0.1f * critic[i] + 0.9f * target0[i], 1e-6f) << "parameter " << i;
  }
}

TEST(Td3Test, TdErrorsAreTheLargerTwinErrorAgainstTheTargetBeforeTheStep) {
  auto o = small_options();
  o.target_noise = 0;  // deterministic target, so y can be recomputed outside
  Td3 td3(o);
  const auto b = random_batch(o, 11);
  Eigen::RowVectorXf y(o.batch_size);
  td3.compute_target(b, y);
  Eigen::MatrixXf in(o.obs_dim + o.action_dim, o.batch_size);
  in << b.obs, b.actions;
  const Eigen::MatrixXf q1 = testing::q_of(td3.critic(0), in), q2 = testing::q_of(td3.critic(1), in);
  td3.update(b);
  for (int j = 0; j < o.batch_size; ++j) {
    const float want = std::max(std::abs(q1(0, j) - y[j]), std::abs(q2(0, j) - y[j]));
    EXPECT_NEAR(td3.td_errors()[j], want, 1e-5f) << "column " << j;
  }
}

TEST(Td3Test, ImportanceWeightsScaleEachTransitionsShareOfTheCriticGradient) {
  // Weight B on column 0 and 0 elsewhere must give the gradient of a batch made of B
  // copies of column 0 with unit weights: (2/B) * B * (Q - y) dQ either way.
  auto o = small_options();
  o.target_noise = 0;
  auto weighted = random_batch(o, 12);
  weighted.weights.setZero();
  weighted.weights[0] = float(o.batch_size);
  auto copies = weighted;
  for (int j = 1; j < o.batch_size; ++j) {
    copies.obs.col(j) = copies.obs.col(0);
    copies.next_obs.col(j) = copies.next_obs.col(0);
    copies.actions.col(j) = copies.actions.col(0);
    copies.rewards[j] = copies.rewards[0];
    copies.discounts[j] = copies.discounts[0];
  }
  copies.weights.setOnes();
  Td3 a(o), b(o);  // same seed: same initial networks
  a.update(weighted);
  b.update(copies);
  const auto ga = a.critic(0).grads(), gb = b.critic(0).grads();
  ASSERT_EQ(ga.size(), gb.size());
  double largest = 0;
  for (size_t i = 0; i < ga.size(); ++i) largest = std::max(largest, double(std::abs(gb[i])));
  ASSERT_GT(largest, 0);
  for (size_t i = 0; i < ga.size(); ++i) ASSERT_NEAR(ga[i], gb[i], 1e-5 * largest) << "parameter " << i;
  // And zero weights contribute nothing: column 1 alone changes nothing in `weighted`.
  auto moved = weighted;
  moved.rewards[1] += 100.0f;
  Td3 c(o);
  c.update(moved);
  const auto gc = c.critic(0).grads();
  for (size_t i = 0; i < ga.size(); ++i) ASSERT_EQ(ga[i], gc[i]) << "parameter " << i;
}

TEST(Td3Test, DdpgUsesOneCriticAndUpdatesTheActorEveryStep) {
  const auto o = ddpg_options(small_options());
  EXPECT_EQ(o.num_critics, 1);
  EXPECT_EQ(o.policy_delay, 1);
  EXPECT_EQ(o.target_noise, 0.0);
  Td3 ddpg(o);
  const auto b = random_batch(o, 6);
  EXPECT_TRUE(ddpg.update(b).actor_updated);
  Eigen::RowVectorXf y(o.batch_size);
  ddpg.compute_target(b, y);
  for (int j = 0; j < o.batch_size; ++j) {
    const Eigen::VectorXf a = ddpg.actor_target().forward(b.next_obs.col(j), nn::Mode::kEval);
    EXPECT_NEAR(y[j], b.rewards[j] + 0.99f * min_target_q(ddpg, b, j, a), 1e-5f);
  }
}

// A one-step task (discount 0): reward -(a - a*(s))^2 with a*(s) = 0.5 s. Both algorithms
// must drive the actor to a*(s): the critic learns the reward surface and the actor climbs it.
void expect_learns_bandit(Td3Options o) {
  o.obs_dim = 1;
  o.action_dim = 1;
  o.hidden = {32, 32};
  o.batch_size = 64;
  o.actor_lr = 3e-3;
  o.critic_lr = 3e-3;
  Td3 td3(o);
  Rng rng(99);
  replay::Batch b(1, 1, o.batch_size);
  for (int step = 0; step < 3000; ++step) {
    for (int j = 0; j < o.batch_size; ++j) {
      const float s = float(rng.uniform(-1, 1)), a = float(rng.uniform(-1, 1));
      b.obs(0, j) = s;
      b.next_obs(0, j) = s;
      b.actions(0, j) = a;
      b.rewards[j] = -(a - 0.5f * s) * (a - 0.5f * s);
      b.discounts[j] = 0.0f;
    }
    td3.update(b);
  }
  for (float s : {-0.8f, -0.3f, 0.0f, 0.4f, 0.9f}) {
    Eigen::MatrixXf in(1, 1);
    in(0, 0) = s;
    EXPECT_NEAR(td3.actor().forward(in, nn::Mode::kEval)(0, 0), 0.5f * s, 0.1f) << "s = " << s;
  }
}

TEST(Td3Test, Td3LearnsAOneStepContinuousBandit) { expect_learns_bandit(small_options()); }

// The same task seen as an image: an 8 x 8 frame, dark but for one bright column x, whose
// best action is a*(x) = 0.8 (x - 3.5) / 3.5. A convolutional actor and critic with batch
// normalisation must learn it in training mode and act on it in eval mode (the running
// statistics), as actors and evaluation do.
TEST(Td3Test, ConvolutionalNetworksWithBatchNormLearnAnImageBandit) {
  auto o = small_options();
  o.obs_dim = 64;
  o.action_dim = 1;
  o.batch_size = 64;
  o.actor_lr = 3e-3;
  o.critic_lr = 3e-3;
  o.layers.observation = {8, 8, 1};
  o.layers.actor = nn::parse_layers({"pixels", "conv2d(8, kernel 3, stride 1)", "batch_norm", "relu", "flatten", "dense(32)",
                          "batch_norm", "relu", "dense(out)", "tanh"});
  o.layers.critic_observation = nn::parse_layers({"pixels", "conv2d(8, kernel 3, stride 1)", "batch_norm", "relu", "flatten",
                                       "dense(32)", "relu"});
  o.layers.critic = nn::parse_layers({"dense(32)", "relu", "dense(out)"});
  Td3 td3(o);
  ASSERT_FALSE(td3.actor().state().empty());
  Rng rng(5);
  replay::Batch b(test::kBanditPixels, 1, o.batch_size);
  for (int step = 0; step < 3000; ++step) {
    test::fill_bandit_batch(b, rng);
    td3.update(b);
  }
  Eigen::MatrixXf in(test::kBanditPixels, 1);
  for (int x = 0; x < 8; ++x) {
    test::bandit_frame(x, in.data());
    EXPECT_NEAR(td3.actor().forward(in, nn::Mode::kEval)(0, 0), test::bandit_best(x), 0.1f) << "bright column " << x;
  }
}
TEST(Td3Test, DdpgLearnsAOneStepContinuousBandit) { expect_learns_bandit(ddpg_options(small_options())); }

}  // namespace
}  // namespace polyak::learner
