// D4PG's update rule: the projected target, the cross-entropy and actor gradients against
// finite differences (in double), importance weights, Polyak targets, that the critic
// learns a return distribution and the actor a bandit, checkpoints, and the config keys.
#include "learner/d4pg.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <vector>

#include "actor/envs/spec.h"
#include "common/config.h"
#include "common/rng.h"
#include "tests/support/models.h"
#include "learner/checkpoint.h"

namespace polyak::learner {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

D4pgOptions small_options() {
  D4pgOptions o;
  o.obs_dim = 3;
  o.action_dim = 2;
  o.hidden = {8, 8};
  o.batch_size = 6;
  o.atoms = 11;
  o.v_min = -3;
  o.v_max = 3;
  o.tau = 0.1;
  o.actor_lr = 1e-3;
  o.critic_lr = 1e-3;
  o.seed = 5;
  return o;
}

// Observations and actions in [-1, 1], rewards in [-1, 1], discount 0.9, weights in
// [0.2, 1]; seeded.
replay::Batch random_batch(const D4pgOptions& o, uint64_t seed) {
  replay::Batch b(o.obs_dim, o.action_dim, o.batch_size);
  Rng rng(seed);
  for (auto* m : {&b.obs, &b.next_obs, &b.actions}) {
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = float(rng.uniform(-1, 1));
  }
  for (Eigen::Index i = 0; i < b.rewards.size(); ++i) b.rewards[i] = float(rng.uniform(-1, 1));
  for (Eigen::Index i = 0; i < b.weights.size(); ++i) b.weights[i] = float(rng.uniform(0.2, 1));
  b.discounts.setConstant(0.9f);
  return b;
}

// Wider initial weights than DDPG's 3e-3 final layer, so that the distributions are far
// from uniform and every gradient is large enough to check.
void widen(D4pg& d, uint64_t seed) {
  Rng rng(seed);
  d.actor().init(rng, std::nullopt);
  d.critic().init(rng, std::nullopt);
  d.critic_target().init(rng, std::nullopt);
}

// A double copy of a network, for losses exact enough to difference.
nn::BasicMlp<double> in_double(const nn::Model& model) {
  const nn::Mlp& net = testing::mlp(model);
  nn::BasicMlp<double> copy(net.layer_sizes(), net.hidden_activation(), net.output_activation(), net.max_batch());
  std::copy(net.params().begin(), net.params().end(), copy.params().begin());
  return copy;
}
using testing::in_double;

Eigen::MatrixXd log_softmax(const Eigen::MatrixXd& logits) {
  Eigen::MatrixXd out(logits.rows(), logits.cols());
  for (Eigen::Index i = 0; i < logits.cols(); ++i) {
    const double top = logits.col(i).maxCoeff();
    out.col(i) = logits.col(i).array() - top - std::log((logits.col(i).array() - top).exp().sum());
  }
  return out;
}

Eigen::MatrixXd critic_input(const Eigen::MatrixXd& obs, const Eigen::MatrixXd& actions) {
  Eigen::MatrixXd in(obs.rows() + actions.rows(), obs.cols());
  in << obs, actions;
  return in;
}

// mean_i w_i (-sum_k m_ki log p_ki), p the critic's softmax at (s, a).
double critic_loss(nn::BasicMlp<double>& critic, const replay::Batch& b, const Eigen::MatrixXd& target) {
  const Eigen::MatrixXd logp = log_softmax(critic.forward(critic_input(b.obs.cast<double>(), b.actions.cast<double>())));
  double loss = 0;
  for (Eigen::Index i = 0; i < logp.cols(); ++i) loss -= double(b.weights[i]) * target.col(i).dot(logp.col(i));
  return loss / double(logp.cols());
}

// -mean_i sum_k p_k z_k at (s, mu(s)).
double actor_loss(nn::BasicMlp<double>& actor, nn::BasicMlp<double>& critic, const replay::Batch& b, const Eigen::VectorXd& z) {
  const Eigen::MatrixXd obs = b.obs.cast<double>();
  const Eigen::MatrixXd actions = actor.forward(obs);
  const Eigen::MatrixXd p = log_softmax(critic.forward(critic_input(obs, actions))).array().exp();
  return -(z.transpose() * p).mean();
}

// Central differences of `loss` in every parameter of `net` (h = 1e-6 in double), against
// the float gradient `grads` that D4pg computed.
template <class Loss>
void expect_gradient_matches(nn::BasicMlp<double>& net, std::span<const float> grads, Loss loss) {
  ASSERT_EQ(size_t(net.num_params()), grads.size());
  std::vector<double> fd(grads.size());
  const double h = 1e-6;
  for (size_t k = 0; k < fd.size(); ++k) {
    const double saved = net.params()[k];
    net.params()[k] = saved + h;
    const double up = loss();
    net.params()[k] = saved - h;
    const double down = loss();
    net.params()[k] = saved;
    fd[k] = (up - down) / (2 * h);
  }
  double largest = 0;
  for (const double g : fd) largest = std::max(largest, std::abs(g));
  ASSERT_GT(largest, 1e-2);  // a gradient worth checking
  int checked = 0;
  for (size_t k = 0; k < fd.size(); ++k) {
    EXPECT_NEAR(grads[k], fd[k], 1e-4 * largest + 1e-3 * std::abs(fd[k])) << "parameter " << k;
    checked += std::abs(fd[k]) > 1e-3 * largest;
  }
  EXPECT_GT(checked, int(fd.size()) / 4);  // most parameters matter, not a few
}

TEST(D4pgTest, TargetIsTheTargetCriticsDistributionAtTheTargetActionProjected) {
  const auto o = small_options();
  D4pg d(o);
  widen(d, 1);
  const auto b = random_batch(o, 2);
  Eigen::MatrixXf target(o.atoms, o.batch_size);
  d.compute_target(b, target);
  // The same by hand: a' = mu'(s'), p = softmax(Z'(s', a')) in double, then the projection.
  auto actor_target = in_double(d.actor_target());
  auto critic_target = in_double(d.critic_target());
  const Eigen::MatrixXd next_obs = b.next_obs.cast<double>();
  const Eigen::MatrixXd next_action = actor_target.forward(next_obs);
  const Eigen::MatrixXf p = log_softmax(critic_target.forward(critic_input(next_obs, next_action))).array().exp().cast<float>();
  Eigen::MatrixXf want(o.atoms, o.batch_size);
  project_onto_support(d.support(), b.rewards, b.discounts, p, want);
  EXPECT_LT((target - want).cwiseAbs().maxCoeff(), 1e-5f);
  EXPECT_GT((p - want).cwiseAbs().maxCoeff(), 1e-2f);  // the shift by r + 0.9 z did move mass
}

TEST(D4pgTest, ATerminalTransitionsTargetIsTheRewardAlone) {
  const auto o = small_options();  // atoms -3, -2.4, ..., 3 (delta 0.6)
  D4pg d(o);
  widen(d, 3);
  auto b = random_batch(o, 4);
  b.discounts.setZero();
  b.rewards << 0.0f, 0.3f, -2.4f, 5.0f, -9.0f, 2.85f;
  Eigen::MatrixXf target(o.atoms, o.batch_size);
  d.compute_target(b, target);
  Eigen::MatrixXf want = Eigen::MatrixXf::Zero(o.atoms, o.batch_size);
  want(5, 0) = 1;                     // 0 is atom 5
  want(5, 1) = 0.5f, want(6, 1) = 0.5f;  // 0.3 halfway between 0 and 0.6
  want(1, 2) = 1;                     // -2.4 is atom 1
  want(10, 3) = 1;                    // beyond 3: clipped to it
  want(0, 4) = 1;                     // below -3: clipped to it
  want(9, 5) = 0.25f, want(10, 5) = 0.75f;  // 2.85 = 2.4 + 0.75 * 0.6
  EXPECT_LT((target - want).cwiseAbs().maxCoeff(), 1e-5f) << target;
}

TEST(D4pgTest, CriticGradientIsTheWeightedCrossEntropysByFiniteDifferences) {
  const auto o = small_options();
  D4pg d(o);
  widen(d, 5);
  const auto b = random_batch(o, 6);
  Eigen::MatrixXf target_f(o.atoms, o.batch_size);
  d.compute_target(b, target_f);
  const Eigen::MatrixXd target = target_f.cast<double>();
  auto critic = in_double(d.critic());  // the parameters the update differentiates at
  const UpdateStats stats = d.update(b);
  EXPECT_NEAR(stats.critic_loss, critic_loss(critic, b, target), 1e-5);
  expect_gradient_matches(critic, d.critic().grads(), [&] { return critic_loss(critic, b, target); });
}

TEST(D4pgTest, ActorGradientFlowsThroughTheSoftmaxIntoTheActionByFiniteDifferences) {
  const auto o = small_options();
  D4pg d(o);
  widen(d, 7);
  const auto b = random_batch(o, 8);
  auto actor = in_double(d.actor());
  const UpdateStats stats = d.update(b);
  // The actor step follows the critic step: its gradient is taken through the new critic.
  auto critic = in_double(d.critic());
  Eigen::VectorXd z = d.support().atoms_values().cast<double>();
  EXPECT_TRUE(stats.actor_updated);
  EXPECT_NEAR(stats.actor_loss, actor_loss(actor, critic, b, z), 1e-5);
  expect_gradient_matches(actor, d.actor().grads(), [&] { return actor_loss(actor, critic, b, z); });
}

TEST(D4pgTest, TdErrorsAreEachTransitionsCrossEntropyBeforeTheStep) {
  const auto o = small_options();
  D4pg d(o);
  widen(d, 9);
  const auto b = random_batch(o, 10);
  Eigen::MatrixXf target(o.atoms, o.batch_size);
  d.compute_target(b, target);
  auto critic = in_double(d.critic());
  const Eigen::MatrixXd logp = log_softmax(critic.forward(critic_input(b.obs.cast<double>(), b.actions.cast<double>())));
  const Eigen::VectorXd z = d.support().atoms_values().cast<double>();
  const UpdateStats stats = d.update(b);
  double q_mean = 0;
  for (int i = 0; i < o.batch_size; ++i) {
    EXPECT_NEAR(d.td_errors()[i], -target.col(i).cast<double>().dot(logp.col(i)), 1e-5) << "column " << i;
    q_mean += z.dot(logp.col(i).array().exp().matrix()) / o.batch_size;
  }
  EXPECT_NEAR(stats.q_mean, q_mean, 1e-5);
}

TEST(D4pgTest, ImportanceWeightsScaleEachTransitionsShareOfTheCriticGradient) {
  // Weight B on column 0 and 0 elsewhere gives the gradient of B copies of column 0.
  const auto o = small_options();
  auto weighted = random_batch(o, 12);
  weighted.weights.setZero();
  weighted.weights[0] = float(o.batch_size);
  auto copies = weighted;
  for (int j = 1; j < o.batch_size; ++j) {
    copies.obs.col(j) = copies.obs.col(0);
    copies.next_obs.col(j) = copies.next_obs.col(0);
    copies.actions.col(j) = copies.actions.col(0);
    copies.rewards[j] = copies.rewards[0];
  }
  copies.weights.setOnes();
  D4pg a(o), c(o);  // same seed: same networks
  widen(a, 13);
  widen(c, 13);
  a.update(weighted);
  c.update(copies);
  const auto ga = a.critic().grads(), gc = c.critic().grads();
  double largest = 0;
  for (const float g : gc) largest = std::max(largest, double(std::abs(g)));
  ASSERT_GT(largest, 0);
  for (size_t i = 0; i < ga.size(); ++i) ASSERT_NEAR(ga[i], gc[i], 1e-5 * largest) << "parameter " << i;
}

TEST(D4pgTest, BothTargetsFollowByPolyakAveragingAfterEveryUpdate) {
  const auto o = small_options();  // tau 0.1
  D4pg d(o);
  const std::vector<float> actor0(d.actor_target().params().begin(), d.actor_target().params().end());
  const std::vector<float> critic0(d.critic_target().params().begin(), d.critic_target().params().end());
  d.update(random_batch(o, 14));
  const auto actor = d.actor().params(), actor_target = d.actor_target().params();
  const auto critic = d.critic().params(), critic_target = d.critic_target().params();
  for (size_t i = 0; i < actor0.size(); ++i) ASSERT_NEAR(actor_target[i], 0.1f * actor[i] + 0.9f * actor0[i], 1e-6f) << i;
  for (size_t i = 0; i < critic0.size(); ++i) ASSERT_NEAR(critic_target[i], 0.1f * critic[i] + 0.9f * critic0[i], 1e-6f) << i;
  EXPECT_NE(std::vector<float>(critic_target.begin(), critic_target.end()), critic0);
  EXPECT_EQ(d.updates(), 1u);
}

// One-step returns (discount 0) from a state-dependent reward distribution: at s = +0.5 the
// reward is -1 or +1 with equal chance, at s = -0.5 always 0.5. The critic must learn the
// two distributions, not only their means (0 and 0.5), whatever the action.
TEST(D4pgTest, TheCriticLearnsAFixedReturnDistribution) {
  D4pgOptions o;
  o.obs_dim = 1;
  o.action_dim = 1;
  o.hidden = {32, 32};
  o.batch_size = 64;
  o.atoms = 9;  // -2, -1.5, ..., 2: -1 is atom 2, 0.5 atom 5, 1 atom 6
  o.v_min = -2;
  o.v_max = 2;
  o.critic_lr = 3e-3;
  D4pg d(o);
  Rng rng(21);
  replay::Batch b(1, 1, o.batch_size);
  b.discounts.setZero();
  for (int step = 0; step < 1500; ++step) {
    for (int j = 0; j < o.batch_size; ++j) {
      const bool risky = j % 2 == 0;
      b.obs(0, j) = b.next_obs(0, j) = risky ? 0.5f : -0.5f;
      b.actions(0, j) = float(rng.uniform(-1, 1));
      b.rewards[j] = risky ? (rng.uniform() < 0.5 ? -1.0f : 1.0f) : 0.5f;
    }
    d.update(b);
  }
  Eigen::MatrixXf obs(1, o.batch_size), actions(1, o.batch_size);
  for (int j = 0; j < o.batch_size; ++j) {
    obs(0, j) = j % 2 == 0 ? 0.5f : -0.5f;
    actions(0, j) = float(j) / float(o.batch_size) * 2 - 1;
  }
  const Eigen::MatrixXf p = d.critic_distribution(obs, actions);
  for (int j = 0; j < o.batch_size; ++j) {
    SCOPED_TRACE("column " + std::to_string(j));
    if (j % 2 == 0) {
      EXPECT_NEAR(p(2, j), 0.5f, 0.08f);
      EXPECT_NEAR(p(6, j), 0.5f, 0.08f);
    } else {
      EXPECT_NEAR(p(5, j), 1.0f, 0.05f);
    }
  }
}

// A one-step task (discount 0): reward -(a - a*(s))^2 with a*(s) = 0.5 s. The actor must
// climb the critic's expected value to a*(s).
TEST(D4pgTest, LearnsAOneStepContinuousBandit) {
  D4pgOptions o;
  o.obs_dim = 1;
  o.action_dim = 1;
  o.hidden = {32, 32};
  o.batch_size = 64;
  o.atoms = 51;
  o.v_min = -3;
  o.v_max = 1;
  o.actor_lr = 3e-3;
  o.critic_lr = 3e-3;
  o.seed = 7;
  D4pg d(o);
  Rng rng(99);
  replay::Batch b(1, 1, o.batch_size);
  b.discounts.setZero();
  for (int step = 0; step < 3000; ++step) {
    for (int j = 0; j < o.batch_size; ++j) {
      const float s = float(rng.uniform(-1, 1)), a = float(rng.uniform(-1, 1));
      b.obs(0, j) = b.next_obs(0, j) = s;
      b.actions(0, j) = a;
      b.rewards[j] = -(a - 0.5f * s) * (a - 0.5f * s);
    }
    d.update(b);
  }
  for (float s : {-0.8f, -0.3f, 0.0f, 0.4f, 0.9f}) {
    Eigen::MatrixXf in(1, 1);
    in(0, 0) = s;
    EXPECT_NEAR(d.actor().forward(in, nn::Mode::kEval)(0, 0), 0.5f * s, 0.1f) << "s = " << s;
  }
}

std::vector<float> all_params(D4pg& d) {
  std::vector<float> out;
  for (nn::Trainable* net : std::initializer_list<nn::Trainable*>{&d.actor(), &d.actor_target(), &d.critic(), &d.critic_target()}) {
    out.insert(out.end(), net->params().begin(), net->params().end());
  }
  return out;
}

TEST(D4pgTest, ACheckpointedRunContinuesBitForBit) {
  auto o = small_options();
  o.obs_dim = 3;  // Pendulum-v1's, as a checkpoint names its environment
  o.action_dim = 1;
  const auto dir = std::filesystem::temp_directory_path() / ("polyak-d4pg-ckpt-" + std::to_string(getpid()));
  std::filesystem::remove_all(dir);
  D4pg a(o);
  for (int i = 0; i < 5; ++i) a.update(random_batch(o, uint64_t(i)));
  save_checkpoint(dir.string(), a, {"Pendulum-v1", "d4pg", 100, 5});
  auto other = o;
  other.seed = 99;  // other initial weights and random stream
  D4pg b(other);
  ASSERT_NE(all_params(a), all_params(b));
  load_checkpoint(dir.string(), b);
  EXPECT_EQ(b.updates(), 5u);
  EXPECT_EQ(all_params(b), all_params(a));
  EXPECT_EQ(b.actor_optimizer().step_count(), a.actor_optimizer().step_count());
  for (int i = 5; i < 9; ++i) {
    const auto batch = random_batch(o, uint64_t(i));
    const auto sa = a.update(batch), sb = b.update(batch);
    EXPECT_EQ(sa.critic_loss, sb.critic_loss) << "update " << i;
    EXPECT_EQ(sa.actor_loss, sb.actor_loss) << "update " << i;
    EXPECT_EQ(a.td_errors(), b.td_errors()) << "update " << i;
  }
  EXPECT_EQ(all_params(b), all_params(a));
  // Adam's moments came back too: a fresh optimiser would have stepped differently.
  const auto ma = a.critic_optimizer().second_moment(), mb = b.critic_optimizer().second_moment();
  EXPECT_TRUE(std::equal(ma.begin(), ma.end(), mb.begin()));
  std::filesystem::remove_all(dir);
}

TEST(D4pgTest, RefusesASupportWithoutRoom) {
  auto o = small_options();
  o.atoms = 1;
  EXPECT_THROW(D4pg{o}, std::invalid_argument);
  o = small_options();
  o.v_min = o.v_max;
  EXPECT_THROW(D4pg{o}, std::invalid_argument);
}

TEST(D4pgConfigTest, RunAlgoD4pgMakesAD4pgWithTheConfiguredSupport) {
  const RunConfig c = parse_config(
      "[run]\nalgo = \"d4pg\"\n[learner]\nd4pg_atoms = 21\nd4pg_v_min = -820\nd4pg_v_max = 0\nhidden = [16]\nbatch_size = 32\n"
      "[replay]\nmin_size = 100\n",
      "d4pg.toml");
  const auto algorithm = make_algorithm(c, env_spec("Pendulum-v1"));
  auto* d = dynamic_cast<D4pg*>(algorithm.get());
  ASSERT_NE(d, nullptr);
  EXPECT_EQ(d->support().atoms(), 21);
  EXPECT_EQ(d->support().v_min(), -820.0f);
  EXPECT_EQ(d->support().v_max(), 0.0f);
  EXPECT_EQ(d->critic().output_size(), 21);
  EXPECT_EQ(testing::mlp(d->policy()).layer_sizes(), (std::vector<int>{3, 16, 1}));  // what actors act with
  EXPECT_EQ(RunConfig{}.learner.d4pg_atoms, 51);  // Bellemare et al. 2017's and D4PG's
}

std::string error_of(const std::string& text) {
  try {
    parse_config(text, "test.toml");
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

TEST(D4pgConfigTest, ErrorsNameTheKeyAndWhatIsAllowed) {
  EXPECT_THAT(error_of("[learner]\nd4pg_atoms = 1\n"), AllOf(HasSubstr("learner.d4pg_atoms"), HasSubstr("an integer in [2, 1001]")));
  EXPECT_THAT(error_of("[learner]\nd4pg_v_min = -1e9\n"), AllOf(HasSubstr("learner.d4pg_v_min"), HasSubstr("in [-1e+06, 1e+06]")));
  EXPECT_THAT(error_of("[learner]\nd4pg_v_min = 5\nd4pg_v_max = 5\n"),
              AllOf(HasSubstr("learner.d4pg_v_min (5.0) must be below learner.d4pg_v_max (5.0)")));
  EXPECT_THAT(error_of("[learner]\nd4pg_v_max = -200\n"), HasSubstr("learner.d4pg_v_min (-150.0) must be below learner.d4pg_v_max (-200.0)"));
  EXPECT_EQ(error_of("[run]\nalgo = \"d4pg\"\n[learner]\nd4pg_v_min = -820\nd4pg_v_max = 0\n"), "");
}

}  // namespace
}  // namespace polyak::learner
