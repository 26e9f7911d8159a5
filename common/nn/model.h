// The networks algorithms train, checkpoints store and actors run, behind one interface
// whatever they are made of: an MLP (common/nn/mlp.h: the fast path for vector
// observations) or a chain of layers (common/nn/network.h: convolutions over images,
// batch and layer normalisation). An actor, a policy or a Q network is a Model, one input
// to one output; a critic Q(s, a) is a CriticModel, an observation and an action to its
// output (common/nn/critic_model.h).
//
// A model owns its parameters, their gradients and its state (statistics it keeps but does
// not train: BatchNorm's running mean and variance), each one flat buffer, so that Adam,
// Polyak averaging and the divergence guard see one span each, and names the blocks of
// those buffers as tensors for checkpoints and the weights protocol (common/nn/tensor_io.h).
//
// Mode. The learner runs its online networks in Mode::kTrain (BatchNorm normalises by the
// batch and moves its running statistics), its target networks, the actors and evaluation
// in Mode::kEval (the running statistics). A model without such layers ignores the mode.
#pragma once

#include <Eigen/Core>

#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "common/nn/aligned_buffer.h"
#include "common/nn/layer.h"
#include "common/nn/network.h"
#include "common/rng.h"

namespace polyak::nn {

// What a model is built from: an MLP of `hidden` sizes with ReLU between its layers, or,
// when `layers` is not empty, that chain (common/nn/network.h), whose dense(out) layers take
// the output size the algorithm needs.
struct ModelSpec {
  std::vector<int> hidden;
  std::vector<LayerSpec> layers;
};

// What every model has: parameters, gradients, state, and their names.
template <typename Scalar>
class BasicTrainable {
 public:
  virtual ~BasicTrainable() = default;

  virtual std::span<Scalar> params() = 0;
  virtual std::span<const Scalar> params() const = 0;
  virtual std::span<Scalar> grads() = 0;  // written by backward passes that compute them
  virtual std::span<const Scalar> grads() const = 0;
  virtual std::span<Scalar> state() = 0;  // empty without normalisation layers
  virtual std::span<const Scalar> state() const = 0;
  int num_params() const { return static_cast<int>(params().size()); }

  // Every block of params() and state() under its name, each value in exactly one.
  virtual std::vector<TensorInfo> tensors() const = 0;
  // The architecture in words, for messages: "mlp 3-400-300-1 (relu, tanh)", or the layers.
  virtual std::string describe() const = 0;

  // Initialises parameters and state: PyTorch's defaults for every layer (fan-in uniform
  // weights and biases; norms at gamma 1, beta 0, running mean 0 and variance 1), or with a
  // bound b, the last dense layer's W and b uniform in +-b (Lillicrap et al. 2015, §7).
  virtual void init(Rng& rng, std::optional<double> final_layer_bound) = 0;
};

template <typename Scalar>
class BasicModel : public BasicTrainable<Scalar> {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;  // column-major
  using ConstView = Eigen::Map<const Matrix>;

  virtual std::unique_ptr<BasicModel> clone() const = 0;
  virtual int input_size() const = 0;
  virtual int output_size() const = 0;
  virtual int max_batch() const = 0;
  // What it was built from: make_model(spec(), ...) with its input, outputs and output
  // activation makes it again (an MLP: its hidden sizes; a chain: its layers, dense(out)
  // resolved).
  virtual ModelSpec spec() const = 0;

  // x: (input_size x batch), batch in [1, max_batch] (std::invalid_argument otherwise).
  // Returns (output_size x batch), valid until the next forward. Allocates nothing.
  virtual ConstView forward(Eigen::Ref<const Matrix> x, Mode mode) = 0;
  // Back-propagates dy (output_size x batch of the last forward) into grads().
  virtual void backward(Eigen::Ref<const Matrix> dy) = 0;
  // Back-propagates dy and returns dL/dx, valid until the next forward or backward; with
  // ParamGrads::kCompute it also does what backward() does.
  virtual ConstView backward_input(Eigen::Ref<const Matrix> dy, ParamGrads param_grads) = 0;

  // Exchanges parameters and state with `other`, a model of the same architecture
  // (std::invalid_argument otherwise), copying nothing: how an actor swaps in weights
  // decoded beside it.
  virtual void swap_params(BasicModel& other) = 0;
};

using Trainable = BasicTrainable<float>;
using Model = BasicModel<float>;

// A model (Interface: Model or CriticModel) whose parameters, gradients and state are three
// buffers of its own, as the chains of layers keep them (an MLP keeps its own).
template <class Interface>
class OwnedBuffers : public Interface {
 public:
  std::span<float> params() override { return params_.span(); }
  std::span<const float> params() const override { return params_.span(); }
  std::span<float> grads() override { return grads_.span(); }
  std::span<const float> grads() const override { return grads_.span(); }
  std::span<float> state() override { return state_.span(); }
  std::span<const float> state() const override { return state_.span(); }

 protected:
  OwnedBuffers(int params, int state)
      : params_(std::size_t(params)), grads_(std::size_t(params)), state_(std::size_t(state)) {}
  LayerParams<float> view() { return {params_.span(), grads_.span(), state_.span()}; }

  AlignedBuffer<float> params_, grads_, state_;
};

// Target networks follow their online networks: parameters by Polyak averaging,
// theta' <- tau theta + (1 - tau) theta', and state (BatchNorm's running statistics) by
// copying, as Stable-Baselines3's TD3, DDPG and SAC do (polyak_update of batch_norm_stats
// with tau 1.0, stable_baselines3/td3/td3.py). std::invalid_argument for another architecture.
void follow(Trainable& target, const Trainable& online, float tau);
// Copies parameters and state (a target network's start).
void copy_into(Trainable& to, const Trainable& from);

// A model from `input` to `outputs` values. An MLP ends in `output`; a chain must itself
// end in `output` when that is tanh, and in no activation when it is the identity (the
// algorithm reads raw values). Parameters zero: call init(). Throws std::invalid_argument
// naming what does not fit.
std::unique_ptr<Model> make_model(const ModelSpec& spec, ImageShape input, int outputs, Activation output,
                                  int max_batch);
// A chain as it is, its output whatever its layers make (a shared encoder: learner/shared_encoder.h).
std::unique_ptr<Model> make_chain(ImageShape input, const std::vector<LayerSpec>& layers, int max_batch);

}  // namespace polyak::nn
