#include "learner/d4pg.h"

#include <algorithm>
#include <stdexcept>

#include "common/policy_head.h"

namespace polyak::learner {
namespace {

std::unique_ptr<nn::Model> make_actor(const D4pgOptions& o) {
  return make_policy_model(PolicyHead::kTanh, o.layers.observation_shape(o.obs_dim), o.layers.actor_spec(o.hidden), o.action_dim,
                           o.batch_size);
}

// The critic's output is one logit per atom; its softmax is the distribution.
std::unique_ptr<nn::CriticModel> make_critic(const D4pgOptions& o) {
  return nn::make_critic(o.layers.critic_spec(o.hidden), o.layers.observation_shape(o.obs_dim), o.action_dim, o.atoms,
                         o.batch_size);
}

const D4pgOptions& checked(const D4pgOptions& o) {
  if (o.obs_dim < 1 || o.action_dim < 1) throw std::invalid_argument("obs_dim and action_dim must be >= 1");
  if (o.obs_dim != o.layers.observation_shape(o.obs_dim).size()) {
    throw std::invalid_argument("obs_dim and the observation's shape differ");
  }
  return o;
}

}  // namespace

D4pgOptions d4pg_options(const RunConfig& c, int obs_dim, int action_dim, nn::ImageShape observation) {
  D4pgOptions o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = c.learner.hidden;
  o.layers = network_layers(c, observation);
  o.batch_size = c.learner.batch_size;
  o.tau = c.learner.tau;
  o.actor_lr = c.learner.actor_lr;
  o.critic_lr = c.learner.critic_lr;
  o.atoms = c.learner.d4pg_atoms;
  o.v_min = c.learner.d4pg_v_min;
  o.v_max = c.learner.d4pg_v_max;
  o.final_layer_bound = c.final_layer_bound();
  o.seed = derive_seed(c.run.seed, SeedStream::kLearner, 0);
  return o;
}

D4pg::D4pg(const D4pgOptions& o)
    : options_(checked(o)),
      support_(o.atoms, float(o.v_min), float(o.v_max)),
      rng_(o.seed),
      actor_(make_actor(o)),
      actor_target_(make_actor(o)),
      critic_(make_critic(o)),
      critic_target_(make_critic(o)),
      actor_adam_(actor_->num_params(), nn::AdamOptions{.learning_rate = o.actor_lr}),
      critic_adam_(critic_->num_params(), nn::AdamOptions{.learning_rate = o.critic_lr}),
      next_action_(o.action_dim, o.batch_size),
      target_(o.atoms, o.batch_size),
      probs_(o.atoms, o.batch_size),
      log_probs_(o.atoms, o.batch_size),
      dlogits_(o.atoms, o.batch_size),
      q_(o.batch_size),
      cross_entropy_(o.batch_size),
      obs_grad_(o.layers.encoded ? o.obs_dim : 0, o.layers.encoded ? o.batch_size : 0) {
  // DDPG's initialisation (Lillicrap et al. 2015, §7), for the critic too: its small final
  // layer starts every distribution near uniform over the support.
  actor_->init(rng_, o.final_layer_bound);
  critic_->init(rng_, o.final_layer_bound);
  nn::copy_into(*actor_target_, *actor_);
  nn::copy_into(*critic_target_, *critic_);
}

const Eigen::MatrixXf& D4pg::critic_distribution(const Eigen::MatrixXf& obs, const Eigen::Ref<const Eigen::MatrixXf>& actions) {
  softmax_columns(critic_->forward(obs, actions, nn::Mode::kTrain), probs_, log_probs_);
  return probs_;
}

void D4pg::compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::MatrixXf> target) {
  // Z'(s', mu'(s')): the target critic's distribution at the target actor's action.
  next_action_ = actor_target_->forward(batch.next_obs, nn::Mode::kEval);
  softmax_columns(critic_target_->forward(batch.next_obs, next_action_, nn::Mode::kEval), probs_, log_probs_);
  // Each atom z_j moves to r + discount z_j (discount = gamma^n, 0 past a terminal state:
  // then all mass lands on r) and is projected back onto the support.
  project_onto_support(support_, batch.rewards, batch.discounts, probs_, target);
}

