#include "common/nn/batch_norm.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::nn {

using Eigen::Index;

template <typename Scalar>
BasicBatchNorm<Scalar>::BasicBatchNorm(int features, int channels, BatchNormOptions options, int max_batch)
    : features_(features), channels_(channels), opt_(options), max_batch_(max_batch) {
  auto refuse = [](const std::string& what) { throw std::invalid_argument("BatchNorm: " + what); };
  if (features < 1 || channels < 1) {
    refuse("features and channels must be >= 1, got " + std::to_string(features) + " and " + std::to_string(channels));
  }
  if (features % channels != 0) {
    refuse(std::to_string(features) + " features are not a whole number of pixels of " + std::to_string(channels) + " channels");
  }
  if (!(options.momentum > 0 && options.momentum <= 1)) refuse("momentum must be in (0, 1], got " + std::to_string(options.momentum));
  if (!(options.epsilon > 0)) refuse("epsilon must be > 0, got " + std::to_string(options.epsilon));
  if (max_batch < 1) refuse("max_batch " + std::to_string(max_batch) + " < 1");
  const auto c = static_cast<std::size_t>(channels);
  const auto n = static_cast<std::size_t>(features) * static_cast<std::size_t>(max_batch);
  xhat_ = AlignedBuffer<Scalar>(n);
  y_ = AlignedBuffer<Scalar>(n);
  dx_ = AlignedBuffer<Scalar>(n);
  inv_std_.assign(c, 0.0);
  sum_.assign(c, 0.0);
  sum2_.assign(c, 0.0);
}

template <typename Scalar>
void BasicBatchNorm<Scalar>::init_default(std::span<Scalar> values, std::span<Scalar> state) const {
  check_sizes("BatchNorm", values.size(), std::size_t(num_params()), state.size(), std::size_t(num_state()));
  std::fill_n(values.data(), channels_, Scalar(1));
  std::fill_n(values.data() + channels_, channels_, Scalar(0));
  std::fill_n(state.data(), channels_, Scalar(0));
  std::fill_n(state.data() + channels_, channels_, Scalar(1));
}

template <typename Scalar>
typename BasicBatchNorm<Scalar>::ConstView BasicBatchNorm<Scalar>::forward(const LayerParams<Scalar>& p,
                                                                           Eigen::Ref<const Matrix> x, Mode mode) {
  check_sizes("BatchNorm", p.values.size(), std::size_t(num_params()), p.state.size(), std::size_t(num_state()));
  const Index batch = x.cols();
  if (x.rows() != features_ || batch < 1 || batch > max_batch_) {
    throw std::invalid_argument("BatchNorm::forward: x is " + std::to_string(x.rows()) + "x" + std::to_string(batch) +
                                ", expected " + std::to_string(features_) + " x [1, " + std::to_string(max_batch_) + "]");
  }
  const int c = channels_;
  const Index n = batch * (features_ / c);  // values per channel
  if (mode == Mode::kTrain && n < 2) {
    throw std::invalid_argument("BatchNorm::forward: training needs at least 2 values per channel, got " + std::to_string(n) +
                                " (a batch of " + std::to_string(batch) + ")");
  }
  batch_ = static_cast<int>(batch);
  mode_ = mode;
  Scalar* mean = p.state.data();
  Scalar* var = p.state.data() + c;
  if (mode == Mode::kTrain) {  // two passes, in double: the mean, then the squares about it
    std::fill_n(sum_.data(), c, 0.0);
    std::fill_n(sum2_.data(), c, 0.0);
    for (Index j = 0; j < batch; ++j) {
      const Scalar* xj = x.data() + j * x.outerStride();
      for (int f = 0; f < features_; ++f) sum_[std::size_t(f % c)] += double(xj[f]);
    }
    for (int k = 0; k < c; ++k) sum_[std::size_t(k)] /= double(n);
    for (Index j = 0; j < batch; ++j) {
      const Scalar* xj = x.data() + j * x.outerStride();
      for (int f = 0; f < features_; ++f) {
        const double d = double(xj[f]) - sum_[std::size_t(f % c)];
        sum2_[std::size_t(f % c)] += d * d;
      }
    }
    for (int k = 0; k < c; ++k) {
      const double batch_var = sum2_[std::size_t(k)] / double(n);
      inv_std_[std::size_t(k)] = 1.0 / std::sqrt(batch_var + opt_.epsilon);
      const double m = opt_.momentum;
      mean[k] = Scalar((1 - m) * double(mean[k]) + m * sum_[std::size_t(k)]);
      var[k] = Scalar((1 - m) * double(var[k]) + m * batch_var * double(n) / double(n - 1));
    }
  } else {
    for (int k = 0; k < c; ++k) {
      sum_[std::size_t(k)] = double(mean[k]);
      inv_std_[std::size_t(k)] = 1.0 / std::sqrt(double(var[k]) + opt_.epsilon);
    }
  }
  const Scalar* gamma = p.values.data();
  const Scalar* beta = p.values.data() + c;
  for (Index j = 0; j < batch; ++j) {
    const Scalar* xj = x.data() + j * x.outerStride();
    Scalar* hj = xhat_.data() + j * features_;
    Scalar* yj = y_.data() + j * features_;
    for (int f = 0; f < features_; ++f) {
      const int k = f % c;
      hj[f] = Scalar((double(xj[f]) - sum_[std::size_t(k)]) * inv_std_[std::size_t(k)]);
      yj[f] = gamma[k] * hj[f] + beta[k];
    }
  }
  return ConstView(y_.data(), features_, batch);
}

