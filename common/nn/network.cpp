#include "common/nn/network.h"

#include <algorithm>
#include <cctype>
#include <charconv>
#include <cmath>
#include <stdexcept>
#include <string>
#include <type_traits>

namespace polyak::nn {

using Eigen::Index;

namespace {

constexpr const char* kLayerForms =
    "dense(UNITS), dense(out) (the output layer), conv2d(CHANNELS, kernel K[, stride S][, padding P]), batch_norm[(momentum M][, epsilon E)], "
    "layer_norm[(epsilon E)], relu, tanh, flatten, pixels";

// The shortest text that reads back as the same double.
std::string real(double v) {
  char buf[32];
  const auto [end, ec] = std::to_chars(buf, buf + sizeof buf, v);
  return std::string(buf, end);
}

std::string_view trim(std::string_view s) {
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.front()))) s.remove_prefix(1);
  while (!s.empty() && std::isspace(static_cast<unsigned char>(s.back()))) s.remove_suffix(1);
  return s;
}

}  // namespace

std::string describe(const LayerSpec& s) {
  using K = LayerSpec::Kind;
  const LayerSpec defaults;
  auto norm_args = [&](bool momentum) {
    std::string args;
    if (momentum && s.momentum != defaults.momentum) args = "momentum " + real(s.momentum);
    if (s.epsilon != defaults.epsilon) args += (args.empty() ? "" : ", ") + std::string("epsilon ") + real(s.epsilon);
    return args.empty() ? args : "(" + args + ")";
  };
  switch (s.kind) {
    case K::kDense:
      return s.size == LayerSpec::kOutputUnits ? "dense(out)" : "dense(" + std::to_string(s.size) + ")";
    case K::kConv2d:
      return "conv2d(" + std::to_string(s.size) + ", kernel " + std::to_string(s.kernel) + ", stride " +
             std::to_string(s.stride) + ", padding " + std::to_string(s.padding) + ")";
    case K::kBatchNorm:
      return "batch_norm" + norm_args(true);
    case K::kLayerNorm:
      return "layer_norm" + norm_args(false);
    case K::kRelu:
      return "relu";
    case K::kTanh:
      return "tanh";
    case K::kFlatten:
      return "flatten";
    case K::kPixels:
      return "pixels";
  }
  return "?";
}

LayerSpec parse_layer(std::string_view text) {
  using K = LayerSpec::Kind;
  auto refuse = [&](const std::string& what) -> LayerSpec {
    throw std::invalid_argument("layer '" + std::string(text) + "': " + what + "; layers are " + kLayerForms);
  };
  const std::string_view t = trim(text);
  const std::size_t open = t.find('(');
  const std::string_view name = trim(t.substr(0, open));
  std::vector<std::string_view> args;
  if (open != std::string_view::npos) {
    if (t.back() != ')') return refuse("no closing ')'");
    std::string_view inside = t.substr(open + 1, t.size() - open - 2);
    for (std::size_t comma; (comma = inside.find(',')) != std::string_view::npos; inside.remove_prefix(comma + 1)) {
      args.push_back(trim(inside.substr(0, comma)));
    }
    args.push_back(trim(inside));
    if (args.size() == 1 && args[0].empty()) return refuse("empty parentheses");
  }
  LayerSpec s;
  auto integer = [&](std::string_view v, const char* what) {
    int x = 0;
    const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
    if (ec != std::errc() || end != v.data() + v.size()) refuse(std::string(what) + " must be an integer, got '" + std::string(v) + "'");
    return x;
  };
  auto number = [&](std::string_view v, const char* what) {
    double x = 0;
    const auto [end, ec] = std::from_chars(v.data(), v.data() + v.size(), x);
    if (ec != std::errc() || end != v.data() + v.size()) refuse(std::string(what) + " must be a number, got '" + std::string(v) + "'");
    return x;
  };
  // "key value" arguments after `first` positional ones; each key once, from `keys`.
  auto keyed = [&](std::size_t first, std::vector<std::string_view> keys, auto&& set) {
    for (std::size_t i = first; i < args.size(); ++i) {
      const std::size_t space = args[i].find(' ');
      const std::string_view key = args[i].substr(0, space);
      const std::string_view value = space == std::string_view::npos ? std::string_view() : trim(args[i].substr(space));
      const auto k = std::find(keys.begin(), keys.end(), key);
      if (k == keys.end()) refuse("unknown argument '" + std::string(args[i]) + "'");
      if (value.empty()) refuse("'" + std::string(key) + "' needs a value");
      set(key, value);
      keys.erase(k);  // once
    }
  };
  if (name == "dense") {
    if (args.size() != 1) return refuse("dense takes one argument, its units");
    s.kind = K::kDense;
    s.size = args[0] == "out" ? LayerSpec::kOutputUnits : integer(args[0], "units");
    if (s.size != LayerSpec::kOutputUnits && s.size < 1) return refuse("units must be >= 1 (or out)");
  } else if (name == "conv2d") {
    if (args.empty()) return refuse("conv2d needs its channels and kernel");
    s.kind = K::kConv2d;
    s.size = integer(args[0], "channels");
    keyed(1, {"kernel", "stride", "padding"}, [&](std::string_view key, std::string_view v) {
      (key == "kernel" ? s.kernel : key == "stride" ? s.stride : s.padding) = integer(v, std::string(key).c_str());
    });
    if (s.kernel == 0) return refuse("conv2d needs a kernel");
  } else if (name == "batch_norm" || name == "layer_norm") {
    s.kind = name == "batch_norm" ? K::kBatchNorm : K::kLayerNorm;
    std::vector<std::string_view> keys = {"epsilon"};
    if (s.kind == K::kBatchNorm) keys.push_back("momentum");
    keyed(0, keys, [&](std::string_view key, std::string_view v) {
      (key == "epsilon" ? s.epsilon : s.momentum) = number(v, std::string(key).c_str());
    });
  } else if (name == "relu" || name == "tanh" || name == "flatten" || name == "pixels") {
    if (!args.empty()) return refuse(std::string(name) + " takes no arguments");
    s.kind = name == "relu" ? K::kRelu : name == "tanh" ? K::kTanh : name == "flatten" ? K::kFlatten : K::kPixels;
  } else {
    return refuse("unknown layer '" + std::string(name) + "'");
  }
  return s;
}

