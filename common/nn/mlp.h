// A multilayer perceptron for actors and critics: affine layers with one activation for the
// hidden layers and one for the output, trained by explicit backward passes.
//
// Layout. Activations are column-major Eigen matrices with one column per sample, i.e.
// (features x batch). All parameters live in one flat 64-byte-aligned buffer, per layer the
// weight W (out x in, column-major) and then the bias b (out); the gradients live in a second
// buffer with the same layout. Optimisers, Polyak averaging and serialisation work on these
// flat spans; weight()/bias() are views into them.
//
// Cost. Everything forward() and backward() touch is allocated by the constructor, for
// batches up to max_batch: neither allocates (tests/common/nn/no_allocation_test.cpp).
// The products run on gemm.h's kernels with buffers allocated here.
//
// A value: copying a network (e.g. to make a target network) copies parameters, gradients
// and workspace. Not thread-safe: one thread uses a network at a time.
#pragma once

#include <Eigen/Core>

#include <memory>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "common/nn/aligned_buffer.h"
#include "common/nn/gemm.h"
#include "common/nn/model.h"
#include "common/rng.h"

namespace polyak::nn {

template <typename Scalar>
class BasicMlp final : public BasicModel<Scalar> {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;  // column-major
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  // A read-only view of a (features x batch) block of the network's workspace.
  using ConstView = Eigen::Map<const Matrix>;

  // `sizes` is {input, hidden..., output}, at least two entries, all positive; `max_batch`
  // bounds the batch of every forward pass. Throws std::invalid_argument otherwise.
  // Parameters start at zero: call init_ddpg() or init_default().
  BasicMlp(std::vector<int> sizes, Activation hidden, Activation output, int max_batch);

  int input_size() const override { return sizes_.front(); }
  int output_size() const override { return sizes_.back(); }
  int num_layers() const { return static_cast<int>(layers_.size()); }  // affine layers
  int num_params() const { return static_cast<int>(params_.size()); }
  int max_batch() const override { return max_batch_; }
  std::vector<int> layer_sizes() const { return sizes_; }  // {input, hidden..., output}
  Activation hidden_activation() const { return hidden_; }
  Activation output_activation() const { return output_; }

  std::span<Scalar> params() override { return params_.span(); }
  std::span<const Scalar> params() const override { return params_.span(); }
  // Exchanges the parameters with `other`, a network of the same sizes and activations (
  // std::invalid_argument otherwise), without copying them: how an actor swaps in weights
  // decoded beside it (actor/actor_loop.cpp).
  void swap_params(BasicMlp& other);
  void swap_params(BasicModel<Scalar>& other) override;

  std::span<Scalar> grads() override { return grads_.span(); }
  std::span<const Scalar> grads() const override { return grads_.span(); }
  // An MLP keeps no state.
  std::span<Scalar> state() override { return {}; }
  std::span<const Scalar> state() const override { return {}; }
  // "<l>.weight" (out x in) and "<l>.bias" (out) per affine layer l.
  std::vector<TensorInfo> tensors() const override;
  std::string describe() const override;
  ModelSpec spec() const override { return {std::vector<int>(sizes_.begin() + 1, sizes_.end() - 1), {}}; }
  std::unique_ptr<BasicModel<Scalar>> clone() const override { return std::make_unique<BasicMlp>(*this); }

  // Views into params() and grads() for layer in [0, num_layers()), std::out_of_range
  // otherwise. weight(l) is (out x in), bias(l) is (out).
  Eigen::Map<Matrix> weight(int layer);
  Eigen::Map<const Matrix> weight(int layer) const;
  Eigen::Map<Vector> bias(int layer);
  Eigen::Map<const Vector> bias(int layer) const;
  Eigen::Map<Matrix> weight_grad(int layer);
  Eigen::Map<const Matrix> weight_grad(int layer) const;
  Eigen::Map<Vector> bias_grad(int layer);
  Eigen::Map<const Vector> bias_grad(int layer) const;

