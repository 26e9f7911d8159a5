#include "learner/td3.h"

#include <algorithm>
#include <stdexcept>

#include "common/nn/polyak.h"
#include "learner/critic_step.h"

namespace polyak::learner {
namespace {


std::vector<int> layer_sizes(int in, const std::vector<int>& hidden, int out) {
  std::vector<int> sizes{in};
  sizes.insert(sizes.end(), hidden.begin(), hidden.end());
  sizes.push_back(out);
  return sizes;
}

}  // namespace

Td3Options td3_options(const RunConfig& c, int obs_dim, int action_dim) {
  Td3Options o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = c.learner.hidden;
  o.batch_size = c.learner.batch_size;
  o.tau = c.learner.tau;
  o.actor_lr = c.learner.actor_lr;
  o.critic_lr = c.learner.critic_lr;
  o.policy_delay = c.learner.policy_delay;
  o.target_noise = c.learner.target_noise;
  o.target_noise_clip = c.learner.target_noise_clip;
  o.final_layer_bound = c.final_layer_bound();
  o.seed = derive_seed(c.run.seed, SeedStream::kLearner, 0);
  return c.run.algo == Algo::kDdpg ? ddpg_options(o) : o;
}

Td3Options ddpg_options(Td3Options o) {
  o.num_critics = 1;
  o.policy_delay = 1;
  o.target_noise = 0.0;
  o.target_noise_clip = 0.0;
  return o;
}

Td3::Td3(const Td3Options& o)
    : options_(o),
      rng_(o.seed),
      actor_(layer_sizes(o.obs_dim, o.hidden, o.action_dim), nn::Activation::kRelu, nn::Activation::kTanh, o.batch_size),
      actor_target_(layer_sizes(o.obs_dim, o.hidden, o.action_dim), nn::Activation::kRelu, nn::Activation::kTanh, o.batch_size),
      actor_adam_(actor_.num_params(), nn::AdamOptions{.learning_rate = o.actor_lr}),
      critic_in_(o.obs_dim + o.action_dim, o.batch_size),
      next_action_(o.action_dim, o.batch_size),
      y_(o.batch_size),
      q_min_(o.batch_size),
      td_abs_(o.batch_size),
      dq_(1, o.batch_size) {
  if (o.num_critics < 1 || o.num_critics > 2) throw std::invalid_argument("num_critics must be 1 or 2");
  if (o.obs_dim < 1 || o.action_dim < 1) throw std::invalid_argument("obs_dim and action_dim must be >= 1");
  actor_.init(rng_, o.final_layer_bound);
  std::ranges::copy(actor_.params(), actor_target_.params().begin());
  const auto critic_sizes = layer_sizes(o.obs_dim + o.action_dim, o.hidden, 1);
  for (int i = 0; i < o.num_critics; ++i) {
    critics_.push_back(std::make_unique<nn::Mlp>(critic_sizes, nn::Activation::kRelu, nn::Activation::kIdentity, o.batch_size));
    critic_targets_.push_back(std::make_unique<nn::Mlp>(critic_sizes, nn::Activation::kRelu, nn::Activation::kIdentity, o.batch_size));
    critics_[i]->init(rng_, o.final_layer_bound);
    std::ranges::copy(critics_[i]->params(), critic_targets_[i]->params().begin());
    critic_adams_.push_back(std::make_unique<nn::Adam>(critics_[i]->num_params(), nn::AdamOptions{.learning_rate = o.critic_lr}));
  }
}

void Td3::fill_critic_input(const Eigen::MatrixXf& obs, const Eigen::Ref<const Eigen::MatrixXf>& actions) {
  critic_in_.topRows(options_.obs_dim) = obs;
  critic_in_.bottomRows(options_.action_dim) = actions;
}

void Td3::smooth_target_actions(Eigen::Ref<Eigen::MatrixXf> actions, float sigma, float clip, Rng& rng) {
  for (Eigen::Index j = 0; j < actions.cols(); ++j) {
    for (Eigen::Index i = 0; i < actions.rows(); ++i) {
      const float eps = std::clamp(float(rng.normal()) * sigma, -clip, clip);
      actions(i, j) = std::clamp(actions(i, j) + eps, -1.0f, 1.0f);
    }
  }
}

void Td3::compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::RowVectorXf> y) {
  next_action_ = actor_target_.forward(batch.next_obs);
  if (options_.target_noise > 0) {
    smooth_target_actions(next_action_, float(options_.target_noise), float(options_.target_noise_clip), rng_);
  }
  fill_critic_input(batch.next_obs, next_action_);
  q_min_ = critic_targets_[0]->forward(critic_in_);
  for (size_t i = 1; i < critic_targets_.size(); ++i) {
    q_min_ = q_min_.cwiseMin(critic_targets_[i]->forward(critic_in_));
  }
  // No bootstrap past a terminal state: its discount is 0. Truncated transitions keep
  // gamma^n and bootstrap from s'.
  y = batch.rewards + batch.discounts.cwiseProduct(q_min_);
}

