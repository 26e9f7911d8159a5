#include "common/nn/joined_network.h"

#include <algorithm>
#include <stdexcept>
#include <string>

namespace polyak::nn {
namespace {

using Eigen::Index;

template <typename Scalar>
std::optional<BasicNetwork<Scalar>> make_branch(ImageShape input, const std::vector<LayerSpec>& layers, int max_batch,
                                                const char* name) {
  if (layers.empty()) return std::nullopt;
  try {
    return BasicNetwork<Scalar>(input, layers, max_batch);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string(name) + " branch: " + e.what());
  }
}

template <typename Scalar>
int output_of(const std::optional<BasicNetwork<Scalar>>& branch, int input_size) {
  return branch ? branch->output_size() : input_size;
}

template <typename Scalar>
BasicNetwork<Scalar> make_joint(int rows, const std::vector<LayerSpec>& layers, int max_batch) {
  try {
    return BasicNetwork<Scalar>({1, 1, rows}, layers, max_batch);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("joint: ") + e.what());
  }
}

// Rows [first, first + rows) of every column of `to` (leading dimension ld) from `from`.
template <typename Scalar>
void put_rows(const Scalar* from, Index from_ld, Index rows, Index cols, Scalar* to, Index ld, Index first) {
  for (Index j = 0; j < cols; ++j) std::copy_n(from + j * from_ld, rows, to + j * ld + first);
}

}  // namespace

template <typename Scalar>
BasicJoinedNetwork<Scalar>::BasicJoinedNetwork(ImageShape observation, const std::vector<LayerSpec>& observation_layers,
                                               int action_size, const std::vector<LayerSpec>& action_layers,
                                               const std::vector<LayerSpec>& joint_layers, int max_batch)
    : observation_(observation), action_size_(action_size), max_batch_(max_batch),
      obs_branch_(make_branch<Scalar>(observation, observation_layers, max_batch, "observation")),
      action_branch_(make_branch<Scalar>({1, 1, action_size}, action_layers, max_batch, "action")),
      joint_(make_joint<Scalar>(output_of(obs_branch_, observation.size()) + output_of(action_branch_, action_size),
                                joint_layers, max_batch)),
      obs_out_(output_of(obs_branch_, observation.size())), action_out_(output_of(action_branch_, action_size)) {
  if (observation.size() < 1 || action_size < 1) throw std::invalid_argument("JoinedNetwork: an empty input");
  const auto b = static_cast<std::size_t>(max_batch);
  joined_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(obs_out_ + action_out_) * b);
  obs_grad_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(observation.size()) * b);
  action_grad_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(action_size) * b);
}

template <typename Scalar>
int BasicJoinedNetwork<Scalar>::num_params() const {
  return (obs_branch_ ? obs_branch_->num_params() : 0) + (action_branch_ ? action_branch_->num_params() : 0) +
         joint_.num_params();
}

template <typename Scalar>
int BasicJoinedNetwork<Scalar>::num_state() const {
  return (obs_branch_ ? obs_branch_->num_state() : 0) + (action_branch_ ? action_branch_->num_state() : 0) +
         joint_.num_state();
}

template <typename Scalar>
typename BasicJoinedNetwork<Scalar>::Parts BasicJoinedNetwork<Scalar>::parts(const LayerParams<Scalar>& p) const {
  check_sizes("JoinedNetwork", p.values.size(), std::size_t(num_params()), p.state.size(), std::size_t(num_state()));
  std::size_t v = 0, s = 0;
  auto next = [&](int params, int state) {
    LayerParams<Scalar> part{p.values.subspan(v, std::size_t(params)),
                             p.grads.empty() ? p.grads : p.grads.subspan(v, std::size_t(params)),
                             p.state.subspan(s, std::size_t(state))};
    v += std::size_t(params);
    s += std::size_t(state);
    return part;
  };
  Parts out;
  out.obs = obs_branch_ ? next(obs_branch_->num_params(), obs_branch_->num_state()) : next(0, 0);
  out.action = action_branch_ ? next(action_branch_->num_params(), action_branch_->num_state()) : next(0, 0);
  out.joint = next(joint_.num_params(), joint_.num_state());
  return out;
}

template <typename Scalar>
void BasicJoinedNetwork<Scalar>::init_default(std::span<Scalar> values, std::span<Scalar> state, Rng& rng,
                                              std::optional<double> final_layer_bound) const {
  check_sizes("JoinedNetwork", values.size(), std::size_t(num_params()), state.size(), std::size_t(num_state()));
  const std::size_t obs_params = obs_branch_ ? std::size_t(obs_branch_->num_params()) : 0;
  const std::size_t obs_state = obs_branch_ ? std::size_t(obs_branch_->num_state()) : 0;
  const std::size_t action_params = action_branch_ ? std::size_t(action_branch_->num_params()) : 0;
  const std::size_t action_state = action_branch_ ? std::size_t(action_branch_->num_state()) : 0;
  if (obs_branch_) obs_branch_->init_default(values.first(obs_params), state.first(obs_state), rng);
  if (action_branch_) {
    action_branch_->init_default(values.subspan(obs_params, action_params), state.subspan(obs_state, action_state), rng);
  }
  joint_.init_default(values.subspan(obs_params + action_params), state.subspan(obs_state + action_state), rng,
                      final_layer_bound);
}

template <typename Scalar>
std::vector<TensorInfo> BasicJoinedNetwork<Scalar>::tensors() const {
  std::vector<TensorInfo> out;
  std::size_t params = 0, state = 0;
  auto add = [&](const BasicNetwork<Scalar>& chain, const char* prefix) {
    for (TensorInfo t : chain.tensors(prefix)) {
      t.offset += t.state ? state : params;
      out.push_back(std::move(t));
    }
    params += std::size_t(chain.num_params());
    state += std::size_t(chain.num_state());
  };
  if (obs_branch_) add(*obs_branch_, "observation.");
  if (action_branch_) add(*action_branch_, "action.");
  add(joint_, "joint.");
  return out;
}

