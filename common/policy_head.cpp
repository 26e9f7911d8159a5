#include "common/policy_head.h"

#include <stdexcept>
#include <string>

namespace polyak {

PolicyHead policy_head(Algo algo) {
  switch (algo) {
    case Algo::kTd3:
    case Algo::kDdpg:
    case Algo::kD4pg:
      return PolicyHead::kTanh;
    case Algo::kSac:
      return PolicyHead::kTanhGaussian;
  }
  throw std::invalid_argument("run.algo " + std::to_string(int(algo)) + " has no policy head");
}

int policy_output_size(PolicyHead head, int action_dim) {
  return head == PolicyHead::kTanhGaussian ? 2 * action_dim : action_dim;
}

nn::Activation policy_output_activation(PolicyHead head) {
  return head == PolicyHead::kTanhGaussian ? nn::Activation::kIdentity : nn::Activation::kTanh;
}

nn::Mlp make_policy_network(PolicyHead head, int obs_dim, const std::vector<int>& hidden, int action_dim,
                            int max_batch) {
  std::vector<int> sizes{obs_dim};
  sizes.insert(sizes.end(), hidden.begin(), hidden.end());
  sizes.push_back(policy_output_size(head, action_dim));
  return nn::Mlp(sizes, nn::Activation::kRelu, policy_output_activation(head), max_batch);
}

void deterministic_action(PolicyHead head, std::span<const float> output, std::span<float> action) {
  switch (head) {
    case PolicyHead::kTanh:
      std::copy_n(output.begin(), action.size(), action.begin());
      return;
    case PolicyHead::kTanhGaussian:
      for (size_t i = 0; i < action.size(); ++i) action[i] = std::tanh(output[i]);
      return;
  }
}

nn::Mlp deterministic_network(PolicyHead head, const nn::Mlp& net, int action_dim) {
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
