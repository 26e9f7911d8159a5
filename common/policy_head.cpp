#include "common/policy_head.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace polyak {

PolicyHead policy_head(Algo algo, int bins) {
  switch (algo) {
    case Algo::kTd3:
    case Algo::kDdpg:
    case Algo::kD4pg:
      return PolicyHead::kTanh;
    case Algo::kSac:
      return PolicyHead::kTanhGaussian;
    case Algo::kDqn:
      if (bins < 2) throw std::invalid_argument("a branching Q head needs >= 2 bins, got " + std::to_string(bins));
      return PolicyHead::branching_q(bins);
  }
  throw std::invalid_argument("run.algo " + std::to_string(int(algo)) + " has no policy head");
}

int policy_output_size(PolicyHead head, int action_dim) {
  switch (head.kind) {
    case PolicyHead::Kind::kTanh:
      return action_dim;
    case PolicyHead::Kind::kTanhGaussian:
      return 2 * action_dim;
    case PolicyHead::Kind::kBranchingQ:
      return head.bins * action_dim;
  }
  return action_dim;
}

nn::Activation policy_output_activation(PolicyHead head) {
  return head == PolicyHead::kTanh ? nn::Activation::kTanh : nn::Activation::kIdentity;
}

float bin_value(int j, int bins) { return -1.0f + 2.0f * float(j) / float(bins - 1); }

int best_bin(const PolicyHead& head, std::span<const float> output, int d) {
  const auto first = output.begin() + ptrdiff_t(d) * head.bins;
  return int(std::max_element(first, first + head.bins) - first);
}

nn::Mlp make_policy_network(PolicyHead head, int obs_dim, const std::vector<int>& hidden, int action_dim,
                            int max_batch) {
  std::vector<int> sizes{obs_dim};
  sizes.insert(sizes.end(), hidden.begin(), hidden.end());
  sizes.push_back(policy_output_size(head, action_dim));
  return nn::Mlp(sizes, nn::Activation::kRelu, policy_output_activation(head), max_batch);
}

nn::ImageShape observation_shape(const Space& space) {
  // A frame stack of images keeps its frames apart (the network lays them out as channels);
  // a stack of vectors is one longer vector.
  const std::size_t stacked = space.frames > 1 ? 1 : 0;
  const std::vector<int> inner(space.shape.begin() + std::ptrdiff_t(std::min(stacked, space.shape.size())), space.shape.end());
  const int frames = space.frames > 1 ? space.frames : 1;
  if (inner.size() == 3) return {inner[0], inner[1], inner[2], frames};
  if (inner.size() == 2) return {inner[0], inner[1], 1, frames};
  return {1, 1, space.size()};
}

nn::ModelSpec policy_model_spec(const RunConfig& config) {
  std::vector<nn::LayerSpec> layers = nn::parse_layers(config.learner.encoder_layers);
  for (const nn::LayerSpec& s : nn::parse_layers(config.learner.actor_layers)) layers.push_back(s);
  return {config.learner.hidden, layers};
}

std::unique_ptr<nn::Model> make_policy_model(PolicyHead head, nn::ImageShape observation, const nn::ModelSpec& spec,
                                             int action_dim, int max_batch) {
  return nn::make_model(spec, observation, policy_output_size(head, action_dim), policy_output_activation(head), max_batch);
}

void deterministic_action(PolicyHead head, std::span<const float> output, std::span<float> action) {
  switch (head.kind) {
    case PolicyHead::Kind::kTanh:
      std::copy_n(output.begin(), action.size(), action.begin());
      return;
    case PolicyHead::Kind::kTanhGaussian:
      for (size_t i = 0; i < action.size(); ++i) action[i] = std::tanh(output[i]);
      return;
    case PolicyHead::Kind::kBranchingQ:
      for (size_t d = 0; d < action.size(); ++d) action[d] = bin_value(best_bin(head, output, int(d)), head.bins);
      return;
  }
}

nn::Mlp deterministic_network(PolicyHead head, const nn::Mlp& net, int action_dim) {
  if (head.kind == PolicyHead::Kind::kBranchingQ) {
    throw std::invalid_argument("a DQN policy (branching Q values, an argmax per action dimension) has no tanh network");
  }
  std::vector<int> sizes = net.layer_sizes();
  if (sizes.back() != policy_output_size(head, action_dim)) {
    throw std::invalid_argument("deterministic_network: the network has " + std::to_string(sizes.back()) +
                                " outputs, the head wants " + std::to_string(policy_output_size(head, action_dim)));
  }
  sizes.back() = action_dim;
  nn::Mlp out(sizes, net.hidden_activation(), nn::Activation::kTanh, 1);
  const int last = net.num_layers() - 1;
  for (int l = 0; l < last; ++l) {
    out.weight(l) = net.weight(l);
    out.bias(l) = net.bias(l);
  }
  // The mean is the first action_dim outputs (kTanh: all of them).
  out.weight(last) = net.weight(last).topRows(action_dim);
  out.bias(last) = net.bias(last).head(action_dim);
  return out;
}

}  // namespace polyak
