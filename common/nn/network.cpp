#include "common/nn/network.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace polyak::nn {

using Eigen::Index;

std::string describe(const LayerSpec& s) {
  using K = LayerSpec::Kind;
  switch (s.kind) {
    case K::kDense:
      return "dense(" + std::to_string(s.size) + ")";
    case K::kConv2d:
      return "conv2d(" + std::to_string(s.size) + ", kernel " + std::to_string(s.kernel) + ", stride " +
             std::to_string(s.stride) + ", padding " + std::to_string(s.padding) + ")";
    case K::kBatchNorm:
      return "batch_norm";
    case K::kLayerNorm:
      return "layer_norm";
    case K::kRelu:
      return "relu";
    case K::kTanh:
      return "tanh";
    case K::kFlatten:
      return "flatten";
  }
  return "?";
}

template <typename Scalar>
BasicNetwork<Scalar>::Activation::Activation(LayerSpec::Kind kind, int features, int max_batch)
    : kind_(kind), features_(features),
      y_(std::size_t(features) * std::size_t(max_batch)), dx_(std::size_t(features) * std::size_t(max_batch)) {}

template <typename Scalar>
typename BasicNetwork<Scalar>::ConstView BasicNetwork<Scalar>::Activation::forward(const LayerParams<Scalar>&,
                                                                                   Eigen::Ref<const Matrix> x, Mode) {
  batch_ = static_cast<int>(x.cols());
  for (Index j = 0; j < batch_; ++j) {
    const Scalar* xj = x.data() + j * x.outerStride();
    Scalar* yj = y_.data() + j * features_;
    if (kind_ == LayerSpec::Kind::kRelu) {
      for (int f = 0; f < features_; ++f) yj[f] = xj[f] < Scalar(0) ? Scalar(0) : xj[f];  // NaN stays NaN
    } else {
      for (int f = 0; f < features_; ++f) yj[f] = std::tanh(xj[f]);
    }
  }
  return ConstView(y_.data(), features_, batch_);
}

template <typename Scalar>
typename BasicNetwork<Scalar>::ConstView BasicNetwork<Scalar>::Activation::backward_input(const LayerParams<Scalar>&,
                                                                                          Eigen::Ref<const Matrix> dy,
                                                                                          ParamGrads) {
  for (Index j = 0; j < batch_; ++j) {
    const Scalar* gj = dy.data() + j * dy.outerStride();
    const Scalar* yj = y_.data() + j * features_;
    Scalar* dxj = dx_.data() + j * features_;
    if (kind_ == LayerSpec::Kind::kRelu) {
      for (int f = 0; f < features_; ++f) dxj[f] = yj[f] > Scalar(0) ? gj[f] : Scalar(0);
    } else {
      for (int f = 0; f < features_; ++f) dxj[f] = gj[f] * (Scalar(1) - yj[f] * yj[f]);
    }
  }
  return ConstView(dx_.data(), features_, batch_);
}

template <typename Scalar>
BasicNetwork<Scalar>::BasicNetwork(ImageShape input, const std::vector<LayerSpec>& layers, int max_batch)
    : input_(input), max_batch_(max_batch), specs_(layers) {
  if (layers.empty()) throw std::invalid_argument("Network: no layers");
  if (input.height < 1 || input.width < 1 || input.channels < 1) throw std::invalid_argument("Network: an empty input");
  using K = LayerSpec::Kind;
  ImageShape shape = input;
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const LayerSpec& s = layers[l];
    const bool image = shape.height > 1 || shape.width > 1;
    try {
      switch (s.kind) {
        case K::kDense:
          layers_.emplace_back(std::in_place_type<BasicDense<Scalar>>, shape.size(), s.size, max_batch);
          shape = {1, 1, s.size};
          break;
        case K::kConv2d: {
          if (!image) throw std::invalid_argument("needs an image, not a vector of " + std::to_string(shape.size()));
          const Conv2dOptions o{.out_channels = s.size, .kernel = s.kernel, .stride = s.stride, .padding = s.padding};
          const auto& conv = std::get<BasicConv2d<Scalar>>(
              layers_.emplace_back(std::in_place_type<BasicConv2d<Scalar>>, shape, o, max_batch));
          shape = conv.output_shape();
          break;
        }
        case K::kBatchNorm:
          layers_.emplace_back(std::in_place_type<BasicBatchNorm<Scalar>>, shape.size(), shape.channels,
                               BatchNormOptions{.momentum = s.momentum, .epsilon = s.epsilon}, max_batch);
          break;
        case K::kLayerNorm:
          layers_.emplace_back(std::in_place_type<BasicLayerNorm<Scalar>>, shape.size(), s.epsilon, max_batch);
          break;
        case K::kRelu:
        case K::kTanh:
          layers_.emplace_back(std::in_place_type<Activation>, s.kind, shape.size(), max_batch);
          break;
        case K::kFlatten:
          if (l == 0) throw std::invalid_argument("cannot come first: the input is already its flat values");
          layers_.emplace_back(std::in_place_type<Flatten>);
          shape = {1, 1, shape.size()};
          break;
      }
    } catch (const std::invalid_argument& e) {
      throw std::invalid_argument("Network: layer " + std::to_string(l) + ", " + describe(s) + ": " + e.what());
    }
    shapes_.push_back(shape);
    std::visit(
        [&](const auto& layer) {
          param_offsets_.push_back(param_offsets_.back() + layer.num_params());
          state_offsets_.push_back(state_offsets_.back() + layer.num_state());
        },
        layers_.back());
  }
}

