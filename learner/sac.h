// SAC (Haarnoja, Zhou, Abbeel, Levine 2018, "Soft Actor-Critic: Off-Policy Maximum Entropy
// Deep Reinforcement Learning with a Stochastic Actor") with the learned temperature of
// Haarnoja et al. 2018b, "Soft Actor-Critic Algorithms and Applications" (section 5,
// algorithm 1): the version without a state-value network, as Stable-Baselines3 and OpenAI
// Spinning Up implement it.
//
//   policy   a tanh-squashed Gaussian (common/policy_head.h, tanh_gaussian): the network
//            outputs mean and log-std of u, a = tanh(u); the actors sample it, evaluation
//            takes tanh(mean);
//   critics  twin Q networks with Polyak-averaged targets (no target actor);
//   target   y = r + discount (min_i Q'_i(s', a') - alpha log pi(a'|s')), a' ~ pi(.|s');
//   actor    minimises mean(alpha log pi(a|s) - min_i Q_i(s, a)), a = tanh(mean + std eps);
//   alpha    log alpha minimises -log alpha (log pi(a|s) + target_entropy).
//
// Every policy_delay updates the actor, the temperature and the targets step (the papers: 1).
// All networks work in normalised action units [-1, 1]. update() allocates nothing: every
// intermediate lives in buffers sized at construction.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "common/nn/adam.h"
#include "common/nn/critic_model.h"
#include "common/nn/model.h"
#include "common/rng.h"
#include "learner/algorithm.h"
#include "replay/transition.h"

namespace polyak::learner {

// Defaults are Stable-Baselines3's SAC (learning rates 3e-4, tau 0.005, batch 256,
// ent_coef "auto" starting at 1, target entropy -|A|, 256-256 networks).
struct SacOptions {
  int obs_dim = 0;
  int action_dim = 0;
  std::vector<int> hidden = {256, 256};
  NetworkLayers layers;  // image observations, networks of layers (learner/algorithm.h)
  int batch_size = 256;
  double tau = 0.005;                        // Polyak averaging rate of the target critics
  double actor_lr = 3e-4;
  double critic_lr = 3e-4;
  double temperature_lr = 3e-4;              // Adam on log alpha
  int policy_delay = 1;                      // critic updates per actor, temperature and target update
  double init_temperature = 1.0;             // alpha at the start, > 0
  bool learn_temperature = true;             // false: alpha stays init_temperature
  std::optional<double> target_entropy;      // nullopt: -action_dim (Haarnoja et al. 2018b)
  // nullopt: PyTorch's default initialisation of every layer; a value b: Lillicrap et al.'s,
  // the final layer U(-b, b) (learner.init, learner.init_final_scale).
  std::optional<double> final_layer_bound;
  uint64_t seed = 0;
};

// The options of a run (learner.* keys, learner.sac_*) for an environment of these
// dimensions.
SacOptions sac_options(const RunConfig& config, int obs_dim, int action_dim, nn::ImageShape observation = {});

class Sac final : public Algorithm {
 public:
  // Throws std::invalid_argument on dimensions < 1, a temperature <= 0 or policy_delay < 1.
  explicit Sac(const SacOptions& options);
  Sac(const Sac&) = delete;
  Sac& operator=(const Sac&) = delete;

  // One update on a batch: critics always; actor, temperature and targets every
  // policy_delay updates. The critic loss weighs each transition by batch.weights.
  UpdateStats update(const replay::Batch& batch) override;
  // Per transition of the last update's batch: max over critics of |Q_i(s, a) - y|, the TD
  // error before the step (prioritized replay's new priorities).
  const Eigen::MatrixXf& observation_grad() const override;
  const Eigen::RowVectorXf& td_errors() const override { return td_abs_; }
  uint64_t updates() const override { return updates_; }
  // Observation -> [mean; raw log-std] (2 |A| values, common/policy_head.h kTanhGaussian).
  const nn::Model& policy() const override { return *actor_; }
  // Networks, target critics, optimisers (the temperature's too), log alpha, the random
  // stream and the update count.
  void save(StateWriter& out) const override;
  void restore(const StateReader& in) override;

