#include "learner/sac.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "common/policy_head.h"
#include "learner/critic_step.h"

namespace polyak::learner {

SacOptions sac_options(const RunConfig& c, int obs_dim, int action_dim, nn::ImageShape observation) {
  SacOptions o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = c.learner.hidden;
  o.layers = network_layers(c, observation);
  o.batch_size = c.learner.batch_size;
  o.tau = c.learner.tau;
  o.actor_lr = c.learner.actor_lr;
  o.critic_lr = c.learner.critic_lr;
  o.temperature_lr = c.learner.sac_temperature_lr;
  o.policy_delay = c.learner.policy_delay;
  o.init_temperature = c.learner.sac_init_temperature;
  o.learn_temperature = c.learner.sac_learn_temperature;
  o.target_entropy = c.learner.sac_target_entropy;
  o.final_layer_bound = c.final_layer_bound();
  o.seed = derive_seed(c.run.seed, SeedStream::kLearner, 0);
  return o;
}

Sac::Sac(const SacOptions& o)
    : options_(o),
      target_entropy_(o.target_entropy.value_or(-double(o.action_dim))),
      rng_(o.seed),
      actor_(make_policy_model(PolicyHead::kTanhGaussian, o.layers.observation_shape(o.obs_dim), o.layers.actor_spec(o.hidden),
                               o.action_dim, o.batch_size)),
      actor_adam_(actor_->num_params(), nn::AdamOptions{.learning_rate = o.actor_lr}),
      log_alpha_(1, float(std::log(o.init_temperature))),
      log_alpha_grad_(1, 0.0f),
      temperature_adam_(1, nn::AdamOptions{.learning_rate = o.temperature_lr}),
      eps_(o.action_dim, o.batch_size),
      actions_(o.action_dim, o.batch_size),
      dq_da_(o.action_dim, o.batch_size),
      d_out_(2 * o.action_dim, o.batch_size),
      log_prob_(o.batch_size),
      y_(o.batch_size),
      q_min_(o.batch_size),
      td_abs_(o.batch_size),
      obs_grad_(o.layers.encoded ? o.obs_dim : 0, o.layers.encoded ? o.batch_size : 0),
      dq_(1, o.batch_size),
      q_pi_(2, o.batch_size) {
  if (o.obs_dim < 1 || o.action_dim < 1) throw std::invalid_argument("obs_dim and action_dim must be >= 1");
  if (!(o.init_temperature > 0) || !std::isfinite(o.init_temperature)) {
    throw std::invalid_argument("init_temperature must be a finite number > 0, got " + std::to_string(o.init_temperature));
  }
  if (o.policy_delay < 1) throw std::invalid_argument("policy_delay must be >= 1");
  // PyTorch's nn.Linear initialisation, as Stable-Baselines3 and Spinning Up leave it.
  if (o.obs_dim != o.layers.observation_shape(o.obs_dim).size()) {
    throw std::invalid_argument("obs_dim and the observation's shape differ");
  }
  actor_->init(rng_, o.final_layer_bound);
  for (int i = 0; i < 2; ++i) {
    critics_.push_back(nn::make_critic(o.layers.critic_spec(o.hidden), o.layers.observation_shape(o.obs_dim), o.action_dim, 1,
                                       o.batch_size));
    critics_[i]->init(rng_, o.final_layer_bound);
    critic_targets_.push_back(critics_[i]->clone());
    critic_adams_.push_back(std::make_unique<nn::Adam>(critics_[i]->num_params(), nn::AdamOptions{.learning_rate = o.critic_lr}));
  }
}

double Sac::temperature() const { return std::exp(double(log_alpha_[0])); }

void Sac::draw_noise(Eigen::Index batch) {
  for (Eigen::Index j = 0; j < batch; ++j) {
    for (Eigen::Index i = 0; i < eps_.rows(); ++i) eps_(i, j) = float(rng_.normal());
  }
}

// Per column: a = tanh(mean + std eps), log pi(a|s) = sum over dimensions of
// tanh_gaussian::log_prob (in double: the tanh correction near |a| = 1 needs it).
void Sac::sample_actions(const nn::Model::ConstView& out, const Eigen::MatrixXf& eps) {
  const int ad = options_.action_dim;
  for (Eigen::Index j = 0; j < out.cols(); ++j) {
    double log_prob = 0;
    for (int i = 0; i < ad; ++i) {
      const double mean = out(i, j), raw_log_std = out(ad + i, j), e = eps(i, j);
      actions_(i, j) = float(tanh_gaussian::action(mean, raw_log_std, e));
      log_prob += tanh_gaussian::log_prob(mean, raw_log_std, e);
    }
    log_prob_[j] = float(log_prob);
  }
}

void Sac::compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::RowVectorXf> y) {
  const float alpha = float(temperature());
  draw_noise(batch.next_obs.cols());
  // The online actor samples a' (SAC has no target actor), in training mode as in
  // Stable-Baselines3's SAC.train (the actor's set_training_mode(True) covers it).
  sample_actions(actor_->forward(batch.next_obs, nn::Mode::kTrain), eps_);
  q_min_ = critic_targets_[0]->forward(batch.next_obs, actions_, nn::Mode::kEval);
  q_min_ = q_min_.cwiseMin(critic_targets_[1]->forward(batch.next_obs, actions_, nn::Mode::kEval));
  // No bootstrap past a terminal state: its discount is 0. Truncated transitions keep
  // gamma^n and bootstrap from s'.
  y = batch.rewards + batch.discounts.cwiseProduct(q_min_ - alpha * log_prob_);
}

