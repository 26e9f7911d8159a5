#include "common/nn/critic_model.h"

#include <algorithm>
#include <stdexcept>
#include <string>

#include "common/nn/aligned_buffer.h"
#include "common/nn/joined_network.h"
#include "common/nn/mlp.h"

namespace polyak::nn {
namespace {

using Eigen::Index;

// An MLP over the concatenation [s; a].
class MlpCritic final : public CriticModel {
 public:
  MlpCritic(int obs, int action, const std::vector<int>& hidden, int outputs, int max_batch)
      : obs_(obs), action_(action), net_(sizes(obs + action, hidden, outputs), Activation::kRelu, Activation::kIdentity, max_batch),
        in_(obs + action, max_batch) {}

  std::unique_ptr<CriticModel> clone() const override { return std::make_unique<MlpCritic>(*this); }
  int observation_size() const override { return obs_; }
  int action_size() const override { return action_; }
  int output_size() const override { return net_.output_size(); }
  int max_batch() const override { return net_.max_batch(); }
  std::span<float> params() override { return net_.params(); }
  std::span<const float> params() const override { return net_.params(); }
  std::span<float> grads() override { return net_.grads(); }
  std::span<const float> grads() const override { return net_.grads(); }
  std::span<float> state() override { return {}; }
  std::span<const float> state() const override { return {}; }
  std::vector<TensorInfo> tensors() const override { return net_.tensors(); }
  std::string describe() const override { return "critic " + net_.describe() + " over [observation; action]"; }
  void init(Rng& rng, std::optional<double> final_layer_bound) override { net_.init(rng, final_layer_bound); }

  ConstView forward(Eigen::Ref<const Matrix> obs, Eigen::Ref<const Matrix> action, Mode) override {
    const Index n = obs.cols();
    if (obs.rows() != obs_ || action.rows() != action_ || action.cols() != n || n < 1 || n > in_.cols()) {
      throw std::invalid_argument("critic forward: obs " + std::to_string(obs.rows()) + "x" + std::to_string(n) + " and action " +
                                  std::to_string(action.rows()) + "x" + std::to_string(action.cols()) + ", expected " +
                                  std::to_string(obs_) + " and " + std::to_string(action_) + " rows and the same batch in [1, " +
                                  std::to_string(in_.cols()) + "]");
    }
    in_.topLeftCorner(obs_, n) = obs;
    in_.bottomLeftCorner(action_, n) = action;
    return net_.forward(in_.leftCols(n));
  }
  void backward(Eigen::Ref<const Matrix> dy) override { net_.backward(dy); }
  ActionGrad backward_action(Eigen::Ref<const Matrix> dy, ParamGrads param_grads) override {
    const auto d = net_.backward_input(dy, param_grads);
    return ActionGrad(d.data() + obs_, action_, d.cols(), Eigen::OuterStride<>(d.rows()));
  }
  ActionGrad backward_observation(Eigen::Ref<const Matrix> dy) override {
    const auto d = net_.backward_input(dy, ParamGrads::kCompute);
    return ActionGrad(d.data(), obs_, d.cols(), Eigen::OuterStride<>(d.rows()));
  }

 private:
  static std::vector<int> sizes(int in, const std::vector<int>& hidden, int out) {
    std::vector<int> s{in};
    s.insert(s.end(), hidden.begin(), hidden.end());
    s.push_back(out);
    return s;
  }

  int obs_, action_;
  Mlp net_;
  Eigen::MatrixXf in_;  // (obs + action) x max_batch
};

// Observation and action branches joined into a joint chain, with its own buffers.
class JoinedCritic final : public OwnedBuffers<CriticModel> {
 public:
  JoinedCritic(ImageShape observation, int action, const CriticSpec& spec, int max_batch)
      : JoinedCritic(spec, JoinedNetwork(observation, spec.observation, action, spec.action, spec.joint, max_batch),
                     max_batch) {}
  JoinedCritic(const JoinedCritic&) = default;

