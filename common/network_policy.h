// The trained policy as a Policy: a network (an MLP or a chain of layers, common/nn/model.h) whose output its head (common/policy_head.h) reads
// as a deterministic action in normalised units [-1, 1], mapped affinely onto the
// environment's action box.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <span>
#include <vector>

#include "common/space.h"
#include "common/policy.h"
#include "common/policy_head.h"
#include "common/nn/mlp.h"

namespace polyak {

// The actor network's layer sizes for an environment: {obs, hidden..., action}.
std::vector<int> actor_layer_sizes(int obs_dim, const std::vector<int>& hidden, int action_dim);

// normalised in [-1, 1] -> low + (a + 1) / 2 * (high - low), elementwise.
void scale_action(const Space& space, std::span<const float> normalised, std::span<float> env_action);
// The inverse (clipped into [-1, 1]).
void normalise_action(const Space& space, std::span<const float> env_action, std::span<float> normalised);

class NetworkPolicy : public Policy {
 public:
  // A policy network of `spec` (common/policy_head.h, make_policy_model) for observations of
  // `observation`'s shape; parameters zero.
  NetworkPolicy(const Space& observation, const nn::ModelSpec& spec, const Space& action_space, int max_batch = 1,
                PolicyHead head = PolicyHead::kTanh);
  // An MLP of `hidden` sizes over vectors of obs_dim values.
  NetworkPolicy(int obs_dim, const std::vector<int>& hidden, const Space& action_space, int max_batch = 1,
                PolicyHead head = PolicyHead::kTanh);

  nn::Model& network() { return *net_; }
  const nn::Model& network() const { return *net_; }
  const Space& action_space() const { return action_space_; }
  PolicyHead head() const { return head_; }
  // The observation as the network reads it (common/nn/conv2d.h; a vector: 1 x 1 x obs_dim).
  const nn::ImageShape& input_shape() const { return input_shape_; }

  // The network's raw output for a batch of observations (obs_dim x n, n <= max_batch):
  // policy_output_size(head) x n, what exploration reads (actor/exploration.h). The
  // network runs in Mode::kEval (BatchNorm's running statistics).
  nn::Model::ConstView forward(const Eigen::Ref<const Eigen::MatrixXf>& obs) { return net_->forward(obs, nn::Mode::kEval); }
  // The deterministic normalised actions (action_dim x n) for a batch of observations,
  // valid until the next call. Allocation-free.
  nn::Model::ConstView deterministic(const Eigen::Ref<const Eigen::MatrixXf>& obs);

  // Deterministic action in environment units (allocation-free).
  void act(std::span<const float> obs, std::span<float> action) override;

 private:
  NetworkPolicy(std::unique_ptr<nn::Model> net, nn::ImageShape input, const Space& action_space, int max_batch,
                PolicyHead head);

  PolicyHead head_;
  nn::ImageShape input_shape_;
  std::unique_ptr<nn::Model> net_;
  Space action_space_;
  Eigen::MatrixXf obs_;      // obs_dim x 1
  Eigen::MatrixXf actions_;  // action_dim x max_batch: deterministic()'s, for heads other than kTanh
};

}  // namespace polyak