// Critics: minimise mean w (Q_i(s, a) - y)^2 with w the importance weights, each with its
// own Adam; the new priorities are max_i |Q_i - y| (learner/critic_step.h).
void Sac::update_critics(const replay::Batch& batch, UpdateStats& stats) {
  step_critics(critics_, critic_adams_, batch.obs, batch.actions, y_, batch.weights, dq_, td_abs_, stats,
               options_.layers.encoded ? &obs_grad_ : nullptr);
}

double Sac::actor_loss_and_gradient(const Eigen::MatrixXf& obs, const Eigen::MatrixXf& eps) {
  const double alpha = temperature();
  const Eigen::Index n = obs.cols();
  const int ad = options_.action_dim;
  const auto out = actor_->forward(obs, nn::Mode::kTrain);
  sample_actions(out, eps);
  for (int k = 0; k < 2; ++k) q_pi_.block(k, 0, 1, n) = critics_[k]->forward(obs, actions_.leftCols(n), nn::Mode::kTrain);
  double loss = 0;
  for (Eigen::Index j = 0; j < n; ++j) loss += alpha * double(log_prob_[j]) - double(std::min(q_pi_(0, j), q_pi_(1, j)));
  loss /= double(n);

  // d(-min_i Q_i)/da, through the critic that is the smaller for each sample (ties: the
  // first), without touching the critics' parameter gradients.
  dq_da_.leftCols(n).setZero();
  for (int k = 0; k < 2; ++k) {
    for (Eigen::Index j = 0; j < n; ++j) {
      const int smaller = q_pi_(1, j) < q_pi_(0, j) ? 1 : 0;
      dq_(0, j) = smaller == k ? -1.0f / float(n) : 0.0f;
    }
    dq_da_.leftCols(n) += critics_[k]->backward_action(dq_.leftCols(n), nn::ParamGrads::kSkip);
  }
  // Through a = tanh(u), u = mean + std eps (da/dmean = 1 - a^2, da/dl = (1 - a^2) std eps;
  // none past the log-std clamp) and alpha log pi's own pathwise derivatives.
  const double alpha_per_sample = alpha / double(n);
  for (Eigen::Index j = 0; j < n; ++j) {
    for (int i = 0; i < ad; ++i) {
      const double mean = out(i, j), raw_log_std = out(ad + i, j), e = eps(i, j);
      const double std_dev = std::exp(tanh_gaussian::clamp_log_std(raw_log_std));
      const double a = std::tanh(mean + std_dev * e);
      const double d_u = double(dq_da_(i, j)) * (1.0 - a * a);
      const bool inside = raw_log_std >= tanh_gaussian::kLogStdMin && raw_log_std <= tanh_gaussian::kLogStdMax;
      const auto g = tanh_gaussian::log_prob_grad(mean, raw_log_std, e);
      d_out_(i, j) = float(d_u + alpha_per_sample * g.d_mean);
      d_out_(ad + i, j) = float((inside ? d_u * std_dev * e : 0.0) + alpha_per_sample * g.d_raw_log_std);
    }
  }
  actor_->backward(d_out_.leftCols(n));
  return loss;
}

