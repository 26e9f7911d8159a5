// D4PG (Barth-Maron et al. 2018, "Distributed Distributional Deterministic Policy
// Gradients"): DDPG's deterministic tanh actor with a distributional critic. The critic
// gives, for (s, a), a categorical distribution over returns on a fixed support of atoms in
// [v_min, v_max] (learner/categorical.h, after Bellemare et al. 2017), and learns it by
// cross-entropy against the target critic's distribution at (s', mu'(s')), shifted by the
// n-step reward and discount and projected back onto the support. The actor climbs the
// critic's expected value. The distributed part (many actors, prioritized n-step replay,
// per-actor noise scales) is the rest of Polyak: this file is the update rule.
//
// Differences from the paper: targets follow by Polyak averaging (learner.tau), as in our
// TD3 and DDPG, where the paper copies them every 100 updates; the actor is updated on
// every update, as in the paper.
//
// The actor is exactly DDPG's (observation -> tanh action in [-1, 1]), so actors, their
// weights and the evaluator work unchanged. update() allocates nothing: every intermediate
// lives in buffers sized at construction.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <vector>

#include "common/nn/adam.h"
#include "common/nn/critic_model.h"
#include "common/nn/model.h"
#include "common/rng.h"
#include "learner/algorithm.h"
#include "learner/categorical.h"
#include "replay/transition.h"

namespace polyak::learner {

struct D4pgOptions {
  int obs_dim = 0;
  int action_dim = 0;
  std::vector<int> hidden = {400, 300};
  NetworkLayers layers;  // image observations, networks of layers (learner/algorithm.h)
  int batch_size = 256;
  double tau = 0.005;      // Polyak averaging rate of both targets
  double actor_lr = 1e-4;  // D4PG and Acme's D4PG: 1e-4 for both
  double critic_lr = 1e-4;
  int atoms = 51;          // Bellemare et al. 2017 and D4PG: 51
  double v_min = -150;     // Acme's D4PG default support
  double v_max = 150;
  // nullopt: PyTorch's default initialisation of every layer; a value b: Lillicrap et al.'s,
  // the final layer U(-b, b) (learner.init, learner.init_final_scale).
  std::optional<double> final_layer_bound;
  uint64_t seed = 0;
  // The discount gamma^n is not an option: each transition carries its own (replay).
};

// The options of a run (learner.* keys, learner.d4pg_*) for an environment of these
// dimensions.
D4pgOptions d4pg_options(const RunConfig& config, int obs_dim, int action_dim, nn::ImageShape observation = {});

class D4pg final : public Algorithm {
 public:
  // Throws std::invalid_argument on dimensions < 1 or a support CategoricalSupport refuses.
  explicit D4pg(const D4pgOptions& options);
  D4pg(const D4pg&) = delete;
  D4pg& operator=(const D4pg&) = delete;

  // One update on a batch: critic, actor, then both targets. The critic loss weighs each
  // transition's cross-entropy by batch.weights (importance weights).
  UpdateStats update(const replay::Batch& batch) override;
  // Per transition of the last update's batch: the cross-entropy between the projected
  // target distribution and the critic's, before the step. D4PG takes prioritized replay's
  // priorities from the critic's loss (Barth-Maron et al. 2018, §3), and this is it per
  // transition; it is not an |error| and does not fall to 0 (it is at least the target's
  // entropy).
  const Eigen::MatrixXf& observation_grad() const override;
  const Eigen::RowVectorXf& td_errors() const override { return cross_entropy_; }
  uint64_t updates() const override { return updates_; }
  const nn::Model& policy() const override { return *actor_; }
  // Networks ("actor", "actor_target", "critic", "critic_target"), optimisers
  // ("adam_actor", "adam_critic"), the random stream and the update count.
  void save(StateWriter& out) const override;
  void restore(const StateReader& in) override;

  // The projected target distribution Phi(r + discount Z'(s', mu'(s'))) of every transition,
  // into `target` (atoms x B). Public for tests.
  void compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::MatrixXf> target);

  // The critic's distribution at (obs, actions) (atoms x B, softmax of its logits), valid
  // until the next call or update. Public for tests.
  const Eigen::MatrixXf& critic_distribution(const Eigen::MatrixXf& obs, const Eigen::Ref<const Eigen::MatrixXf>& actions);

  const D4pgOptions& options() const { return options_; }
  const CategoricalSupport& support() const { return support_; }

  // The networks and optimisers, for tests.
  nn::Model& actor() { return *actor_; }
  nn::Model& actor_target() { return *actor_target_; }
  nn::CriticModel& critic() { return *critic_; }
  nn::CriticModel& critic_target() { return *critic_target_; }
  const nn::Adam& actor_optimizer() const { return actor_adam_; }
  const nn::Adam& critic_optimizer() const { return critic_adam_; }

 private:
  void update_critic(const replay::Batch& batch, UpdateStats& stats);
  double update_actor(const replay::Batch& batch);

  D4pgOptions options_;
  CategoricalSupport support_;
  Rng rng_;  // draws the initial weights; saved so that a resumed run keeps the stream
  std::unique_ptr<nn::Model> actor_, actor_target_;
  std::unique_ptr<nn::CriticModel> critic_, critic_target_;
  nn::Adam actor_adam_, critic_adam_;
  uint64_t updates_ = 0;
  // Workspace (batch-sized).
  Eigen::MatrixXf next_action_;    // action x B
  Eigen::MatrixXf target_;         // atoms x B: projected target distribution
  Eigen::MatrixXf probs_;          // atoms x B: a softmax of critic logits
  Eigen::MatrixXf log_probs_;      // atoms x B: its logarithm
  Eigen::MatrixXf dlogits_;        // atoms x B: dL/dlogits
  Eigen::RowVectorXf q_;           // 1 x B: expected value sum_j p_j z_j
  Eigen::RowVectorXf cross_entropy_;  // 1 x B
  Eigen::MatrixXf obs_grad_;        // obs x B, when options.layers.encoded
};

}  // namespace polyak::learner