template <typename Scalar>
typename BasicJoinedNetwork<Scalar>::ConstView BasicJoinedNetwork<Scalar>::forward(const LayerParams<Scalar>& p,
                                                                                   Eigen::Ref<const Matrix> obs,
                                                                                   Eigen::Ref<const Matrix> action, Mode mode) {
  const Parts parts_of = parts(p);
  if (obs.rows() != observation_size() || action.rows() != action_size_ || obs.cols() != action.cols() || obs.cols() < 1 ||
      obs.cols() > max_batch_) {
    throw std::invalid_argument("JoinedNetwork::forward: obs " + std::to_string(obs.rows()) + "x" + std::to_string(obs.cols()) +
                                " and action " + std::to_string(action.rows()) + "x" + std::to_string(action.cols()) +
                                ", expected " + std::to_string(observation_size()) + " and " + std::to_string(action_size_) +
                                " rows and the same batch in [1, " + std::to_string(max_batch_) + "]");
  }
  batch_ = static_cast<int>(obs.cols());
  const Index ld = obs_out_ + action_out_;
  if (obs_branch_) {
    const ConstView y = obs_branch_->forward(parts_of.obs, obs, mode);
    put_rows(y.data(), y.rows(), y.rows(), batch_, joined_.data(), ld, 0);
  } else {
    put_rows(obs.data(), obs.outerStride(), obs.rows(), batch_, joined_.data(), ld, 0);
  }
  if (action_branch_) {
    const ConstView y = action_branch_->forward(parts_of.action, action, mode);
    put_rows(y.data(), y.rows(), y.rows(), batch_, joined_.data(), ld, obs_out_);
  } else {
    put_rows(action.data(), action.outerStride(), action.rows(), batch_, joined_.data(), ld, obs_out_);
  }
  return joint_.forward(parts_of.joint, ConstView(joined_.data(), ld, batch_), mode);
}

template <typename Scalar>
typename BasicJoinedNetwork<Scalar>::ConstView BasicJoinedNetwork<Scalar>::backward_input(const LayerParams<Scalar>& p,
                                                                                          Eigen::Ref<const Matrix> dy,
                                                                                          ParamGrads param_grads) {
  if (batch_ == 0) throw std::logic_error("JoinedNetwork::backward_input before any forward");
  const Parts parts_of = parts(p);
  const ConstView g = joint_.backward_input(parts_of.joint, dy, param_grads);  // (obs_out + action_out) x batch
  const Index ld = g.rows();
  using Strided = Eigen::Map<const Matrix, 0, Eigen::OuterStride<>>;
  const Strided g_obs(g.data(), obs_out_, batch_, Eigen::OuterStride<>(ld));
  const Strided g_action(g.data() + obs_out_, action_out_, batch_, Eigen::OuterStride<>(ld));
  if (obs_branch_) {
    // Without parameter gradients only dL/d(action) is wanted (TD3's and DDPG's actor
    // update): the observation branch is not back-propagated at all, a whole backward pass
    // through its layers (a convolutional trunk) saved.
    obs_grad_data_ = param_grads == ParamGrads::kSkip ? nullptr
                                                      : obs_branch_->backward_input(parts_of.obs, g_obs, param_grads).data();
  } else {
    put_rows(g.data(), ld, Index(obs_out_), batch_, obs_grad_.data(), Index(obs_out_), 0);
    obs_grad_data_ = obs_grad_.data();
  }
  if (action_branch_) {
    action_grad_data_ = action_branch_->backward_input(parts_of.action, g_action, param_grads).data();
  } else {
    put_rows(g.data() + obs_out_, ld, Index(action_out_), batch_, action_grad_.data(), Index(action_out_), 0);
    action_grad_data_ = action_grad_.data();
  }
  return ConstView(action_grad_data_, action_size_, batch_);
}

template <typename Scalar>
void BasicJoinedNetwork<Scalar>::backward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy) {
  if (batch_ == 0) throw std::logic_error("JoinedNetwork::backward before any forward");
  const Parts parts_of = parts(p);
  obs_grad_data_ = action_grad_data_ = nullptr;
  if (!obs_branch_ && !action_branch_) {
    joint_.backward(parts_of.joint, dy);
    return;
  }
  const ConstView g = joint_.backward_input(parts_of.joint, dy, ParamGrads::kCompute);
  const Index ld = g.rows();
  using Strided = Eigen::Map<const Matrix, 0, Eigen::OuterStride<>>;
  if (obs_branch_) obs_branch_->backward(parts_of.obs, Strided(g.data(), obs_out_, batch_, Eigen::OuterStride<>(ld)));
  if (action_branch_) {
    action_branch_->backward(parts_of.action, Strided(g.data() + obs_out_, action_out_, batch_, Eigen::OuterStride<>(ld)));
  }
}

template <typename Scalar>
typename BasicJoinedNetwork<Scalar>::ConstView BasicJoinedNetwork<Scalar>::observation_grad() const {
  if (obs_grad_data_ == nullptr) {
    throw std::logic_error("JoinedNetwork::observation_grad before a backward pass that computes it (ParamGrads::kCompute "
                           "with an observation branch)");
  }
  return ConstView(obs_grad_data_, observation_size(), batch_);
}

template class BasicJoinedNetwork<float>;
template class BasicJoinedNetwork<double>;

}  // namespace polyak::nn
