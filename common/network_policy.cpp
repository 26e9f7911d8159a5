#include "common/network_policy.h"

#include <algorithm>
#include <utility>

namespace polyak {

std::vector<int> actor_layer_sizes(int obs_dim, const std::vector<int>& hidden, int action_dim) {
  std::vector<int> sizes{obs_dim};
  sizes.insert(sizes.end(), hidden.begin(), hidden.end());
  sizes.push_back(action_dim);
  return sizes;
}

void scale_action(const Space& space, std::span<const float> a, std::span<float> out) {
  for (size_t i = 0; i < a.size(); ++i) {
    const double lo = space.low[i], hi = space.high[i];
    out[i] = float(lo + (double(std::clamp(a[i], -1.0f, 1.0f)) + 1.0) * 0.5 * (hi - lo));
  }
}

void normalise_action(const Space& space, std::span<const float> a, std::span<float> out) {
  for (size_t i = 0; i < a.size(); ++i) {
    const double lo = space.low[i], hi = space.high[i];
    out[i] = std::clamp(float(2.0 * (double(a[i]) - lo) / (hi - lo) - 1.0), -1.0f, 1.0f);
  }
}

NetworkPolicy::NetworkPolicy(std::unique_ptr<nn::Model> net, nn::ImageShape input, const Space& action_space,
                             int max_batch, PolicyHead head)
    : head_(head),
      input_shape_(input),
      net_(std::move(net)),
      action_space_(action_space),
      obs_(net_->input_size(), 1),
      actions_(action_space.size(), head == PolicyHead::kTanh ? 0 : max_batch) {}

NetworkPolicy::NetworkPolicy(const Space& observation, const nn::ModelSpec& spec, const Space& action_space, int max_batch,
                             PolicyHead head)
    : NetworkPolicy(make_policy_model(head, observation_shape(observation), spec, action_space.size(), max_batch),
                    observation_shape(observation), action_space, max_batch, head) {}

NetworkPolicy::NetworkPolicy(int obs_dim, const std::vector<int>& hidden, const Space& action_space, int max_batch,
                             PolicyHead head)
    : NetworkPolicy(std::make_unique<nn::Mlp>(make_policy_network(head, obs_dim, hidden, action_space.size(), max_batch)),
                    nn::ImageShape{1, 1, obs_dim}, action_space, max_batch, head) {}

nn::Model::ConstView NetworkPolicy::deterministic(const Eigen::Ref<const Eigen::MatrixXf>& obs) {
  const auto out = forward(obs);
  if (head_ == PolicyHead::kTanh) return out;  // the output is the action
  const auto ad = size_t(action_space_.size());
  for (Eigen::Index j = 0; j < out.cols(); ++j) {
    deterministic_action(head_, {out.col(j).data(), size_t(out.rows())}, {actions_.col(j).data(), ad});
  }
  return nn::Model::ConstView(actions_.data(), actions_.rows(), out.cols());
}

void NetworkPolicy::act(std::span<const float> obs, std::span<float> action) {
  std::copy(obs.begin(), obs.end(), obs_.data());
  auto a = deterministic(obs_);
  scale_action(action_space_, std::span<const float>(a.data(), size_t(a.rows())), action);
}

}  // namespace polyak
