// Two chains joined into a third: a critic Q(s, a) whose observation and action go through
// layers of their own before they meet (the CarRacing document's critic: the image through
// the convolutional trunk and Dense 400/500, the action through BatchNorm and Dense 64, the
// two concatenated into Dense 256, 256, 1). Either branch may be empty (its input then joins
// as it is): an empty action branch joining after the observation's first layer is DDPG's
// critic, which takes the action at its second layer.
//
// Parameters and state lie as the observation branch's, then the action branch's, then the
// joint chain's (each as common/nn/network.h lays out a chain).
#pragma once

#include <Eigen/Core>

#include <optional>
#include <span>
#include <vector>

#include "common/nn/aligned_buffer.h"
#include "common/nn/layer.h"
#include "common/nn/network.h"
#include "common/rng.h"

namespace polyak::nn {

template <typename Scalar>
class BasicJoinedNetwork {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using ConstView = Eigen::Map<const Matrix>;

  // Throws std::invalid_argument as BasicNetwork does, naming the branch.
  BasicJoinedNetwork(ImageShape observation, const std::vector<LayerSpec>& observation_layers, int action_size,
                     const std::vector<LayerSpec>& action_layers, const std::vector<LayerSpec>& joint_layers,
                     int max_batch);

  int observation_size() const { return observation_.size(); }
  int action_size() const { return action_size_; }
  int output_size() const { return joint_.output_size(); }
  int num_params() const;
  int num_state() const;

  // Each chain's default (BasicNetwork::init_default), the bound on the joint chain's last
  // dense layer.
  void init_default(std::span<Scalar> values, std::span<Scalar> state, Rng& rng,
                    std::optional<double> final_layer_bound = std::nullopt) const;
  // The chains' tensors, named "observation.<layer>...", "action.<layer>..." and
  // "joint.<layer>..." (BasicNetwork::tensors), offsets from the start of the whole.
  std::vector<TensorInfo> tensors() const;

  // obs: (observation size x batch), action: (action size x batch). Returns the joint
  // chain's output, valid until the next forward.
  ConstView forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> obs, Eigen::Ref<const Matrix> action, Mode mode);
  // dy: (output size x batch of the last forward). Back-propagates through all three and
  // returns dL/d(action) (the actor's update needs it); dL/d(obs) is observation_grad()
  // after it. With ParamGrads::kCompute overwrites p.grads; with kSkip the observation
  // branch is left out (only dL/d(action) is computed, and observation_grad() throws).
  ConstView backward_input(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy,
                           ParamGrads param_grads = ParamGrads::kCompute);
  ConstView observation_grad() const;
  // dy as above; overwrites p.grads and computes neither dL/d(obs) nor dL/d(action)
  // (BasicNetwork::backward in each branch: the critic's own update).
  void backward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy);

 private:
  struct Parts {
    LayerParams<Scalar> obs, action, joint;
  };
  Parts parts(const LayerParams<Scalar>& p) const;

  ImageShape observation_;
  int action_size_, max_batch_;
  std::optional<BasicNetwork<Scalar>> obs_branch_, action_branch_;  // none: the input joins as it is
  BasicNetwork<Scalar> joint_;
  int obs_out_, action_out_;  // rows each branch gives the join
  int batch_ = 0;
  AlignedBuffer<Scalar> joined_;       // (obs_out + action_out) x max_batch
  AlignedBuffer<Scalar> obs_grad_;     // observation size x max_batch, when the branch is empty
  AlignedBuffer<Scalar> action_grad_;  // action size x max_batch, when the branch is empty
  const Scalar* obs_grad_data_ = nullptr;
  const Scalar* action_grad_data_ = nullptr;
};

using JoinedNetwork = BasicJoinedNetwork<float>;

extern template class BasicJoinedNetwork<float>;
extern template class BasicJoinedNetwork<double>;

}  // namespace polyak::nn
