// A chain of layers described as data (LayerSpec), for networks the MLP cannot express:
// convolutions over image observations, batch and layer normalisation (issue 19's pixel
// actors and critics). Like each of its layers (common/nn/layer.h), a network keeps its
// structure and workspace, and its parameters, gradients and state are views given to each
// call: the layers' parts lie one after another, in the chain's order.
//
// Shapes. The input is an image (height, width, channels; a vector is 1 x 1 x n), flattened
// channels-last as every layer expects. A frame stack (ImageShape::frames > 1: the frames one
// after another, as Gymnasium stacks them) is first laid out as one image whose channels are
// the frames' channels, frame-major: pixel p, channel f C + c holds frame f's channel c. conv2d needs an image and makes one; batch_norm
// normalises per channel (BatchNorm2d on an image, BatchNorm1d on a vector); flatten turns
// an image into a vector of the same values (a no-op on the data: a later batch_norm then
// normalises per feature); dense takes either and makes a vector; relu, tanh and
// layer_norm keep the shape (layer_norm normalises all of a sample's values); pixels maps
// the values 0-255 of an image observation to [-0.5, 0.5], x / 255 - 0.5 (DrQ-v2's
// encoder, Yarats et al. 2021: obs / 255.0 - 0.5), keeping the shape.
#pragma once

#include <Eigen/Core>

#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <variant>
#include <vector>

#include "common/nn/batch_norm.h"
#include "common/nn/conv2d.h"
#include "common/nn/dense.h"
#include "common/nn/layer.h"
#include "common/nn/layer_norm.h"
#include "common/rng.h"

namespace polyak::nn {

struct LayerSpec {
  enum class Kind { kDense, kConv2d, kBatchNorm, kLayerNorm, kRelu, kTanh, kFlatten, kPixels };
  Kind kind = Kind::kDense;
  // dense(out): the output layer, whose units the model's user gives (make_model,
  // with_output_size).
  static constexpr int kOutputUnits = -1;
  int size = 0;  // dense: units (or kOutputUnits); conv2d: out_channels
  int kernel = 0, stride = 1, padding = 0;  // conv2d
  double momentum = 0.1;  // batch_norm (PyTorch's convention, common/nn/batch_norm.h)
  double epsilon = 1e-5;  // batch_norm, layer_norm
  bool operator==(const LayerSpec&) const = default;
};

// A layer as text, as configs write it: "dense(400)", "dense(out)", "conv2d(32, kernel 3, stride 2,
// padding 0)", "batch_norm", "batch_norm(momentum 0.01, epsilon 0.001)" (only what differs
// from the defaults), "layer_norm", "layer_norm(epsilon 1e-06)", "relu", "tanh", "flatten",
// "pixels".
// parse_layer(describe(s)) == s. parse_layer also takes conv2d without stride (1) or padding
// (0) and any spacing; it throws std::invalid_argument naming the text, what is wrong and
// the forms it takes.
std::string describe(const LayerSpec& spec);
LayerSpec parse_layer(std::string_view text);
// parse_layer of each text, in order (as configs list them).
std::vector<LayerSpec> parse_layers(const std::vector<std::string>& texts);
// The layers with every dense(out) given `units`.
std::vector<LayerSpec> with_output_size(std::vector<LayerSpec> layers, int units);

template <typename Scalar>
class BasicNetwork {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using ConstView = Eigen::Map<const Matrix>;

  // Throws std::invalid_argument naming the layer (its index and describe()) that cannot
  // take its input's shape or has a bad value, or an empty chain.
  BasicNetwork(ImageShape input, const std::vector<LayerSpec>& layers, int max_batch);

  ImageShape input_shape() const { return input_; }
  int input_size() const { return input_.size(); }
  ImageShape output_shape() const { return shapes_.back(); }
  int output_size() const { return shapes_.back().size(); }
  int num_params() const { return param_offsets_.back(); }
  int num_state() const { return state_offsets_.back(); }
  int num_layers() const { return static_cast<int>(layers_.size()); }