  // The soft Bellman target y = r + discount (min_i Q'_i(s', a') - alpha log pi(a'|s')), with
  // a' sampled from the current policy (its standard normals are noise() afterwards);
  // discount already holds gamma^n or 0. Written into `y` (1 x B). Public for tests.
  void compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::RowVectorXf> y);
  // The actor loss mean_j(alpha log pi(a_j|s_j) - min_i Q_i(s_j, a_j)) at a_j = tanh(mean +
  // std eps_j) with the given standard normals `eps` (action_dim x B), and its gradient with
  // respect to the actor's parameters in actor().grads(); no step. Also writes the log
  // probabilities (log_probs()). Public for tests; update() calls it with fresh noise.
  double actor_loss_and_gradient(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& eps);

  // The temperature loss -log_alpha * (mean_log_prob + target_entropy) and its derivative
  // with respect to log_alpha (Haarnoja et al. 2018b, eq. 18, with log alpha as the variable
  // as in their code and SB3's).
  static double temperature_loss(double log_alpha, double mean_log_prob, double target_entropy) {
    return -log_alpha * (mean_log_prob + target_entropy);
  }
  static double temperature_gradient(double mean_log_prob, double target_entropy) {
    return -(mean_log_prob + target_entropy);
  }

  double temperature() const;  // alpha = exp(log alpha)
  double target_entropy() const { return target_entropy_; }
  const SacOptions& options() const { return options_; }

  // The networks and optimisers, for tests.
  nn::Model& actor() { return *actor_; }
  nn::CriticModel& critic(int i) { return *critics_[i]; }
  nn::CriticModel& critic_target(int i) { return *critic_targets_[i]; }
  const nn::Adam& temperature_optimizer() const { return temperature_adam_; }
  // The standard normals and log probabilities of the last sampling (action_dim x B, 1 x B).
  const Eigen::MatrixXf& noise() const { return eps_; }
  const Eigen::RowVectorXf& log_probs() const { return log_prob_; }

 private:
  // Draws eps_ ~ N(0, 1).
  void draw_noise(Eigen::Index batch);
  // From the actor's output (2 |A| x B) and standard normals: actions_ = tanh(mean + std eps)
  // and log_prob_.
  void sample_actions(const nn::Model::ConstView& out, const Eigen::MatrixXf& eps);
  void update_critics(const replay::Batch& batch, UpdateStats& stats);
  // One Adam step of log alpha on the log probabilities of the first `batch` samples.
  void update_temperature(Eigen::Index batch);

  SacOptions options_;
  double target_entropy_;
  Rng rng_;
  std::unique_ptr<nn::Model> actor_;
  std::vector<std::unique_ptr<nn::CriticModel>> critics_, critic_targets_;
  nn::Adam actor_adam_;
  std::vector<std::unique_ptr<nn::Adam>> critic_adams_;
  std::vector<float> log_alpha_, log_alpha_grad_;  // 1 value each
  nn::Adam temperature_adam_;
  uint64_t updates_ = 0;
  // Workspace (batch-sized).
  Eigen::MatrixXf eps_, actions_;     // action x B
  Eigen::MatrixXf dq_da_;             // action x B: d(-min Q)/da of the actor loss
  Eigen::MatrixXf d_out_;             // 2 action x B: the actor loss's gradient at the actor's output
  Eigen::RowVectorXf log_prob_;       // 1 x B
  Eigen::RowVectorXf y_, q_min_;      // 1 x B
  Eigen::RowVectorXf td_abs_;         // 1 x B
  Eigen::MatrixXf obs_grad_;        // obs x B, when options.layers.encoded
  Eigen::MatrixXf dq_;                // 1 x B
  Eigen::MatrixXf q_pi_;              // 2 x B: Q_i(s, a) of the policy's actions
};

}  // namespace polyak::learner
