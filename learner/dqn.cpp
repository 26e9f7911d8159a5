#include "learner/dqn.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "common/policy_head.h"

namespace polyak::learner {
namespace {

const DqnOptions& checked(const DqnOptions& o) {
  if (o.obs_dim < 1 || o.action_dim < 1) throw std::invalid_argument("obs_dim and action_dim must be >= 1");
  if (o.bins < 2) throw std::invalid_argument("bins must be >= 2 (the values -1 and 1 at least), got " + std::to_string(o.bins));
  if (o.obs_dim != o.layers.observation_shape(o.obs_dim).size()) {
    throw std::invalid_argument("obs_dim and the observation's shape differ");
  }
  if (o.target_period < 0) throw std::invalid_argument("target_period must be >= 0, got " + std::to_string(o.target_period));
  return o;
}

std::unique_ptr<nn::Model> make_q(const DqnOptions& o) {
  return make_policy_model(PolicyHead::branching_q(o.bins), o.layers.observation_shape(o.obs_dim), o.layers.actor_spec(o.hidden),
                           o.action_dim, o.batch_size);
}

}  // namespace

DqnOptions dqn_options(const RunConfig& c, int obs_dim, int action_dim, nn::ImageShape observation) {
  DqnOptions o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.bins = c.learner.dqn_bins;
  o.hidden = c.learner.hidden;
  o.layers = network_layers(c, observation);
  o.batch_size = c.learner.batch_size;
  o.lr = c.learner.critic_lr;
  o.tau = c.learner.tau;
  o.target_period = c.learner.dqn_target_period;
  o.final_layer_bound = c.final_layer_bound();
  o.seed = derive_seed(c.run.seed, SeedStream::kLearner, 0);
  return o;
}

Dqn::Dqn(const DqnOptions& o)
    : options_(checked(o)),
      rng_(o.seed),
      q_(make_q(o)),
      q_target_(make_q(o)),
      adam_(q_->num_params(), nn::AdamOptions{.learning_rate = o.lr}),
      greedy_(o.action_dim, o.batch_size),
      target_(o.batch_size),
      dq_(o.bins * o.action_dim, o.batch_size),
      td_abs_(o.batch_size) {
  q_->init(rng_, o.final_layer_bound);
  nn::copy_into(*q_target_, *q_);
}

int Dqn::bin_of(float a, int bins) {
  // Bin j stands for -1 + 2j / (k - 1): the nearest is round((a + 1) (k - 1) / 2).
  const float x = (std::clamp(a, -1.0f, 1.0f) + 1.0f) * 0.5f * float(bins - 1);
  return std::clamp(int(std::lround(x)), 0, bins - 1);
}

void Dqn::compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::RowVectorXf> target) {
  const int k = options_.bins, dims = options_.action_dim;
  const Eigen::Index n = batch.obs.cols();
  // Double DQN: the online network picks each dimension's bin at s' ...
  {
    const auto online = q_->forward(batch.next_obs, nn::Mode::kTrain);
    for (Eigen::Index i = 0; i < n; ++i) {
      for (int d = 0; d < dims; ++d) {
        Eigen::Index best = 0;
        online.col(i).segment(d * k, k).maxCoeff(&best);
        greedy_(d, i) = int(best);
      }
    }
  }
  // ... and the target network values it; the dimensions share the mean.
  const auto values = q_target_->forward(batch.next_obs, nn::Mode::kEval);
  for (Eigen::Index i = 0; i < n; ++i) {
    float sum = 0;
    for (int d = 0; d < dims; ++d) sum += values(d * k + greedy_(d, i), i);
    target[i] = batch.rewards[i] + batch.discounts[i] * (sum / float(dims));
  }
}

UpdateStats Dqn::update(const replay::Batch& batch) {
  const int k = options_.bins, dims = options_.action_dim;
  const Eigen::Index n = batch.obs.cols();
  compute_target(batch, target_.head(n));
  // L = (1 / (B |A|)) sum_i w_i sum_d (Q_d(s_i, a_id) - y_i)^2: dL/dQ_d = 2 w_i (Q_d - y_i) / (B |A|)
  // at the taken bin, 0 at the others.
  const auto q = q_->forward(batch.obs, nn::Mode::kTrain);
  const float scale = 2.0f / (float(n) * float(dims));
  double loss = 0, q_sum = 0;
  dq_.leftCols(n).setZero();
  for (Eigen::Index i = 0; i < n; ++i) {
    float abs_sum = 0;
    for (int d = 0; d < dims; ++d) {
      const int row = d * k + bin_of(batch.actions(d, i), k);
      const float error = q(row, i) - target_[i];
      dq_(row, i) = scale * batch.weights[i] * error;
      loss += double(batch.weights[i]) * double(error) * double(error);
      q_sum += double(q(row, i));
      abs_sum += std::abs(error);
    }
    td_abs_[i] = abs_sum / float(dims);
  }
  q_->backward(dq_.leftCols(n));
  adam_.step(q_->params(), q_->grads());
  ++updates_;
  if (options_.target_period > 0) {
    if (updates_ % uint64_t(options_.target_period) == 0) nn::copy_into(*q_target_, *q_);
  } else {
    nn::follow(*q_target_, *q_, float(options_.tau));
  }
  UpdateStats stats;
  stats.critic_loss = loss / (double(n) * dims);
  stats.q_mean = q_sum / (double(n) * dims);
  return stats;
}

void Dqn::save(StateWriter& out) const {
  out.network("q", *q_);
  out.network("q_target", *q_target_);
  out.optimizer("adam_q", adam_);
  out.rng(rng_);
  out.updates(updates_);
}

void Dqn::restore(const StateReader& in) {
  in.network("q", *q_);
  in.network("q_target", *q_target_);
  in.optimizer("adam_q", adam_);
  in.rng(rng_);
  updates_ = in.updates();
}

}  // namespace polyak::learner