// log alpha follows -(mean log pi + target entropy): alpha grows while the policy's entropy
// (-mean log pi) is below the target and shrinks while it is above.
void Sac::update_temperature(Eigen::Index batch) {
  const double mean_log_prob = double(log_prob_.head(batch).mean());
  log_alpha_grad_[0] = float(temperature_gradient(mean_log_prob, target_entropy_));
  temperature_adam_.step(log_alpha_, log_alpha_grad_);
}

UpdateStats Sac::update(const replay::Batch& batch) {
  UpdateStats stats;
  compute_target(batch, y_);
  update_critics(batch, stats);
  ++updates_;

  if (updates_ % uint64_t(options_.policy_delay) == 0) {
    // The actor with the critics just updated and the alpha of this update's target (the
    // order of Stable-Baselines3's SAC.train), then alpha, then the targets.
    draw_noise(batch.obs.cols());
    stats.actor_loss = actor_loss_and_gradient(batch.obs, eps_);
    actor_adam_.step(actor_->params(), actor_->grads());
    stats.entropy = -double(log_prob_.head(batch.obs.cols()).mean());
    if (options_.learn_temperature) update_temperature(batch.obs.cols());
    stats.actor_updated = true;
    stats.has_temperature = true;
    stats.temperature = temperature();
    // theta' <- tau theta + (1 - tau) theta' (and BatchNorm's statistics copied: nn::follow).
    for (size_t i = 0; i < critics_.size(); ++i) nn::follow(*critic_targets_[i], *critics_[i], float(options_.tau));
  }
  return stats;
}

const Eigen::MatrixXf& Sac::observation_grad() const {
  return options_.layers.encoded ? obs_grad_ : Algorithm::observation_grad();
}

void Sac::save(StateWriter& out) const {
  out.network("actor", *actor_);
  for (size_t i = 0; i < critics_.size(); ++i) {
    out.network("critic" + std::to_string(i), *critics_[i]);
    out.network("critic_target" + std::to_string(i), *critic_targets_[i]);
  }
  out.optimizer("adam_actor", actor_adam_);
  for (size_t i = 0; i < critic_adams_.size(); ++i) out.optimizer("adam_critic" + std::to_string(i), *critic_adams_[i]);
  out.optimizer("adam_temperature", temperature_adam_);
  out.vector("log_temperature", log_alpha_);
  out.rng(rng_);
  out.updates(updates_);
}

void Sac::restore(const StateReader& in) {
  in.network("actor", *actor_);
  for (size_t i = 0; i < critics_.size(); ++i) {
    in.network("critic" + std::to_string(i), *critics_[i]);
    in.network("critic_target" + std::to_string(i), *critic_targets_[i]);
  }
  in.optimizer("adam_actor", actor_adam_);
  for (size_t i = 0; i < critic_adams_.size(); ++i) in.optimizer("adam_critic" + std::to_string(i), *critic_adams_[i]);
  in.optimizer("adam_temperature", temperature_adam_);
  in.vector("log_temperature", log_alpha_);
  in.rng(rng_);
  updates_ = in.updates();
}

}  // namespace polyak::learner