  // Every layer's default (PyTorch's: fan-in uniform weights, norms at gamma 1, beta 0,
  // running mean 0 and variance 1), layer by layer in the chain's order; with a bound b the
  // last dense layer's W and b uniform in +-b instead (Lillicrap et al. 2015, §7).
  void init_default(std::span<Scalar> values, std::span<Scalar> state, Rng& rng,
                    std::optional<double> final_layer_bound = std::nullopt) const;
  // Every layer's blocks of the parameters and state (common/nn/layer.h), named
  // prefix + "<layer index>.weight" and so on: dense W (out x in) and b; conv2d W
  // (out_channels x kernel^2 in_channels, the field ordered kernel row, kernel column,
  // channel, channel fastest) and b; batch_norm and layer_norm gamma as "weight" and beta as
  // "bias" (PyTorch's names), batch_norm's "running_mean" and "running_var" in the state.
  // Offsets are from the start of this chain's part.
  std::vector<TensorInfo> tensors(const std::string& prefix = "") const;
  const std::vector<LayerSpec>& layers() const { return specs_; }

  // x: (input size x batch). Returns (output size x batch), valid until the next forward.
  ConstView forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> x, Mode mode);
  // dy: (output size x batch of the last forward). Returns dL/dx; with ParamGrads::kCompute
  // overwrites p.grads.
  ConstView backward_input(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy,
                           ParamGrads param_grads = ParamGrads::kCompute);
  // dy as above; overwrites p.grads and computes no dL/dx: the layers before the first with
  // parameters are not visited, and that one computes only its parameter gradients (a
  // convolutional trunk's first layer skips W^T dY and col2im, its largest input gradient).
  void backward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy);

 private:
  // An elementwise activation that keeps its output for the backward pass.
  class Activation {
   public:
    Activation(LayerSpec::Kind kind, int features, int max_batch);
    int num_params() const { return 0; }
    int num_state() const { return 0; }
    ConstView forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> x, Mode mode);
    ConstView backward_input(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy, ParamGrads param_grads);

   private:
    LayerSpec::Kind kind_;
    int features_, batch_ = 0;
    AlignedBuffer<Scalar> y_, dx_;
  };
  // The same values, another shape.
  struct Flatten {
    int num_params() const { return 0; }
    int num_state() const { return 0; }
    ConstView forward(const LayerParams<Scalar>&, Eigen::Ref<const Matrix> x, Mode) {
      return ConstView(x.data(), x.rows(), x.cols());  // x is the previous layer's contiguous output
    }
    ConstView backward_input(const LayerParams<Scalar>&, Eigen::Ref<const Matrix> dy, ParamGrads) {
      return ConstView(dy.data(), dy.rows(), dy.cols());
    }
  };
  using Layer = std::variant<BasicDense<Scalar>, BasicConv2d<Scalar>, BasicBatchNorm<Scalar>, BasicLayerNorm<Scalar>,
                             Activation, Flatten>;

  LayerParams<Scalar> part(const LayerParams<Scalar>& p, std::size_t layer) const;

  // A frame stack in the layers' layout and back (the gradient), sample by sample.
  void stack_to_channels(const Scalar* x, Eigen::Index ldx, int batch);
  void channels_to_stack(const Scalar* g, int batch);

  ImageShape input_;
  int max_batch_;
  AlignedBuffer<Scalar> stacked_, stacked_grad_;  // input size x max_batch, for a frame stack
  std::vector<LayerSpec> specs_;
  std::vector<Layer> layers_;
  std::vector<ImageShape> shapes_;  // each layer's output
  std::vector<int> param_offsets_{0}, state_offsets_{0};  // layer l's part: [offsets[l], offsets[l + 1])
  std::size_t first_trained_ = 0;  // the first layer with parameters (layers_.size() if none)
};

using Network = BasicNetwork<float>;

// The shape a chain of layers makes of `input` (throws as the constructor does).
ImageShape output_shape(ImageShape input, const std::vector<LayerSpec>& layers);

extern template class BasicNetwork<float>;
extern template class BasicNetwork<double>;

}  // namespace polyak::nn