// Critic: minimise mean_i w_i CE_i over the transitions i, CE_i = -sum_j m_ji log p_ji over
// the atoms j, with m the projected target and p = softmax(logits) the critic's
// distribution at (s_i, a_i). Since sum_j m_ji = 1, dCE_i/dlogit_ji = p_ji - m_ji. Sets the
// loss and the mean expected Q(s, a) in `stats`.
void D4pg::update_critic(const replay::Batch& batch, UpdateStats& stats) {
  const float b = float(batch.obs.cols());
  const Eigen::VectorXf& z = support_.atoms_values();
  critic_distribution(batch.obs, batch.actions);
  for (Eigen::Index i = 0; i < batch.obs.cols(); ++i) {
    cross_entropy_[i] = -target_.col(i).dot(log_probs_.col(i));
    q_[i] = z.dot(probs_.col(i));
    dlogits_.col(i) = (batch.weights[i] / b) * (probs_.col(i) - target_.col(i));
  }
  stats.q_mean = double(q_.mean());
  if (options_.layers.encoded) {
    obs_grad_ = critic_->backward_observation(dlogits_);
  } else {
    critic_->backward(dlogits_);
  }
  critic_adam_.step(critic_->params(), critic_->grads());
  stats.critic_loss = double(batch.weights.dot(cross_entropy_)) / double(b);
}

// Actor: ascend Q(s_i, mu(s_i)) = sum_j p_ji z_j. With the loss L = -mean_i Q_i,
// dL/dlogit_ji = -(1/B) p_ji (z_j - Q_i) (the softmax's Jacobian applied to z), which flows
// back through the critic into its action input, without touching the critic's gradients.
// Returns the loss.
double D4pg::update_actor(const replay::Batch& batch) {
  const float b = float(batch.obs.cols());
  const Eigen::VectorXf& z = support_.atoms_values();
  critic_distribution(batch.obs, actor_->forward(batch.obs, nn::Mode::kTrain));
  for (Eigen::Index i = 0; i < batch.obs.cols(); ++i) {
    q_[i] = z.dot(probs_.col(i));
    dlogits_.col(i).array() = (-1.0f / b) * probs_.col(i).array() * (z.array() - q_[i]);
  }
  actor_->backward(critic_->backward_action(dlogits_, nn::ParamGrads::kSkip));
  actor_adam_.step(actor_->params(), actor_->grads());
  return -double(q_.mean());
}

UpdateStats D4pg::update(const replay::Batch& batch) {
  UpdateStats stats;
  compute_target(batch, target_);
  update_critic(batch, stats);
  stats.actor_loss = update_actor(batch);
  stats.actor_updated = true;
  ++updates_;
  // Targets follow by Polyak averaging, theta' <- tau theta + (1 - tau) theta' (and copy
  // BatchNorm's statistics: nn::follow).
  const float tau = float(options_.tau);
  nn::follow(*actor_target_, *actor_, tau);
  nn::follow(*critic_target_, *critic_, tau);
  return stats;
}

const Eigen::MatrixXf& D4pg::observation_grad() const {
  return options_.layers.encoded ? obs_grad_ : Algorithm::observation_grad();
}

void D4pg::save(StateWriter& out) const {
  out.network("actor", *actor_);
  out.network("actor_target", *actor_target_);
  out.network("critic", *critic_);
  out.network("critic_target", *critic_target_);
  out.optimizer("adam_actor", actor_adam_);
  out.optimizer("adam_critic", critic_adam_);
  out.rng(rng_);
  out.updates(updates_);
}

void D4pg::restore(const StateReader& in) {
  in.network("actor", *actor_);
  in.network("actor_target", *actor_target_);
  in.network("critic", *critic_);
  in.network("critic_target", *critic_target_);
  in.optimizer("adam_actor", actor_adam_);
  in.optimizer("adam_critic", critic_adam_);
  in.rng(rng_);
  updates_ = in.updates();
}

}  // namespace polyak::learner
