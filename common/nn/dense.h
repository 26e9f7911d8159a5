// A fully connected layer, y = W x + b, over (features x batch) activations, with its
// parameters in a network's flat buffers (common/nn/layer.h). The MLP (common/nn/mlp.h)
// fuses a stack of these with their activations; this one stands alone in a network of
// mixed layers (common/nn/network.h). Allocates only in the constructor.
#pragma once

#include <Eigen/Core>

#include <optional>
#include <span>

#include "common/nn/aligned_buffer.h"
#include "common/nn/gemm.h"
#include "common/nn/layer.h"
#include "common/rng.h"

namespace polyak::nn {

template <typename Scalar>
class BasicDense {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using ConstView = Eigen::Map<const Matrix>;

  // Throws std::invalid_argument for sizes or max_batch below 1.
  BasicDense(int in, int out, int max_batch);

  int input_size() const { return in_; }
  int output_size() const { return out_; }
  int num_params() const { return out_ * in_ + out_; }  // W (out x in, column-major), then b
  int num_state() const { return 0; }

  // W and b uniform in +-bound: 1/sqrt(in) without one (PyTorch's nn.Linear default), the
  // DDPG paper's final-layer bound with one; W in column-major order, then b.
  void init_uniform(std::span<Scalar> values, Rng& rng, std::optional<double> bound = std::nullopt) const;

  // x: (in x batch), batch in [1, max_batch]; kept for the backward pass. The mode changes nothing.
  ConstView forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> x, Mode mode = Mode::kTrain);
  // dy: (out x batch of the last forward). Returns dL/dx; with ParamGrads::kCompute also
  // overwrites p.grads with dL/dW, dL/db. std::logic_error before any forward.
  ConstView backward_input(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy,
                           ParamGrads param_grads = ParamGrads::kCompute);
  // Overwrites p.grads with dL/dW, dL/db and computes no dL/dx: a network's first layer,
  // whose input gradient nobody reads (common/nn/network.h, backward).
  void backward_params(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy);

 private:
  void check_backward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy) const;
  void weight_grads(const LayerParams<Scalar>& p);  // from dy_

  int in_, out_, max_batch_;
  int batch_ = 0;
  AlignedBuffer<Scalar> x_, y_, dy_, dx_;
  GemmBlocking forward_gemm_, weight_grad_gemm_, input_grad_gemm_;
  GemmWorkspace<Scalar> workspace_;
};

using Dense = BasicDense<float>;

extern template class BasicDense<float>;
extern template class BasicDense<double>;

}  // namespace polyak::nn