  // Lillicrap et al. 2015, "Continuous control with deep reinforcement learning",
  // supplementary section 7: hidden layers' W and b ~ U[-1/sqrt(fan_in), 1/sqrt(fan_in)], the
  // final layer's W and b ~ U[-final_layer_scale, final_layer_scale] (3e-3 in the paper for
  // low-dimensional inputs). Draws layer by layer, W in column-major order, then b.
  void init_ddpg(Rng& rng, Scalar final_layer_scale = Scalar(3e-3));
  // PyTorch's nn.Linear default (torch/nn/modules/linear.py, reset_parameters):
  // kaiming_uniform_(W, a=sqrt(5)) has bound sqrt(6 / ((1 + a^2) fan_in)) = 1/sqrt(fan_in),
  // and b ~ U[-1/sqrt(fan_in), 1/sqrt(fan_in)]; all layers alike. Same drawing order.
  void init_default(Rng& rng);
  // init_ddpg(rng, *final_layer_bound) with a bound, init_default(rng) without.
  void init(Rng& rng, std::optional<double> final_layer_bound) override;

  // Runs the network on x (input_size x batch, batch in [1, max_batch]; std::invalid_argument
  // otherwise) and keeps what backward needs. Returns the output (output_size x batch), valid
  // until the next forward on this network. x is copied, so it may change afterwards.
  // x binds without a copy to a Matrix, a Map or a block with contiguous columns (e.g.
  // topRows, middleCols); other expressions are evaluated into a heap temporary by Eigen::Ref.
  ConstView forward(Eigen::Ref<const Matrix> x);
  // The same: an MLP has no layer that the mode changes.
  ConstView forward(Eigen::Ref<const Matrix> x, Mode) override { return forward(x); }
  // The output of the last forward (empty before the first).
  ConstView output() const;
  // The batch of the last forward (0 before the first).
  int batch() const { return batch_; }

  // Back-propagates dy = dL/dy (output_size x batch of the last forward) and overwrites
  // grads() with dL/dparams. Throws std::logic_error before any forward and
  // std::invalid_argument if dy has the wrong shape. dy is consumed before anything is
  // written, so it may be a view returned by this network.
  void backward(Eigen::Ref<const Matrix> dy) override;
  // Back-propagates dy and returns dL/dx (input_size x batch), valid until the next forward
  // or backward on this network. With ParamGrads::kSkip grads() is left untouched and the
  // weight-gradient GEMMs are not run; with kCompute it also does what backward() does.
  ConstView backward_input(Eigen::Ref<const Matrix> dy,
                           ParamGrads param_grads = ParamGrads::kSkip) override;

 private:
  struct Layer {
    int in = 0;
    int out = 0;
    Activation activation = Activation::kIdentity;
    Eigen::Index weight_offset = 0;  // into params_ and grads_
    Eigen::Index bias_offset = 0;
    int ld = 0;  // leading dimension of its output and delta: out, padded for hidden layers
    GemmBlocking forward_gemm;      // y = W x          (out x batch, depth in)
    GemmBlocking weight_grad_gemm;  // dW = g x^T       (out x in, depth batch)
    GemmBlocking input_grad_gemm;   // dx = W^T g       (in x batch, depth out)
  };

  // Every W and b uniform in +-1/sqrt(fan_in), the final layer in +-final_bound if given.
  void fill_uniform(Rng& rng, std::optional<double> final_bound);
  const Layer& layer_at(int layer) const;
  void check_dy(const Eigen::Ref<const Matrix>& dy) const;
  // The shared backward pass; writes dL/dx into input_grad_ when `input_grad`.
  void backpropagate(const Eigen::Ref<const Matrix>& dy, ParamGrads param_grads,
                     bool input_grad);

  std::vector<int> sizes_;
  Activation hidden_;
  Activation output_;
  int max_batch_;
  std::vector<Layer> layers_;
  AlignedBuffer<Scalar> params_;
  AlignedBuffer<Scalar> grads_;

  // Workspace, each (rows x max_batch), column-major; a hidden layer's output and delta have
  // the leading dimension Layer::ld (rows padded to whole cache lines), the rest rows.
  int batch_ = 0;
  std::vector<AlignedBuffer<Scalar>> activations_;  // [0] input copy, [l+1] output of layer l
  AlignedBuffer<Scalar> delta_[2];                   // dL/d(pre-activation), ping-pong
  AlignedBuffer<Scalar> input_grad_;                 // dL/dx
  GemmWorkspace<Scalar> gemm_workspace_;
};

extern template class BasicMlp<float>;
extern template class BasicMlp<double>;

// Production networks are float32; BasicMlp<double> exists for tight gradient checks.
using Mlp = BasicMlp<float>;

}  // namespace polyak::nn
