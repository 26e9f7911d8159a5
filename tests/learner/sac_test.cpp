// SAC: the tanh-Gaussian log-probability and its gradients against finite differences, the
// soft Bellman target against a column-by-column reference, the actor's and the
// temperature's gradients, the delays, checkpoints that resume bit for bit, and that it
// learns.
#include "learner/sac.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <unistd.h>
#include <vector>

#include "common/policy_head.h"
#include "common/rng.h"
#include "tests/support/models.h"
#include "learner/checkpoint.h"
#include "tests/learner/random_batch.h"

namespace polyak::learner {
namespace {
namespace fs = std::filesystem;

SacOptions small_options() {
  SacOptions o;
  o.obs_dim = 3;
  o.action_dim = 2;
  o.hidden = {16, 16};
  o.batch_size = 8;
  o.seed = 7;
  o.init_temperature = 0.5;
  return o;
}

replay::Batch batch_for(const SacOptions& o, uint64_t seed) {
  return random_batch(o.obs_dim, o.action_dim, o.batch_size, seed);
}

// --- the tanh-squashed Gaussian, in double ---------------------------------------------

TEST(TanhGaussianTest, StableTanhCorrectionIsLogOfOneMinusTanhSquared) {
  for (double u : {-6.0, -2.5, -1.0, -0.3, 0.0, 0.2, 0.9, 3.0, 6.0}) {
    EXPECT_NEAR(tanh_gaussian::log_one_minus_tanh_squared(u), std::log(1.0 - std::tanh(u) * std::tanh(u)), 1e-9)
        << "u = " << u;
  }
  // Where 1 - tanh(u)^2 rounds to 0 the stable form still gives log(4) - 2|u| (sech^2 u
  // ~ 4 exp(-2|u|)).
  for (double u : {-40.0, 25.0, 400.0}) {
    EXPECT_NEAR(tanh_gaussian::log_one_minus_tanh_squared(u), std::log(4.0) - 2.0 * std::abs(u), 1e-9) << u;
  }
}

TEST(TanhGaussianTest, LogProbIsTheGaussianDensityOfUMinusTheTanhJacobian) {
  const double mean = 0.3, raw_log_std = -0.7, eps = 1.1;
  const double sigma = std::exp(raw_log_std), u = mean + sigma * eps, a = std::tanh(u);
  // log N(u; mean, sigma) written out from the density, then the change of variables a = tanh(u).
  const double gaussian = -(u - mean) * (u - mean) / (2 * sigma * sigma) - std::log(sigma * std::sqrt(2 * M_PI));
  EXPECT_NEAR(tanh_gaussian::log_prob(mean, raw_log_std, eps), gaussian - std::log(1 - a * a), 1e-12);
  EXPECT_NEAR(tanh_gaussian::action(mean, raw_log_std, eps), a, 1e-15);
  // The log-std is clamped to [-20, 2]: a raw 5 acts as 2.
  EXPECT_EQ(tanh_gaussian::log_prob(mean, 5.0, eps), tanh_gaussian::log_prob(mean, 2.0, eps));
  EXPECT_EQ(tanh_gaussian::action(mean, -30.0, eps), tanh_gaussian::action(mean, -20.0, eps));
}

TEST(TanhGaussianTest, LogProbGradientMatchesCentralDifferencesInDouble) {
  const double h = 1e-6;
  struct Point {
    double mean, raw_log_std, eps;
  };
  for (const Point p : {Point{0.3, -0.7, 1.1}, Point{-1.2, 0.4, -0.6}, Point{2.5, -2.0, 2.2}, Point{0.0, 1.5, -1.9},
                        Point{0.7, 3.0, 0.5} /* log-std above the clamp: no gradient */}) {
    const auto g = tanh_gaussian::log_prob_grad(p.mean, p.raw_log_std, p.eps);
    const double d_mean = (tanh_gaussian::log_prob(p.mean + h, p.raw_log_std, p.eps) -
                           tanh_gaussian::log_prob(p.mean - h, p.raw_log_std, p.eps)) / (2 * h);
    const double d_log_std = (tanh_gaussian::log_prob(p.mean, p.raw_log_std + h, p.eps) -
                              tanh_gaussian::log_prob(p.mean, p.raw_log_std - h, p.eps)) / (2 * h);
    EXPECT_NEAR(g.d_mean, d_mean, 1e-7) << "mean " << p.mean << " log-std " << p.raw_log_std;
    EXPECT_NEAR(g.d_raw_log_std, d_log_std, 1e-7) << "mean " << p.mean << " log-std " << p.raw_log_std;
  }
  EXPECT_EQ(tanh_gaussian::log_prob_grad(0.7, 3.0, 0.5).d_raw_log_std, 0.0);
}

// --- the update rule -------------------------------------------------------------------

TEST(SacTest, PolicyOutputsMeanAndLogStdPerActionDimension) {
  Sac sac(small_options());
  EXPECT_EQ(sac.policy().output_size(), 4);
  EXPECT_EQ(testing::mlp(sac.policy()).output_activation(), nn::Activation::kIdentity);
  EXPECT_EQ(sac.target_entropy(), -2.0);  // "auto": -|A|
  EXPECT_NEAR(sac.temperature(), 0.5, 1e-7);
  RunConfig c;
  c.run.algo = Algo::kSac;
  EXPECT_EQ(policy_head(c), PolicyHead::kTanhGaussian);
  EXPECT_NE(dynamic_cast<Sac*>(make_algorithm(c, env_spec("Pendulum-v1")).get()), nullptr);
}

TEST(SacTest, RefusesANonPositiveTemperature) {
  auto o = small_options();
  o.init_temperature = 0;
  EXPECT_THROW(Sac{o}, std::invalid_argument);
}

// The reference: column by column through the public networks, with the noise the target
// drew, and log pi written from the density (not the stable form).
TEST(SacTest, TargetIsRewardPlusDiscountTimesSoftMinOfTwinTargetCritics) {
  const auto o = small_options();
  Sac sac(o);
  auto b = batch_for(o, 1);
  b.discounts[3] = 0.0f;  // one terminal transition
  Eigen::RowVectorXf y(o.batch_size);
  sac.compute_target(b, y);
  const double alpha = sac.temperature();
  int twins_differ = 0;
  for (int j = 0; j < o.batch_size; ++j) {
    const Eigen::VectorXf out = sac.actor().forward(b.next_obs.col(j), nn::Mode::kEval);
    Eigen::VectorXf a(o.action_dim);
    double log_pi = 0;
    for (int i = 0; i < o.action_dim; ++i) {
      const double sigma = std::exp(std::clamp(double(out(o.action_dim + i)), -20.0, 2.0));
      const double u = out(i) + sigma * sac.noise()(i, j);
      a(i) = float(std::tanh(u));
      log_pi += -0.5 * std::pow((u - out(i)) / sigma, 2) - std::log(sigma) - 0.5 * std::log(2 * M_PI) -
                std::log(1 - std::tanh(u) * std::tanh(u));
    }
    Eigen::MatrixXf in(o.obs_dim + o.action_dim, 1);
    in << b.next_obs.col(j), a;
    const float q1 = testing::q_of(sac.critic_target(0), in)(0, 0);
    const float q2 = testing::q_of(sac.critic_target(1), in)(0, 0);
    twins_differ += q1 != q2;
    const double expected = b.rewards[j] + b.discounts[j] * (std::min(q1, q2) - alpha * log_pi);
    EXPECT_NEAR(y[j], expected, 1e-4) << "column " << j;
  }
  EXPECT_EQ(y[3], b.rewards[3]);  // no bootstrap past a terminal state
  EXPECT_GT(twins_differ, 0);
}

TEST(SacTest, TargetActionsAreFreshSamplesOfTheCurrentPolicy) {
  const auto o = small_options();
  Sac sac(o);
  const auto b = batch_for(o, 2);
  Eigen::RowVectorXf y1(o.batch_size), y2(o.batch_size);
  sac.compute_target(b, y1);
  const Eigen::MatrixXf first_noise = sac.noise();
  sac.compute_target(b, y2);
  EXPECT_NE(first_noise, sac.noise());
  EXPECT_NE(y1, y2);
}

// dL/dtheta of mean(alpha log pi - min Q) with fixed noise, against central differences of
// the loss when single actor parameters move (float networks: h and tolerances sized for it).
TEST(SacTest, ActorLossGradientMatchesFiniteDifferencesOfTheActorsParameters) {
  auto o = small_options();
  o.batch_size = 16;
  Sac sac(o);
  const auto b = batch_for(o, 3);
  Rng rng(5);
  Eigen::MatrixXf eps(o.action_dim, o.batch_size);
  for (Eigen::Index i = 0; i < eps.size(); ++i) eps.data()[i] = float(rng.normal());
  sac.actor_loss_and_gradient(b.obs, eps);
  const std::vector<float> grad(sac.actor().grads().begin(), sac.actor().grads().end());
  nn::Mlp& actor = testing::mlp(sac.actor());
  const int last = actor.num_layers() - 1;
  const auto index_of = [&](const float* p) { return size_t(p - actor.params().data()); };
  // A weight of each layer, the mean's and the log-std's output biases and weights.
  std::vector<size_t> probe = {3, index_of(actor.weight(1).data()) + 17, index_of(actor.bias(0).data()) + 2,
                               index_of(actor.bias(last).data()), index_of(actor.bias(last).data()) + 1,
                               index_of(actor.bias(last).data()) + 2, index_of(actor.bias(last).data()) + 3,
                               index_of(actor.weight(last).data()) + 5, index_of(actor.weight(last).data()) + 6};
  const float h = 2e-3f;
  for (const size_t k : probe) {
    const float saved = actor.params()[k];
    actor.params()[k] = saved + h;
    const double up = sac.actor_loss_and_gradient(b.obs, eps);
    actor.params()[k] = saved - h;
    const double down = sac.actor_loss_and_gradient(b.obs, eps);
    actor.params()[k] = saved;
    const double fd = (up - down) / (2.0 * double(h));
    EXPECT_NEAR(grad[k], fd, 2e-4 + 2e-2 * std::abs(fd)) << "parameter " << k;
  }
  // The probes see a gradient at all: the log-std biases carry alpha d log pi/dl.
  EXPECT_GT(std::abs(grad[index_of(actor.bias(last).data()) + 2]), 1e-3);
}

TEST(SacTest, TemperatureGradientMatchesFiniteDifferencesOfItsLoss) {
  const double h = 1e-6;
  for (const double log_alpha : {-2.0, 0.0, 0.7}) {
    for (const double mean_log_prob : {-3.0, 0.5, 2.0}) {
      const double fd = (Sac::temperature_loss(log_alpha + h, mean_log_prob, -2.0) -
                         Sac::temperature_loss(log_alpha - h, mean_log_prob, -2.0)) / (2 * h);
      EXPECT_NEAR(Sac::temperature_gradient(mean_log_prob, -2.0), fd, 1e-8);
    }
  }
}

// Adam's first step moves log alpha by the learning rate against the gradient's sign:
// up while the policy's entropy (-mean log pi) is below the target, down while above.
TEST(SacTest, TemperatureRisesWhenEntropyIsBelowTargetAndFallsWhenAbove) {
  auto o = small_options();
  o.temperature_lr = 0.01;
  const auto b = batch_for(o, 4);
  o.target_entropy = 50.0;  // far above any entropy a 2-d tanh Gaussian has
  Sac wants_more(o);
  wants_more.update(b);
  EXPECT_NEAR(std::log(wants_more.temperature()), std::log(0.5) + 0.01, 1e-5);
  o.target_entropy = -50.0;
  Sac wants_less(o);
  wants_less.update(b);
  EXPECT_NEAR(std::log(wants_less.temperature()), std::log(0.5) - 0.01, 1e-5);
  o.learn_temperature = false;
  Sac fixed(o);
  fixed.update(b);
  EXPECT_EQ(fixed.temperature(), Sac(o).temperature());
  EXPECT_EQ(fixed.temperature_optimizer().step_count(), 0);
}

TEST(SacTest, ActorTemperatureAndTargetsUpdateOnlyEveryPolicyDelaySteps) {
  auto o = small_options();
  o.policy_delay = 2;
  Sac sac(o);
  const auto b = batch_for(o, 5);
  const std::vector<float> actor0(sac.actor().params().begin(), sac.actor().params().end());
  const std::vector<float> target0(sac.critic_target(0).params().begin(), sac.critic_target(0).params().end());
  const double alpha0 = sac.temperature();
  EXPECT_FALSE(sac.update(b).actor_updated);
  EXPECT_TRUE(std::ranges::equal(sac.actor().params(), actor0));
  EXPECT_TRUE(std::ranges::equal(sac.critic_target(0).params(), target0));
  EXPECT_EQ(sac.temperature(), alpha0);
  EXPECT_TRUE(sac.update(b).actor_updated);
  EXPECT_FALSE(std::ranges::equal(sac.actor().params(), actor0));
  EXPECT_FALSE(std::ranges::equal(sac.critic_target(0).params(), target0));
  EXPECT_NE(sac.temperature(), alpha0);
}

TEST(SacTest, TdErrorsAreTheLargerTwinErrorAgainstTheTargetBeforeTheStep) {
  const auto o = small_options();
  Sac reference(o), sac(o);  // same seed: the same target noise
  const auto b = batch_for(o, 6);
  Eigen::RowVectorXf y(o.batch_size);
  reference.compute_target(b, y);
  Eigen::MatrixXf in(o.obs_dim + o.action_dim, o.batch_size);
  in << b.obs, b.actions;
  const Eigen::RowVectorXf q1 = testing::q_of(reference.critic(0), in), q2 = testing::q_of(reference.critic(1), in);
  sac.update(b);
  for (int j = 0; j < o.batch_size; ++j) {
    EXPECT_NEAR(sac.td_errors()[j], std::max(std::abs(q1[j] - y[j]), std::abs(q2[j] - y[j])), 1e-5f);
  }
}

TEST(SacTest, ZeroImportanceWeightsLeaveTheCriticsWhereTheyWere) {
  const auto o = small_options();
  Sac sac(o);
  auto b = batch_for(o, 7);
  b.weights.setZero();
  const std::vector<float> critic0(sac.critic(0).params().begin(), sac.critic(0).params().end());
  sac.update(b);
  EXPECT_TRUE(std::ranges::equal(sac.critic(0).params(), critic0));
  b.weights.setOnes();
  sac.update(b);
  EXPECT_FALSE(std::ranges::equal(sac.critic(0).params(), critic0));
}

std::vector<float> all_params(Sac& a) {
  std::vector<float> out;
  auto add = [&](nn::Trainable& net) { out.insert(out.end(), net.params().begin(), net.params().end()); };
  add(a.actor());
  for (int i = 0; i < 2; ++i) {
    add(a.critic(i));
    add(a.critic_target(i));
  }
  out.push_back(float(a.temperature()));
  return out;
}

TEST(SacTest, ACheckpointedRunContinuesBitForBit) {
  auto o = small_options();
  o.obs_dim = 3;  // Pendulum-v1's, so that load_policy can rebuild the policy
  o.action_dim = 1;
  const fs::path dir = fs::temp_directory_path() / ("polyak-sac-ckpt-" + std::to_string(getpid()));
  fs::remove_all(dir);
  Sac original(o);
  for (int i = 0; i < 5; ++i) original.update(batch_for(o, 100 + i));
  save_checkpoint(dir.string(), original, {"Pendulum-v1", "sac", 5, 1});
  auto other = o;
  other.seed = 99;  // every piece of state must come from the checkpoint
  Sac resumed(other);
  load_checkpoint(dir.string(), resumed);
  EXPECT_EQ(resumed.updates(), 5u);
  EXPECT_EQ(all_params(resumed), all_params(original));
  for (int i = 0; i < 5; ++i) {
    const auto b = batch_for(o, 200 + i);
    original.update(b);
    resumed.update(b);
    EXPECT_EQ(resumed.td_errors(), original.td_errors()) << "update " << i;
  }
  EXPECT_EQ(all_params(resumed), all_params(original));
  EXPECT_EQ(resumed.temperature_optimizer().step_count(), 10);
  // The checkpoint's policy is SAC's, evaluated by its mean: tanh(mean) in the action box.
  const auto policy = load_policy(dir.string());
  EXPECT_EQ(policy->head(), PolicyHead::kTanhGaussian);
  fs::remove_all(dir);
}

// A one-step task (discount 0): reward -(a - a*(s))^2 with a*(s) = 0.5 s. The mean action
// tanh(mean) must come to a*(s) while the temperature keeps the policy's entropy near -|A|.
TEST(SacTest, SacLearnsAOneStepContinuousBandit) {
  SacOptions o;
  o.obs_dim = 1;
  o.action_dim = 1;
  o.hidden = {32, 32};
  o.batch_size = 64;
  o.actor_lr = 3e-3;
  o.critic_lr = 3e-3;
  o.temperature_lr = 3e-3;
  o.seed = 3;
  Sac sac(o);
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
    sac.update(b);
  }
  for (float s : {-0.8f, -0.3f, 0.0f, 0.4f, 0.9f}) {
    Eigen::MatrixXf in(1, 1);
    in(0, 0) = s;
    EXPECT_NEAR(std::tanh(sac.actor().forward(in, nn::Mode::kEval)(0, 0)), 0.5f * s, 0.1f) << "s = " << s;
  }
  EXPECT_LT(sac.temperature(), 0.5);  // from 1: a sharp policy needs little entropy bonus
}

}  // namespace
}  // namespace polyak::learner
