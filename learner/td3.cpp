#include "learner/td3.h"

#include <algorithm>
#include <stdexcept>

#include "common/policy_head.h"
#include "learner/critic_step.h"

namespace polyak::learner {

Td3Options td3_options(const RunConfig& c, int obs_dim, int action_dim, nn::ImageShape observation) {
  Td3Options o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = c.learner.hidden;
  o.layers = network_layers(c, observation);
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
      actor_(make_policy_model(PolicyHead::kTanh, o.layers.observation_shape(o.obs_dim), o.layers.actor_spec(o.hidden),
                               o.action_dim, o.batch_size)),
      actor_target_(actor_->clone()),
      actor_adam_(actor_->num_params(), nn::AdamOptions{.learning_rate = o.actor_lr}),
      next_action_(o.action_dim, o.batch_size),
      y_(o.batch_size),
      q_min_(o.batch_size),
      td_abs_(o.batch_size),
      obs_grad_(o.layers.encoded ? o.obs_dim : 0, o.layers.encoded ? o.batch_size : 0),
      dq_(1, o.batch_size) {
  if (o.num_critics < 1 || o.num_critics > 2) throw std::invalid_argument("num_critics must be 1 or 2");
  if (o.obs_dim < 1 || o.action_dim < 1) throw std::invalid_argument("obs_dim and action_dim must be >= 1");
  if (o.obs_dim != o.layers.observation_shape(o.obs_dim).size()) {
    throw std::invalid_argument("obs_dim and the observation's shape differ");
  }
  actor_->init(rng_, o.final_layer_bound);
  nn::copy_into(*actor_target_, *actor_);
  for (int i = 0; i < o.num_critics; ++i) {
    critics_.push_back(nn::make_critic(o.layers.critic_spec(o.hidden), o.layers.observation_shape(o.obs_dim), o.action_dim, 1,
                                       o.batch_size));
    critics_[i]->init(rng_, o.final_layer_bound);
    critic_targets_.push_back(critics_[i]->clone());
    critic_adams_.push_back(std::make_unique<nn::Adam>(critics_[i]->num_params(), nn::AdamOptions{.learning_rate = o.critic_lr}));
  }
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
  next_action_ = actor_target_->forward(batch.next_obs, nn::Mode::kEval);
  if (options_.target_noise > 0) {
    smooth_target_actions(next_action_, float(options_.target_noise), float(options_.target_noise_clip), rng_);
  }
  q_min_ = critic_targets_[0]->forward(batch.next_obs, next_action_, nn::Mode::kEval);
  for (size_t i = 1; i < critic_targets_.size(); ++i) {
    q_min_ = q_min_.cwiseMin(critic_targets_[i]->forward(batch.next_obs, next_action_, nn::Mode::kEval));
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
  step_critics(critics_, critic_adams_, batch.obs, batch.actions, y_, batch.weights, dq_, td_abs_, stats,
               options_.layers.encoded ? &obs_grad_ : nullptr);
  ++updates_;

  if (updates_ % uint64_t(options_.policy_delay) == 0) {
    // Actor: ascend Q1(s, mu(s)); dL/da flows back through critic 1 without touching its
    // parameter gradients. Both run in training mode, as Stable-Baselines3's train().
    const auto action = actor_->forward(batch.obs, nn::Mode::kTrain);
    auto q = critics_[0]->forward(batch.obs, action, nn::Mode::kTrain);
    stats.actor_loss = -double(q.mean());
    dq_.setConstant(-1.0f / b);
    actor_->backward(critics_[0]->backward_action(dq_, nn::ParamGrads::kSkip));
    actor_adam_.step(actor_->params(), actor_->grads());
    stats.actor_updated = true;

    // Targets follow by Polyak averaging, theta' <- tau theta + (1 - tau) theta' (and copy
    // BatchNorm's statistics: nn::follow).
    const float tau = float(options_.tau);
    nn::follow(*actor_target_, *actor_, tau);
    for (size_t i = 0; i < critics_.size(); ++i) nn::follow(*critic_targets_[i], *critics_[i], tau);
  }
  return stats;
}

const Eigen::MatrixXf& Td3::observation_grad() const {
  return options_.layers.encoded ? obs_grad_ : Algorithm::observation_grad();
}

void Td3::save(StateWriter& out) const {
  out.network("actor", *actor_);
  out.network("actor_target", *actor_target_);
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
  in.network("actor", *actor_);
  in.network("actor_target", *actor_target_);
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
