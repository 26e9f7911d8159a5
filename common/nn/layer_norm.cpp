#include "common/nn/layer_norm.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::nn {

using Eigen::Index;

template <typename Scalar>
BasicLayerNorm<Scalar>::BasicLayerNorm(int features, double epsilon, int max_batch)
    : features_(features), epsilon_(epsilon), max_batch_(max_batch) {
  if (features < 2) throw std::invalid_argument("LayerNorm: features must be >= 2, got " + std::to_string(features));
  if (!(epsilon > 0)) throw std::invalid_argument("LayerNorm: epsilon must be > 0, got " + std::to_string(epsilon));
  if (max_batch < 1) throw std::invalid_argument("LayerNorm: max_batch " + std::to_string(max_batch) + " < 1");
  const auto n = static_cast<std::size_t>(features) * static_cast<std::size_t>(max_batch);
  xhat_ = AlignedBuffer<Scalar>(n);
  y_ = AlignedBuffer<Scalar>(n);
  dx_ = AlignedBuffer<Scalar>(n);
  inv_std_.assign(static_cast<std::size_t>(max_batch), 0.0);
}

template <typename Scalar>
void BasicLayerNorm<Scalar>::init_default(std::span<Scalar> values) const {
  check_sizes("LayerNorm", values.size(), std::size_t(num_params()), 0, 0);
  std::fill_n(values.data(), features_, Scalar(1));
  std::fill_n(values.data() + features_, features_, Scalar(0));
}

template <typename Scalar>
typename BasicLayerNorm<Scalar>::ConstView BasicLayerNorm<Scalar>::forward(const LayerParams<Scalar>& p,
                                                                           Eigen::Ref<const Matrix> x, Mode) {
  check_sizes("LayerNorm", p.values.size(), std::size_t(num_params()), p.state.size(), 0);
  if (x.rows() != features_ || x.cols() < 1 || x.cols() > max_batch_) {
    throw std::invalid_argument("LayerNorm::forward: x is " + std::to_string(x.rows()) + "x" + std::to_string(x.cols()) +
                                ", expected " + std::to_string(features_) + " x [1, " + std::to_string(max_batch_) + "]");
  }
  batch_ = static_cast<int>(x.cols());
  const Scalar* gamma = p.values.data();
  const Scalar* beta = gamma + features_;
  for (Index j = 0; j < batch_; ++j) {
    const Scalar* xj = x.data() + j * x.outerStride();
    double mean = 0, var = 0;
    for (int f = 0; f < features_; ++f) mean += double(xj[f]);
    mean /= features_;
    for (int f = 0; f < features_; ++f) var += (double(xj[f]) - mean) * (double(xj[f]) - mean);
    const double inv = 1.0 / std::sqrt(var / features_ + epsilon_);
    inv_std_[std::size_t(j)] = inv;
    Scalar* hj = xhat_.data() + j * features_;
    Scalar* yj = y_.data() + j * features_;
    for (int f = 0; f < features_; ++f) {
      hj[f] = Scalar((double(xj[f]) - mean) * inv);
      yj[f] = gamma[f] * hj[f] + beta[f];
    }
  }
  return ConstView(y_.data(), features_, batch_);
}

template <typename Scalar>
typename BasicLayerNorm<Scalar>::ConstView BasicLayerNorm<Scalar>::backward_input(const LayerParams<Scalar>& p,
                                                                                  Eigen::Ref<const Matrix> dy,
                                                                                  ParamGrads param_grads) {
  check_sizes("LayerNorm", p.values.size(), std::size_t(num_params()), p.state.size(), 0);
  if (batch_ == 0) throw std::logic_error("LayerNorm::backward_input before any forward");
  if (dy.rows() != features_ || dy.cols() != batch_) {
    throw std::invalid_argument("LayerNorm::backward_input: dy is " + std::to_string(dy.rows()) + "x" +
                                std::to_string(dy.cols()) + ", expected " + std::to_string(features_) + "x" +
                                std::to_string(batch_));
  }
  const Scalar* gamma = p.values.data();
  if (param_grads == ParamGrads::kCompute) {
    check_grads("LayerNorm", p.grads.size(), std::size_t(num_params()));
    std::fill(p.grads.begin(), p.grads.end(), Scalar(0));
  }
  for (Index j = 0; j < batch_; ++j) {
    const Scalar* gj = dy.data() + j * dy.outerStride();
    const Scalar* hj = xhat_.data() + j * features_;
    // With g = gamma dy: dx = inv_std (g - mean(g) - xhat mean(g xhat)), over this sample's features.
    double mean_g = 0, mean_gh = 0;
    for (int f = 0; f < features_; ++f) {
      const double g = double(gamma[f]) * double(gj[f]);
      mean_g += g;
      mean_gh += g * double(hj[f]);
    }
    mean_g /= features_;
    mean_gh /= features_;
    const double inv = inv_std_[std::size_t(j)];
    Scalar* dxj = dx_.data() + j * features_;
    for (int f = 0; f < features_; ++f) {
      dxj[f] = Scalar(inv * (double(gamma[f]) * double(gj[f]) - mean_g - double(hj[f]) * mean_gh));
    }
    if (param_grads == ParamGrads::kCompute) {
      for (int f = 0; f < features_; ++f) {
        p.grads[std::size_t(f)] += gj[f] * hj[f];
        p.grads[std::size_t(features_ + f)] += gj[f];
      }
    }
  }
  return ConstView(dx_.data(), features_, batch_);
}

template class BasicLayerNorm<float>;
template class BasicLayerNorm<double>;

}  // namespace polyak::nn