template <typename Scalar>
LayerParams<Scalar> BasicNetwork<Scalar>::part(const LayerParams<Scalar>& p, std::size_t l) const {
  const auto v0 = std::size_t(param_offsets_[l]), v1 = std::size_t(param_offsets_[l + 1]);
  const auto s0 = std::size_t(state_offsets_[l]), s1 = std::size_t(state_offsets_[l + 1]);
  return {p.values.subspan(v0, v1 - v0), p.grads.empty() ? p.grads : p.grads.subspan(v0, v1 - v0),
          p.state.subspan(s0, s1 - s0)};
}

template <typename Scalar>
void BasicNetwork<Scalar>::init_default(std::span<Scalar> values, std::span<Scalar> state, Rng& rng) const {
  check_sizes("Network", values.size(), std::size_t(num_params()), state.size(), std::size_t(num_state()));
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const auto v = values.subspan(std::size_t(param_offsets_[l]), std::size_t(param_offsets_[l + 1] - param_offsets_[l]));
    const auto s = state.subspan(std::size_t(state_offsets_[l]), std::size_t(state_offsets_[l + 1] - state_offsets_[l]));
    std::visit(
        [&](const auto& layer) {
          using T = std::decay_t<decltype(layer)>;
          if constexpr (std::is_same_v<T, BasicDense<Scalar>>) layer.init_uniform(v, rng);
          if constexpr (std::is_same_v<T, BasicConv2d<Scalar>>) layer.init_default(v, rng);
          if constexpr (std::is_same_v<T, BasicBatchNorm<Scalar>>) layer.init_default(v, s);
          if constexpr (std::is_same_v<T, BasicLayerNorm<Scalar>>) layer.init_default(v);
        },
        layers_[l]);
  }
}

template <typename Scalar>
typename BasicNetwork<Scalar>::ConstView BasicNetwork<Scalar>::forward(const LayerParams<Scalar>& p,
                                                                       Eigen::Ref<const Matrix> x, Mode mode) {
  check_sizes("Network", p.values.size(), std::size_t(num_params()), p.state.size(), std::size_t(num_state()));
  if (x.rows() != input_size() || x.cols() < 1 || x.cols() > max_batch_) {
    throw std::invalid_argument("Network::forward: x is " + std::to_string(x.rows()) + "x" + std::to_string(x.cols()) +
                                ", expected " + std::to_string(input_size()) + " x [1, " + std::to_string(max_batch_) + "]");
  }
  // Each layer reads the one before it (the first reads x, whose columns may be apart).
  const Scalar* data = x.data();
  Index rows = x.rows(), stride = x.outerStride();
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Eigen::Map<const Matrix, 0, Eigen::OuterStride<>> in(data, rows, x.cols(), Eigen::OuterStride<>(stride));
    const ConstView out = std::visit([&](auto& layer) { return layer.forward(part(p, l), in, mode); }, layers_[l]);
    data = out.data();
    rows = stride = out.rows();
  }
  return ConstView(data, rows, x.cols());
}

template <typename Scalar>
typename BasicNetwork<Scalar>::ConstView BasicNetwork<Scalar>::backward_input(const LayerParams<Scalar>& p,
                                                                              Eigen::Ref<const Matrix> dy,
                                                                              ParamGrads param_grads) {
  check_sizes("Network", p.values.size(), std::size_t(num_params()), p.state.size(), std::size_t(num_state()));
  if (param_grads == ParamGrads::kCompute) check_grads("Network", p.grads.size(), std::size_t(num_params()));
  const Scalar* data = dy.data();
  Index rows = dy.rows(), stride = dy.outerStride();
  for (std::size_t l = layers_.size(); l-- > 0;) {
    const Eigen::Map<const Matrix, 0, Eigen::OuterStride<>> in(data, rows, dy.cols(), Eigen::OuterStride<>(stride));
    const ConstView out = std::visit([&](auto& layer) { return layer.backward_input(part(p, l), in, param_grads); }, layers_[l]);
    data = out.data();
    rows = stride = out.rows();
  }
  return ConstView(data, rows, dy.cols());
}

template class BasicNetwork<float>;
template class BasicNetwork<double>;

}  // namespace polyak::nn
