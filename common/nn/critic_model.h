// A critic Q(s, a) as the algorithms train it (common/nn/model.h for what every model has):
// an observation and an action to its output (1 value for TD3, DDPG and SAC, a logit per
// atom for D4PG). Built from the config as an MLP over the concatenation [s; a], or as a
// joined network (common/nn/joined_network.h): the observation and the action through
// layers of their own, then together through the joint chain.
#pragma once

#include <Eigen/Core>

#include <memory>
#include <vector>

#include "common/nn/layer.h"
#include "common/nn/model.h"
#include "common/nn/network.h"

namespace polyak::nn {

class CriticModel : public Trainable {
 public:
  using Matrix = Eigen::MatrixXf;
  using ConstView = Eigen::Map<const Matrix>;
  // dL/da: rows of a larger buffer for an MLP critic.
  using ActionGrad = Eigen::Map<const Matrix, 0, Eigen::OuterStride<>>;

  virtual std::unique_ptr<CriticModel> clone() const = 0;
  virtual int observation_size() const = 0;
  virtual int action_size() const = 0;
  virtual int output_size() const = 0;
  virtual int max_batch() const = 0;

  // obs: (observation_size x batch), action: (action_size x batch), batch in [1, max_batch]
  // (std::invalid_argument otherwise). Returns (output_size x batch), valid until the next
  // forward. Allocates nothing.
  virtual ConstView forward(Eigen::Ref<const Matrix> obs, Eigen::Ref<const Matrix> action, Mode mode) = 0;
  // Back-propagates dy (output_size x batch of the last forward) into grads().
  virtual void backward(Eigen::Ref<const Matrix> dy) = 0;
  // Back-propagates dy and returns dL/da (action_size x batch), valid until the next
  // forward or backward; with ParamGrads::kSkip grads() is left untouched (the actor's
  // update reads dQ/da only).
  virtual ActionGrad backward_action(Eigen::Ref<const Matrix> dy, ParamGrads param_grads) = 0;
  // Back-propagates dy into grads() and returns dL/d(obs) (observation_size x batch), valid
  // until the next forward or backward: what a shared encoder in front of the critic trains
  // on (learner/shared_encoder.h).
  virtual ActionGrad backward_observation(Eigen::Ref<const Matrix> dy) = 0;
};

// What a critic is built from: an MLP of `hidden` sizes over [s; a] when `joint` is empty;
// otherwise the observation and action branches (either may be empty: its input joins as it
// is) and the joint chain, whose dense(out) layers take the output size.
struct CriticSpec {
  std::vector<int> hidden;
  std::vector<LayerSpec> observation, action, joint;
};

// A critic of `outputs` values without an output activation. Parameters zero: call init().
// Throws std::invalid_argument naming what does not fit (branches without a joint chain, a
// joint chain ending in an activation, dense(out) in a branch).
std::unique_ptr<CriticModel> make_critic(const CriticSpec& spec, ImageShape observation, int action_size, int outputs,
                                         int max_batch);

}  // namespace polyak::nn
