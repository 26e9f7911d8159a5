// Batch normalisation (Ioffe and Szegedy 2015) over (features x batch) activations.
//
// Features are grouped into `channels`: feature f belongs to channel f % channels, which for
// an image flattened channels-last (common/nn/conv2d.h) is its channel, so one layer serves
// as BatchNorm1d (channels == features, what the CarRacing document puts after its flatten
// and its dense layers) and as BatchNorm2d over feature maps (statistics per channel over
// the batch and every pixel).
//
// Training mode (Mode::kTrain): each channel is normalised by the mean and the biased
// variance of its n values in the batch, y = gamma (x - mean) / sqrt(var + epsilon) + beta,
// and the running statistics move towards the batch's: running_mean <- (1 - momentum)
// running_mean + momentum mean, running_var likewise with the unbiased variance n / (n - 1)
// var (PyTorch's BatchNorm convention, momentum the weight of the new batch; Keras's
// momentum is 1 - this). Inference (Mode::kEval, what actors and evaluations run) uses the
// running statistics instead, and changes nothing. The running statistics start at mean 0,
// variance 1; they are state, not parameters: no gradient, no optimiser, but checkpointed and
// published with the weights.
//
// Parameters: gamma then beta, one per channel (gamma starts at 1, beta at 0: init_default);
// state: the running mean, then the running variance, one per channel. Allocates only in the
// constructor.
#pragma once

#include <Eigen/Core>

#include <span>
#include <vector>

#include "common/nn/aligned_buffer.h"
#include "common/nn/layer.h"

namespace polyak::nn {

struct BatchNormOptions {
  double momentum = 0.1;   // in (0, 1]
  double epsilon = 1e-5;   // > 0 (PyTorch 1e-5, Keras 1e-3)
};

template <typename Scalar>
class BasicBatchNorm {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using ConstView = Eigen::Map<const Matrix>;

  // Throws std::invalid_argument naming the bad value: features or channels below 1, features
  // not a multiple of channels, momentum outside (0, 1], epsilon not > 0, max_batch < 1.
  BasicBatchNorm(int features, int channels, BatchNormOptions options, int max_batch);

  int features() const { return features_; }
  int channels() const { return channels_; }
  const BatchNormOptions& options() const { return opt_; }
  int num_params() const { return 2 * channels_; }
  int num_state() const { return 2 * channels_; }

  // gamma 1, beta 0, running mean 0 and variance 1 (PyTorch's and Keras's defaults).
  void init_default(std::span<Scalar> values, std::span<Scalar> state) const;

  // x: (features x batch), batch in [1, max_batch]; in kTrain each channel needs at least 2
  // values (batch x features / channels >= 2). Throws std::invalid_argument otherwise.
  // Returns y (features x batch), valid until the next forward. kTrain moves p.state.
  ConstView forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> x, Mode mode);
  // dy: (features x batch of the last forward). Returns dL/dx through the mode of that
  // forward (in kTrain through the batch statistics too); with ParamGrads::kCompute
  // overwrites p.grads with dL/dgamma, dL/dbeta. std::logic_error before any forward.
  ConstView backward_input(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy,
                           ParamGrads param_grads = ParamGrads::kCompute);

 private:
  int features_, channels_;
  BatchNormOptions opt_;
  int max_batch_;
  int batch_ = 0;
  Mode mode_ = Mode::kEval;
  AlignedBuffer<Scalar> xhat_;        // (x - mean) / sqrt(var + epsilon) of the last forward
  AlignedBuffer<Scalar> y_, dx_;      // features x max_batch
  std::vector<double> inv_std_;     // per channel, of the last forward
  std::vector<double> sum_, sum2_;  // per channel, scratch
};

using BatchNorm = BasicBatchNorm<float>;

extern template class BasicBatchNorm<float>;
extern template class BasicBatchNorm<double>;

}  // namespace polyak::nn
