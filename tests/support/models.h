// Test access to the models algorithms hold (common/nn/model.h, common/nn/critic_model.h).
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <vector>

#include "common/nn/critic_model.h"
#include "common/nn/mlp.h"

namespace polyak::testing {

// The MLP a model of hidden sizes is (std::bad_cast otherwise).
inline nn::Mlp& mlp(nn::Model& model) { return dynamic_cast<nn::Mlp&>(model); }
inline const nn::Mlp& mlp(const nn::Model& model) { return dynamic_cast<const nn::Mlp&>(model); }

// Q(s, a) of a critic for columns [s; a] (observation rows, then action rows), in eval mode.
inline Eigen::MatrixXf q_of(nn::CriticModel& critic, const Eigen::MatrixXf& in) {
  return critic.forward(in.topRows(critic.observation_size()), in.bottomRows(critic.action_size()), nn::Mode::kEval);
}

// The sizes {in, hidden..., out} of an MLP model or MLP critic, read from its tensors
// ("<l>.weight" of shape [out, in] per layer).
inline std::vector<int> mlp_sizes(const nn::Trainable& net) {
  std::vector<int> sizes;
  for (const nn::TensorInfo& t : net.tensors()) {
    if (t.shape.size() != 2) continue;
    if (sizes.empty()) sizes.push_back(int(t.shape[1]));
    sizes.push_back(int(t.shape[0]));
  }
  return sizes;
}

// A BasicMlp<double> holding the values of an MLP model or MLP critic, with these activations.
inline nn::BasicMlp<double> mlp_in_double(const nn::Trainable& net, nn::Activation hidden, nn::Activation output,
                                          int max_batch) {
  nn::BasicMlp<double> copy(mlp_sizes(net), hidden, output, max_batch);
  std::copy(net.params().begin(), net.params().end(), copy.params().begin());
  return copy;
}

// An MLP critic in double: ReLU hidden layers, identity output.
inline nn::BasicMlp<double> in_double(const nn::CriticModel& critic) {
  return mlp_in_double(critic, nn::Activation::kRelu, nn::Activation::kIdentity, critic.max_batch());
}

}  // namespace polyak::testing