UpdateStats Td3::update(const replay::Batch& batch) {
  UpdateStats stats;
  const float b = float(batch.obs.cols());
  compute_target(batch, y_);

  // Critics: minimise mean w (Q_i(s, a) - y)^2, with w the importance weights (1 for
  // uniform replay); the new priorities are max_i |Q_i - y| (learner/critic_step.h).
  fill_critic_input(batch.obs, batch.actions);
  step_critics(critics_, critic_adams_, critic_in_, y_, batch.weights, dq_, td_abs_, stats);
  ++updates_;

  if (updates_ % uint64_t(options_.policy_delay) == 0) {
    // Actor: ascend Q1(s, mu(s)); dL/da flows back through critic 1 without touching its
    // parameter gradients.
    critic_in_.bottomRows(options_.action_dim) = actor_.forward(batch.obs);
    auto q = critics_[0]->forward(critic_in_);
    stats.actor_loss = -double(q.mean());
    dq_.setConstant(-1.0f / b);
    const auto dcritic_in = critics_[0]->backward_input(dq_, nn::ParamGrads::kSkip);
    actor_.backward(dcritic_in.bottomRows(options_.action_dim));
    actor_adam_.step(actor_.params(), actor_.grads());
    stats.actor_updated = true;

    // Targets follow by Polyak averaging: theta' <- tau theta + (1 - tau) theta'.
    const float tau = float(options_.tau);
    nn::polyak_average(actor_target_.params(), actor_.params(), tau);
    for (size_t i = 0; i < critics_.size(); ++i) {
      nn::polyak_average(critic_targets_[i]->params(), critics_[i]->params(), tau);
    }
  }
  return stats;
}

void Td3::save(StateWriter& out) const {
  out.network("actor", actor_);
  out.network("actor_target", actor_target_);
  for (size_t i = 0; i < critics_.size(); ++i) {
    out.network("critic" + std::to_string(i), *critics_[i]);
    out.network("critic_target" + std::to_string(i), *critic_targets_[i]);
  }
  out.optimizer("adam_actor", actor_adam_);
  for (size_t i = 0; i < critic_adams_.size(); ++i) out.optimizer("adam_critic" + std::to_string(i), *critic_adams_[i]);
  out.rng(rng_);
  out.updates(updates_);
}

void Td3::restore(const StateReader& in) {
  in.network("actor", actor_);
  in.network("actor_target", actor_target_);
  for (size_t i = 0; i < critics_.size(); ++i) {
    in.network("critic" + std::to_string(i), *critics_[i]);
    in.network("critic_target" + std::to_string(i), *critic_targets_[i]);
  }
  in.optimizer("adam_actor", actor_adam_);
  for (size_t i = 0; i < critic_adams_.size(); ++i) in.optimizer("adam_critic" + std::to_string(i), *critic_adams_[i]);
  in.rng(rng_);
  updates_ = in.updates();
}

}  // namespace polyak::learner
