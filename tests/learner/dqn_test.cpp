// The discretised DQN's update rule: bins, the double-DQN target shared by the branches
// (hand-computed), the loss gradient against finite differences (in double), importance
// weights, hard and soft targets, a one-step bandit per dimension, checkpoints and the keys.
#include "learner/dqn.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

#include "common/config.h"
#include "common/policy_head.h"
#include "common/rng.h"
#include "learner/checkpoint.h"
#include "tests/learner/random_batch.h"
#include "tests/support/models.h"
#include "tests/support/allocation_counter.h"

namespace polyak::learner {
namespace {

DqnOptions small_options() {
  DqnOptions o;
  o.obs_dim = 3;
  o.action_dim = 2;
  o.bins = 5;
  o.hidden = {8, 8};
  o.batch_size = 6;
  o.lr = 1e-3;
  o.tau = 0.1;
  o.seed = 5;
  return o;
}

replay::Batch batch_of(const DqnOptions& o, uint64_t seed) {
  replay::Batch b = random_batch(o.obs_dim, o.action_dim, o.batch_size, seed);
  Rng rng(seed + 1000);
  for (Eigen::Index i = 0; i < b.weights.size(); ++i) b.weights[i] = float(rng.uniform(0.2, 1));
  return b;
}

// The network's output made constant: last layer's weights 0, its biases `values`.
void set_constant_output(nn::Mlp& net, const std::vector<float>& values) {
  const int last = net.num_layers() - 1;
  net.weight(last).setZero();
  for (size_t j = 0; j < values.size(); ++j) net.bias(last)[Eigen::Index(j)] = values[j];
}

TEST(DqnTest, EachActionValueGoesToItsNearestBin) {
  // 5 bins: -1, -0.5, 0, 0.5, 1.
  EXPECT_EQ(Dqn::bin_of(-1.0f, 5), 0);
  EXPECT_EQ(Dqn::bin_of(-0.76f, 5), 0);
  EXPECT_EQ(Dqn::bin_of(-0.74f, 5), 1);
  EXPECT_EQ(Dqn::bin_of(0.0f, 5), 2);
  EXPECT_EQ(Dqn::bin_of(0.26f, 5), 3);
  EXPECT_EQ(Dqn::bin_of(1.0f, 5), 4);
  EXPECT_EQ(Dqn::bin_of(7.0f, 5), 4);    // clamped
  EXPECT_EQ(Dqn::bin_of(-7.0f, 5), 0);
  // Every bin's own value maps back to it, for odd and even counts.
  for (int k : {2, 4, 11}) {
    for (int j = 0; j < k; ++j) EXPECT_EQ(Dqn::bin_of(bin_value(j, k), k), j) << k << " bins, bin " << j;
  }
}

TEST(DqnTest, TheTargetIsDoubleDqnsValueOfTheOnlineArgmaxMeanedOverTheBranches) {
  const auto o = small_options();  // 2 dimensions x 5 bins
  Dqn d(o);
  // Online: dimension 0 prefers bin 1, dimension 1 bin 4. Target: its own maxima elsewhere.
  set_constant_output(testing::mlp(d.q()), {1, 5, 2, 0, 3, /**/ 0, -1, 3, 2, 4});
  set_constant_output(testing::mlp(d.q_target()), {10, 20, 30, 0, 5, /**/ 7, 8, 9, 1, 2});
  auto b = batch_of(o, 1);
  b.rewards << 1, -2, 0.5f, 0, 3, 1;
  b.discounts << 0.5f, 0.9f, 0, 1, 0.25f, 0;  // two terminal transitions
  Eigen::RowVectorXf y(o.batch_size);
  d.compute_target(b, y);
  const float value = (20 + 2) / 2.0f;  // Q'_0(s', 1) = 20 and Q'_1(s', 4) = 2, meaned
  for (int i = 0; i < o.batch_size; ++i) EXPECT_FLOAT_EQ(y[i], b.rewards[i] + b.discounts[i] * value) << i;
  // Not the target's own maximum (30 and 9: plain DQN's over-estimate).
  EXPECT_NE(y[0], 1 + 0.5f * (30 + 9) / 2.0f);
}

// (1 / (B |A|)) sum_i w_i sum_d (Q_d(s_i, bin(a_id)) - y_i)^2 in double.
double loss(nn::BasicMlp<double>& q, const replay::Batch& b, const Eigen::RowVectorXf& y, int bins) {
  const Eigen::MatrixXd out = q.forward(b.obs.cast<double>());
  double sum = 0;
  for (Eigen::Index i = 0; i < out.cols(); ++i) {
    for (Eigen::Index d = 0; d < b.actions.rows(); ++d) {
      const double e = out(d * bins + Dqn::bin_of(b.actions(d, i), bins), i) - double(y[i]);
      sum += double(b.weights[i]) * e * e;
    }
  }
  return sum / double(out.cols() * b.actions.rows());
}

nn::BasicMlp<double> in_double(const nn::Mlp& net) {
  nn::BasicMlp<double> copy(net.layer_sizes(), net.hidden_activation(), net.output_activation(), net.max_batch());
  std::copy(net.params().begin(), net.params().end(), copy.params().begin());
  return copy;
}

TEST(DqnTest, TheGradientIsTheWeightedSquaredErrorsByFiniteDifferences) {
  const auto o = small_options();
  Dqn d(o);
  const auto b = batch_of(o, 2);
  Eigen::RowVectorXf y(o.batch_size);
  d.compute_target(b, y);  // held fixed: DQN does not differentiate its target
  auto q = in_double(testing::mlp(d.q()));
  const UpdateStats stats = d.update(b);
  EXPECT_NEAR(stats.critic_loss, loss(q, b, y, o.bins), 1e-5);
  const auto grads = d.q().grads();
  std::vector<double> fd(grads.size());
  const double h = 1e-6;
  double largest = 0;
  for (size_t k = 0; k < fd.size(); ++k) {
    const double saved = q.params()[k];
    q.params()[k] = saved + h;
    const double up = loss(q, b, y, o.bins);
    q.params()[k] = saved - h;
    const double down = loss(q, b, y, o.bins);
    q.params()[k] = saved;
    fd[k] = (up - down) / (2 * h);
    largest = std::max(largest, std::abs(fd[k]));
  }
  ASSERT_GT(largest, 1e-2);
  int checked = 0;
  for (size_t k = 0; k < fd.size(); ++k) {
    EXPECT_NEAR(grads[k], fd[k], 1e-4 * largest + 1e-3 * std::abs(fd[k])) << "parameter " << k;
    checked += std::abs(fd[k]) > 1e-3 * largest;
  }
  EXPECT_GT(checked, int(fd.size()) / 4);
}

TEST(DqnTest, TdErrorsAreTheMeanAbsoluteErrorOverBranchesBeforeTheStep) {
  const auto o = small_options();
  Dqn d(o);
  const auto b = batch_of(o, 3);
  Eigen::RowVectorXf y(o.batch_size);
  d.compute_target(b, y);
  const Eigen::MatrixXf q = d.q().forward(b.obs, nn::Mode::kEval);
  d.update(b);
  for (int i = 0; i < o.batch_size; ++i) {
    float sum = 0;
    for (int dim = 0; dim < o.action_dim; ++dim) sum += std::abs(q(dim * o.bins + Dqn::bin_of(b.actions(dim, i), o.bins), i) - y[i]);
    EXPECT_NEAR(d.td_errors()[i], sum / float(o.action_dim), 1e-5f) << i;
  }
}

TEST(DqnTest, SoftTargetsAverageAndHardTargetsAreCopiedEveryPeriod) {
  auto o = small_options();
  {
    Dqn d(o);
    const std::vector<float> before(d.q_target().params().begin(), d.q_target().params().end());
    d.update(batch_of(o, 4));
    for (size_t k = 0; k < before.size(); ++k) {
      EXPECT_NEAR(d.q_target().params()[k], 0.1f * d.q().params()[k] + 0.9f * before[k], 1e-6f) << k;
    }
  }
  o.target_period = 3;
  Dqn d(o);
  const std::vector<float> initial(d.q_target().params().begin(), d.q_target().params().end());
  for (int u = 1; u <= 2; ++u) {
    d.update(batch_of(o, uint64_t(10 + u)));
    EXPECT_TRUE(std::ranges::equal(d.q_target().params(), initial)) << "update " << u;
  }
  d.update(batch_of(o, 13));
  EXPECT_TRUE(std::ranges::equal(d.q_target().params(), d.q().params()));
  d.update(batch_of(o, 14));
  EXPECT_FALSE(std::ranges::equal(d.q_target().params(), d.q().params()));
}

// A one-step task per dimension (discount 0): reward -4 (a_0 - 0.5 s)^2 - 4 (a_1 + 0.5 s)^2,
// actions uniform. Each branch's greedy bin must be the bin nearest its best action.
TEST(DqnTest, LearnsAOneStepBanditInEachBranch) {
  DqnOptions o;
  o.obs_dim = 1;
  o.action_dim = 2;
  o.bins = 9;  // 0.25 apart
  o.hidden = {32, 32};
  o.batch_size = 256;
  o.lr = 1e-3;
  o.seed = 7;
  Dqn d(o);
  Rng rng(99);
  replay::Batch b(1, 2, o.batch_size);
  b.discounts.setZero();
  for (int step = 0; step < 4000; ++step) {
    for (int j = 0; j < o.batch_size; ++j) {
      const float s = float(rng.uniform(-1, 1)), a0 = float(rng.uniform(-1, 1)), a1 = float(rng.uniform(-1, 1));
      b.obs(0, j) = b.next_obs(0, j) = s;
      b.actions(0, j) = a0;
      b.actions(1, j) = a1;
      b.rewards[j] = -4 * (a0 - 0.5f * s) * (a0 - 0.5f * s) - 4 * (a1 + 0.5f * s) * (a1 + 0.5f * s);
    }
    d.update(b);
  }
  const PolicyHead head = PolicyHead::branching_q(o.bins);
  // States whose best actions are bins (0.5 s a multiple of 0.25): the neighbours are worse
  // by 0.25, which the other branch's random action (a reward variance of ~1.6) must not hide.
  for (float s : {-1.0f, -0.5f, 0.0f, 0.5f, 1.0f}) {
    Eigen::MatrixXf in(1, 1);
    in(0, 0) = s;
    const auto out = d.q().forward(in, nn::Mode::kEval);
    float action[2];
    deterministic_action(head, {out.data(), size_t(out.rows())}, action);
    EXPECT_NEAR(action[0], 0.5f * s, 1e-6f) << "s = " << s;
    EXPECT_NEAR(action[1], -0.5f * s, 1e-6f) << "s = " << s;
  }
}

TEST(DqnTest, ACheckpointedRunContinuesBitForBit) {
  auto o = small_options();
  o.obs_dim = 3;  // Pendulum-v1's, as a checkpoint names its environment
  o.action_dim = 1;
  const auto dir = std::filesystem::temp_directory_path() / ("polyak-dqn-ckpt-" + std::to_string(getpid()));
  std::filesystem::remove_all(dir);
  Dqn a(o);
  for (int i = 0; i < 5; ++i) a.update(batch_of(o, uint64_t(i)));
  save_checkpoint(dir.string(), a, {"Pendulum-v1", "dqn", 100, 5, o.bins});
  const std::vector<float> saved(a.q().params().begin(), a.q().params().end());
  auto other = o;
  other.seed = 99;
  Dqn b(other);
  ASSERT_FALSE(std::ranges::equal(a.q().params(), b.q().params()));
  const CheckpointInfo info = load_checkpoint(dir.string(), b);
  EXPECT_EQ(info.action_bins, o.bins);
  EXPECT_EQ(b.updates(), 5u);
  for (int i = 5; i < 9; ++i) {
    const auto batch = batch_of(o, uint64_t(i));
    EXPECT_EQ(a.update(batch).critic_loss, b.update(batch).critic_loss) << "update " << i;
  }
  EXPECT_TRUE(std::ranges::equal(a.q().params(), b.q().params()));
  EXPECT_TRUE(std::ranges::equal(a.q_target().params(), b.q_target().params()));
  // The policy as `polyak eval` loads it: the Q network under its head.
  const auto policy = load_policy(dir.string());
  EXPECT_EQ(policy->head(), PolicyHead::branching_q(o.bins));
  EXPECT_TRUE(std::ranges::equal(policy->network().params(), saved));
  std::filesystem::remove_all(dir);
}

TEST(DqnTest, RefusesTooFewBinsAndANegativePeriod) {
  auto o = small_options();
  o.bins = 1;
  EXPECT_THROW(Dqn{o}, std::invalid_argument);
  o = small_options();
  o.target_period = -1;
  EXPECT_THROW(Dqn{o}, std::invalid_argument);
}

TEST(DqnTest, UpdateAllocatesNothing) {
  DqnOptions o;
  o.obs_dim = 24;  // the walker's
  o.action_dim = 4;
  o.bins = 11;
  o.hidden = {256, 256};
  o.batch_size = 256;
  Dqn d(o);
  const auto b = batch_of(o, 8);
  d.update(b);
  AllocationCounter counter;
  for (int i = 0; i < 3; ++i) d.update(b);
  EXPECT_EQ(counter.count(), 0);
}

TEST(DqnTest, TheRunsKeysReachTheOptions) {
  const RunConfig c = parse_config(
      "[run]\nalgo = \"dqn\"\nseed = 3\n[learner]\ndqn_bins = 7\ndqn_target_period = 500\ncritic_lr = 2e-4\nhidden = [32]\n",
      "test.toml");
  const DqnOptions o = dqn_options(c, 3, 1);
  EXPECT_EQ(o.bins, 7);
  EXPECT_EQ(o.target_period, 500);
  EXPECT_DOUBLE_EQ(o.lr, 2e-4);
  EXPECT_EQ(o.hidden, std::vector<int>{32});
  EXPECT_EQ(policy_head(c), PolicyHead::branching_q(7));
}

}  // namespace
}  // namespace polyak::learner