template <typename Scalar>
typename BasicBatchNorm<Scalar>::ConstView BasicBatchNorm<Scalar>::backward_input(const LayerParams<Scalar>& p,
                                                                                  Eigen::Ref<const Matrix> dy,
                                                                                  ParamGrads param_grads) {
  check_sizes("BatchNorm", p.values.size(), std::size_t(num_params()), p.state.size(), std::size_t(num_state()));
  if (batch_ == 0) throw std::logic_error("BatchNorm::backward_input before any forward");
  if (dy.rows() != features_ || dy.cols() != batch_) {
    throw std::invalid_argument("BatchNorm::backward_input: dy is " + std::to_string(dy.rows()) + "x" +
                                std::to_string(dy.cols()) + ", expected " + std::to_string(features_) + "x" +
                                std::to_string(batch_));
  }
  const int c = channels_;
  const double n = double(batch_) * double(features_ / c);
  // Per channel: sum of dy (dL/dbeta) and of dy xhat (dL/dgamma).
  std::fill_n(sum_.data(), c, 0.0);
  std::fill_n(sum2_.data(), c, 0.0);
  for (Index j = 0; j < batch_; ++j) {
    const Scalar* gj = dy.data() + j * dy.outerStride();
    const Scalar* hj = xhat_.data() + j * features_;
    for (int f = 0; f < features_; ++f) {
      sum_[std::size_t(f % c)] += double(gj[f]);
      sum2_[std::size_t(f % c)] += double(gj[f]) * double(hj[f]);
    }
  }
  const Scalar* gamma = p.values.data();
  for (Index j = 0; j < batch_; ++j) {
    const Scalar* gj = dy.data() + j * dy.outerStride();
    const Scalar* hj = xhat_.data() + j * features_;
    Scalar* dxj = dx_.data() + j * features_;
    for (int f = 0; f < features_; ++f) {
      const auto k = std::size_t(f % c);
      const double scale = double(gamma[k]) * inv_std_[k];
      // Training: y depends on x through the batch's mean and variance as well:
      // dx = gamma / std (dy - mean(dy) - xhat mean(dy xhat)). Inference: gamma / std dy.
      dxj[f] = mode_ == Mode::kTrain ? Scalar(scale * (double(gj[f]) - sum_[k] / n - double(hj[f]) * sum2_[k] / n))
                                     : Scalar(scale * double(gj[f]));
    }
  }
  if (param_grads == ParamGrads::kCompute) {
    check_grads("BatchNorm", p.grads.size(), std::size_t(num_params()));
    for (int k = 0; k < c; ++k) {
      p.grads[std::size_t(k)] = Scalar(sum2_[std::size_t(k)]);
      p.grads[std::size_t(c + k)] = Scalar(sum_[std::size_t(k)]);
    }
  }
  return ConstView(dx_.data(), features_, batch_);
}

template class BasicBatchNorm<float>;
template class BasicBatchNorm<double>;

}  // namespace polyak::nn