  std::unique_ptr<CriticModel> clone() const override { return std::make_unique<JoinedCritic>(*this); }
  int observation_size() const override { return net_.observation_size(); }
  int action_size() const override { return net_.action_size(); }
  int output_size() const override { return net_.output_size(); }
  int max_batch() const override { return max_batch_; }
  std::vector<TensorInfo> tensors() const override { return net_.tensors(); }
  std::string describe() const override {
    auto list = [](const std::vector<LayerSpec>& layers) {
      std::string text;
      for (const LayerSpec& s : layers) text += (text.empty() ? "" : ", ") + nn::describe(s);
      return "[" + text + "]";
    };
    return "critic: observation " + list(spec_.observation) + ", action " + list(spec_.action) + ", joint " + list(spec_.joint);
  }
  void init(Rng& rng, std::optional<double> final_layer_bound) override {
    net_.init_default(params_.span(), state_.span(), rng, final_layer_bound);
  }

  ConstView forward(Eigen::Ref<const Matrix> obs, Eigen::Ref<const Matrix> action, Mode mode) override {
    return net_.forward(view(), obs, action, mode);
  }
  void backward(Eigen::Ref<const Matrix> dy) override { net_.backward(view(), dy); }
  ActionGrad backward_action(Eigen::Ref<const Matrix> dy, ParamGrads param_grads) override {
    const auto d = net_.backward_input(view(), dy, param_grads);
    return ActionGrad(d.data(), d.rows(), d.cols(), Eigen::OuterStride<>(d.rows()));
  }
  ActionGrad backward_observation(Eigen::Ref<const Matrix> dy) override {
    (void)net_.backward_input(view(), dy, ParamGrads::kCompute);
    const auto d = net_.observation_grad();
    return ActionGrad(d.data(), d.rows(), d.cols(), Eigen::OuterStride<>(d.rows()));
  }

 private:
  JoinedCritic(const CriticSpec& spec, JoinedNetwork net, int max_batch)
      : OwnedBuffers(net.num_params(), net.num_state()), spec_(spec), net_(std::move(net)), max_batch_(max_batch) {}

  CriticSpec spec_;
  JoinedNetwork net_;
  int max_batch_;
};

bool has_output_layer(const std::vector<LayerSpec>& layers) {
  return std::ranges::any_of(layers, [](const LayerSpec& s) {
    return s.kind == LayerSpec::Kind::kDense && s.size == LayerSpec::kOutputUnits;
  });
}

}  // namespace

std::unique_ptr<CriticModel> make_critic(const CriticSpec& spec, ImageShape observation, int action_size, int outputs,
                                         int max_batch) {
  if (spec.joint.empty()) {
    if (!spec.observation.empty() || !spec.action.empty()) {
      throw std::invalid_argument("critic: observation or action layers without joint layers (the joint chain ends in dense(out))");
    }
    return std::make_unique<MlpCritic>(observation.size(), action_size, spec.hidden, outputs, max_batch);
  }
  if (has_output_layer(spec.observation) || has_output_layer(spec.action)) {
    throw std::invalid_argument("critic: dense(out) belongs in the joint layers, not in a branch");
  }
  CriticSpec resolved = spec;
  resolved.joint = with_output_size(spec.joint, outputs);
  auto critic = std::make_unique<JoinedCritic>(observation, action_size, resolved, max_batch);
  const LayerSpec::Kind last = resolved.joint.back().kind;
  if (critic->output_size() != outputs) {
    throw std::invalid_argument("critic: the joint layers make " + std::to_string(critic->output_size()) + " values, it needs " +
                                std::to_string(outputs) + " (end in dense(out))");
  }
  if (last == LayerSpec::Kind::kTanh || last == LayerSpec::Kind::kRelu) {
    throw std::invalid_argument("critic: its output is read raw: the joint layers must not end in an activation");
  }
  return critic;
}

}  // namespace polyak::nn