std::vector<LayerSpec> parse_layers(const std::vector<std::string>& texts) {
  std::vector<LayerSpec> layers;
  for (const std::string& text : texts) layers.push_back(parse_layer(text));
  return layers;
}

std::vector<LayerSpec> with_output_size(std::vector<LayerSpec> layers, int units) {
  for (LayerSpec& s : layers) {
    if (s.kind == LayerSpec::Kind::kDense && s.size == LayerSpec::kOutputUnits) s.size = units;
  }
  return layers;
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
    } else if (kind_ == LayerSpec::Kind::kPixels) {
      for (int f = 0; f < features_; ++f) yj[f] = xj[f] / Scalar(255) - Scalar(0.5);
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
    } else if (kind_ == LayerSpec::Kind::kPixels) {
      for (int f = 0; f < features_; ++f) dxj[f] = gj[f] / Scalar(255);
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
  if (input.height < 1 || input.width < 1 || input.channels < 1 || input.frames < 1) {
    throw std::invalid_argument("Network: an empty input");
  }
  using K = LayerSpec::Kind;
  ImageShape shape{input.height, input.width, input.channels * input.frames};
  if (input.frames > 1) {
    stacked_ = AlignedBuffer<Scalar>(std::size_t(input.size()) * std::size_t(max_batch));
    stacked_grad_ = AlignedBuffer<Scalar>(std::size_t(input.size()) * std::size_t(max_batch));
  }
  for (std::size_t l = 0; l < layers.size(); ++l) {
    const LayerSpec& s = layers[l];
    const bool image = shape.height > 1 || shape.width > 1;
    try {
      switch (s.kind) {
        case K::kDense:
          if (s.size == LayerSpec::kOutputUnits) throw std::invalid_argument("the output layer's units are not given here");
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
        case K::kPixels:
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
  first_trained_ = layers_.size();
  for (std::size_t l = layers_.size(); l-- > 0;) {
    if (param_offsets_[l + 1] > param_offsets_[l]) first_trained_ = l;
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
void BasicNetwork<Scalar>::init_default(std::span<Scalar> values, std::span<Scalar> state, Rng& rng,
                                        std::optional<double> final_layer_bound) const {
  check_sizes("Network", values.size(), std::size_t(num_params()), state.size(), std::size_t(num_state()));
  std::size_t last_dense = layers_.size();
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    if (std::holds_alternative<BasicDense<Scalar>>(layers_[l])) last_dense = l;
  }
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const auto v = values.subspan(std::size_t(param_offsets_[l]), std::size_t(param_offsets_[l + 1] - param_offsets_[l]));
    const auto s = state.subspan(std::size_t(state_offsets_[l]), std::size_t(state_offsets_[l + 1] - state_offsets_[l]));
    std::visit(
        [&](const auto& layer) {
          using T = std::decay_t<decltype(layer)>;
          if constexpr (std::is_same_v<T, BasicDense<Scalar>>) {
            layer.init_uniform(v, rng, l == last_dense ? final_layer_bound : std::nullopt);
          }
          if constexpr (std::is_same_v<T, BasicConv2d<Scalar>>) layer.init_default(v, rng);
          if constexpr (std::is_same_v<T, BasicBatchNorm<Scalar>>) layer.init_default(v, s);
          if constexpr (std::is_same_v<T, BasicLayerNorm<Scalar>>) layer.init_default(v);
        },
        layers_[l]);
  }
}

template <typename Scalar>
std::vector<TensorInfo> BasicNetwork<Scalar>::tensors(const std::string& prefix) const {
  std::vector<TensorInfo> out;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const std::string base = prefix + std::to_string(l) + ".";
    const auto v = std::size_t(param_offsets_[l]), st = std::size_t(state_offsets_[l]);
    std::visit(
        [&](const auto& layer) {
          using T = std::decay_t<decltype(layer)>;
          if constexpr (std::is_same_v<T, BasicDense<Scalar>>) {
            const auto o = uint32_t(layer.output_size()), i = uint32_t(layer.input_size());
            out.push_back({base + "weight", {o, i}, false, v});
            out.push_back({base + "bias", {o}, false, v + std::size_t(o) * i});
          }
          if constexpr (std::is_same_v<T, BasicConv2d<Scalar>>) {
            const auto o = uint32_t(layer.options().out_channels);
            const auto field = uint32_t(layer.num_params()) / o - 1;
            out.push_back({base + "weight", {o, field}, false, v});
            out.push_back({base + "bias", {o}, false, v + std::size_t(o) * field});
          }
          if constexpr (std::is_same_v<T, BasicBatchNorm<Scalar>> || std::is_same_v<T, BasicLayerNorm<Scalar>>) {
            const auto n = uint32_t(layer.num_params() / 2);
            out.push_back({base + "weight", {n}, false, v});
            out.push_back({base + "bias", {n}, false, v + n});
            if constexpr (std::is_same_v<T, BasicBatchNorm<Scalar>>) {
              out.push_back({base + "running_mean", {n}, true, st});
              out.push_back({base + "running_var", {n}, true, st + n});
            }
          }
        },
        layers_[l]);
  }
  return out;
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
  if (input_.frames > 1) {
    stack_to_channels(x.data(), x.outerStride(), int(x.cols()));
    data = stacked_.data();
    stride = rows;
  }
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
  if (input_.frames > 1) {
    channels_to_stack(data, int(dy.cols()));
    data = stacked_grad_.data();
  }
  return ConstView(data, rows, dy.cols());
}

template <typename Scalar>
void BasicNetwork<Scalar>::backward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy) {
  check_sizes("Network", p.values.size(), std::size_t(num_params()), p.state.size(), std::size_t(num_state()));
  check_grads("Network", p.grads.size(), std::size_t(num_params()));
  const Scalar* data = dy.data();
  Index rows = dy.rows(), stride = dy.outerStride();
  for (std::size_t l = layers_.size(); l-- > first_trained_;) {
    const Eigen::Map<const Matrix, 0, Eigen::OuterStride<>> in(data, rows, dy.cols(), Eigen::OuterStride<>(stride));
    if (l == first_trained_) {
      std::visit(
          [&](auto& layer) {
            using T = std::decay_t<decltype(layer)>;
            if constexpr (std::is_same_v<T, BasicDense<Scalar>> || std::is_same_v<T, BasicConv2d<Scalar>>) {
              layer.backward_params(part(p, l), in);
            } else {
              layer.backward_input(part(p, l), in, ParamGrads::kCompute);
            }
          },
          layers_[l]);
      return;
    }
    const ConstView out =
        std::visit([&](auto& layer) { return layer.backward_input(part(p, l), in, ParamGrads::kCompute); }, layers_[l]);
    data = out.data();
    rows = stride = out.rows();
  }
}

template <typename Scalar>
void BasicNetwork<Scalar>::stack_to_channels(const Scalar* x, Index ldx, int batch) {
  const int frames = input_.frames, c = input_.channels, pixels = input_.height * input_.width;
  for (int j = 0; j < batch; ++j) {
    const Scalar* src = x + j * ldx;
    Scalar* dst = stacked_.data() + Index(j) * input_.size();
    for (int f = 0; f < frames; ++f) {
      for (int p = 0; p < pixels; ++p) std::copy_n(src + (Index(f) * pixels + p) * c, c, dst + (Index(p) * frames + f) * c);
    }
  }
}

template <typename Scalar>
void BasicNetwork<Scalar>::channels_to_stack(const Scalar* g, int batch) {
  const int frames = input_.frames, c = input_.channels, pixels = input_.height * input_.width;
  for (int j = 0; j < batch; ++j) {
    const Scalar* src = g + Index(j) * input_.size();
    Scalar* dst = stacked_grad_.data() + Index(j) * input_.size();
    for (int f = 0; f < frames; ++f) {
      for (int p = 0; p < pixels; ++p) std::copy_n(src + (Index(p) * frames + f) * c, c, dst + (Index(f) * pixels + p) * c);
    }
  }
}

template class BasicNetwork<float>;
template class BasicNetwork<double>;

ImageShape output_shape(ImageShape input, const std::vector<LayerSpec>& layers) {
  return Network(input, layers, 1).output_shape();
}

}  // namespace polyak::nn
