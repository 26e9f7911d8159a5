// TD3 (Fujimoto, van Hoof, Meger 2018, "Addressing Function Approximation Error in
// Actor-Critic Methods") and DDPG (Lillicrap et al. 2015, "Continuous control with deep
// reinforcement learning") as one update rule: DDPG is TD3 with one critic, no target
// policy smoothing and no delay (as Stable-Baselines3 also defines it).
//
// All networks work in normalised action units [-1, 1]; the actor ends in tanh.
// update() allocates nothing: every intermediate lives in buffers sized at construction.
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

struct Td3Options {
  int obs_dim = 0;
  int action_dim = 0;
  std::vector<int> hidden = {400, 300};
  NetworkLayers layers;  // image observations, networks of layers (learner/algorithm.h)
  int batch_size = 256;
  int num_critics = 2;            // TD3: 2 (clipped double Q); DDPG: 1
  double tau = 0.005;             // Polyak averaging rate
  double actor_lr = 1e-3;
  double critic_lr = 1e-3;
  int policy_delay = 2;           // critic updates per actor + target update (DDPG: 1)
  double target_noise = 0.2;      // smoothing noise std on the target action (DDPG: 0)
  double target_noise_clip = 0.5; // clip of that noise
  // nullopt: PyTorch's default initialisation of every layer; a value b: Lillicrap et al.'s,
  // the final layer U(-b, b) (learner.init, learner.init_final_scale).
  std::optional<double> final_layer_bound;
  uint64_t seed = 0;
  // The discount gamma^n is not an option: each transition carries its own (replay).
};

// TD3 options with the DDPG settings.
Td3Options ddpg_options(Td3Options base);

// The options of a run (learner.* keys; run.algo "ddpg" applies ddpg_options) for an
// environment of these dimensions.
Td3Options td3_options(const RunConfig& config, int obs_dim, int action_dim, nn::ImageShape observation = {});

class Td3 final : public Algorithm {
 public:
  explicit Td3(const Td3Options& options);
  Td3(const Td3&) = delete;
  Td3& operator=(const Td3&) = delete;

  // One update on a batch: critics always, actor and targets every policy_delay updates.
  // The critic loss weighs each transition by batch.weights (importance weights).
  UpdateStats update(const replay::Batch& batch) override;
  // Per transition of the last update's batch: max over critics of |Q_i(s, a) - y|, the
  // TD error before the step (prioritized replay's new priorities).
  const Eigen::MatrixXf& observation_grad() const override;
  const Eigen::RowVectorXf& td_errors() const override { return td_abs_; }
  uint64_t updates() const override { return updates_; }
  const nn::Model& policy() const override { return *actor_; }
  // Networks, targets, optimisers, the random stream and the update count, under the
  // names checkpoints have always used ("actor", "critic0", "adam_actor", ...).
  void save(StateWriter& out) const override;
  void restore(const StateReader& in) override;

  // The Bellman target y = r + discount * min_i Q'_i(s', clip(mu'(s') + eps, -1, 1)),
  // eps = clip(N(0, target_noise), -clip, clip); discount already holds gamma^n or 0.
  // Written into `y` (1 x B). Public for tests.
  void compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::RowVectorXf> y);

  // Target policy smoothing (TD3 §5.3): a <- clip(a + clip(N(0, sigma), -c, c), -1, 1),
  // elementwise, in place.
  static void smooth_target_actions(Eigen::Ref<Eigen::MatrixXf> actions, float sigma, float clip, Rng& rng);

  const Td3Options& options() const { return options_; }

  // The networks and optimisers, for tests and benchmarks.
  nn::Model& actor() { return *actor_; }
  nn::Model& actor_target() { return *actor_target_; }
  nn::CriticModel& critic(int i) { return *critics_[i]; }
  nn::CriticModel& critic_target(int i) { return *critic_targets_[i]; }
  const nn::Adam& actor_optimizer() const { return actor_adam_; }
  const nn::Adam& critic_optimizer(int i) const { return *critic_adams_[i]; }

 private:
  Td3Options options_;
  Rng rng_;
  std::unique_ptr<nn::Model> actor_, actor_target_;
  std::vector<std::unique_ptr<nn::CriticModel>> critics_, critic_targets_;
  nn::Adam actor_adam_;
  std::vector<std::unique_ptr<nn::Adam>> critic_adams_;
  uint64_t updates_ = 0;
  // Workspace (batch-sized).
  Eigen::MatrixXf next_action_;    // action x B
  Eigen::RowVectorXf y_, q_min_;   // 1 x B
  Eigen::RowVectorXf td_abs_;      // 1 x B
  Eigen::MatrixXf obs_grad_;        // obs x B, when options.layers.encoded
  Eigen::MatrixXf dq_;             // 1 x B
};

}  // namespace polyak::learner
