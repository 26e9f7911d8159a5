// Layer normalisation (Ba, Kiros and Hinton 2016) over (features x batch) activations: each
// sample normalised by the mean and biased variance of its own features, then scaled and
// shifted per feature, y = gamma (x - mean) / sqrt(var + epsilon) + beta (PyTorch's LayerNorm
// over the last dimension with elementwise_affine; DrQ-v2 puts one after its encoder's linear
// layer). The same in training and inference. Parameters: gamma then beta, one per feature
// (1 and 0 from init_default). Allocates only in the constructor.
#pragma once

#include <Eigen/Core>

#include <span>
#include <vector>

#include "common/nn/aligned_buffer.h"
#include "common/nn/layer.h"

namespace polyak::nn {

template <typename Scalar>
class BasicLayerNorm {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using ConstView = Eigen::Map<const Matrix>;

  // Throws std::invalid_argument for features < 2, epsilon not > 0 or max_batch < 1.
  BasicLayerNorm(int features, double epsilon, int max_batch);

  int features() const { return features_; }
  double epsilon() const { return epsilon_; }
  int num_params() const { return 2 * features_; }  // gamma, then beta
  int num_state() const { return 0; }
  void init_default(std::span<Scalar> values) const;  // gamma 1, beta 0

  // x: (features x batch), batch in [1, max_batch] (std::invalid_argument otherwise). The mode
  // changes nothing.
  ConstView forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> x, Mode mode = Mode::kTrain);
  // dy: (features x batch of the last forward); returns dL/dx, with ParamGrads::kCompute also
  // overwrites p.grads. std::logic_error before any forward.
  ConstView backward_input(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy,
                           ParamGrads param_grads = ParamGrads::kCompute);

 private:
  int features_;
  double epsilon_;
  int max_batch_;
  int batch_ = 0;
  AlignedBuffer<Scalar> xhat_, y_, dx_;  // features x max_batch
  std::vector<double> inv_std_;          // per sample of the last forward
};

using LayerNorm = BasicLayerNorm<float>;

extern template class BasicLayerNorm<float>;
extern template class BasicLayerNorm<double>;

}  // namespace polyak::nn
