// A 2-D convolution layer for image observations (kernel, stride, zero padding), trained by
// explicit backward passes like the MLP (common/nn/mlp.h).
//
// Layout. A sample is an image (height, width, channels) flattened channels-last, channel
// fastest: the (features x batch) column-major activations of the MLP, one column per
// sample. The convolution is one product over the whole batch (im2col): every output pixel
// of every sample gathers its receptive field, (kernel_y, kernel_x, channel) with the
// channel fastest, into a column of a (kernel^2 in_channels x out_pixels batch) matrix, and
// Y = W cols + b 1^T with W (out_channels x kernel^2 in_channels). Y's column-major layout
// is already the output images channels-last, one after another. The gradients are the
// same products transposed (dW = dY cols^T, dcols = W^T dY) and dcols is scattered back
// onto the input pixels (col2im).
//
// The output size is floor((in + 2 padding - kernel) / stride) + 1 per side, as in PyTorch's
// Conv2d and ONNX's Conv with explicit pads; with padding 0 the rows and columns a stride
// does not reach are dropped ("valid").
//
// Cost. Every buffer forward() and backward_input() touch is allocated by the constructor
// for batches up to max_batch; neither allocates. The products run on gemm.h's kernels.
#pragma once

#include <Eigen/Core>

#include <span>

#include "common/nn/aligned_buffer.h"
#include "common/nn/gemm.h"
#include "common/nn/layer.h"
#include "common/rng.h"

namespace polyak::nn {

struct ImageShape {
  int height = 0;
  int width = 0;
  int channels = 0;
  // > 1 (a network's input only): a frame stack, the frames one after another, each an image
  // (height, width, channels) (Gymnasium's FrameStackObservation). A network reads it as one
  // image of frames x channels channels, frame-major (common/nn/network.h).
  int frames = 1;
  int size() const { return height * width * channels * frames; }
  bool operator==(const ImageShape&) const = default;
};

struct Conv2dOptions {
  int out_channels = 1;
  int kernel = 3;  // square kernels
  int stride = 1;
  int padding = 0;  // zeros on every side
};

template <typename Scalar>
class BasicConv2d {
 public:
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using ConstView = Eigen::Map<const Matrix>;

  // Throws std::invalid_argument naming the bad value: sizes and counts below 1, padding
  // below 0 or not below the kernel, a kernel larger than the padded input, max_batch < 1.
  BasicConv2d(ImageShape input, Conv2dOptions options, int max_batch);

  ImageShape input_shape() const { return in_; }
  ImageShape output_shape() const { return out_; }
  const Conv2dOptions& options() const { return opt_; }
  int max_batch() const { return max_batch_; }
  // Parameters: W (out_channels x kernel^2 in_channels, column-major), then b (out_channels).
  int num_params() const { return opt_.out_channels * field() + opt_.out_channels; }
  int num_state() const { return 0; }

  // PyTorch's Conv2d default (torch/nn/modules/conv.py, reset_parameters): W and b uniform in
  // +-1/sqrt(fan_in), fan_in = in_channels kernel^2; W in column-major order, then b.
  void init_default(std::span<Scalar> values, Rng& rng) const;

  // x: (input size x batch), batch in [1, max_batch] (std::invalid_argument otherwise).
  // Returns (output size x batch), valid until the next forward. The mode changes nothing.
  ConstView forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> x, Mode mode = Mode::kTrain);
  // dy: (output size x batch of the last forward). Returns dL/dx (input size x batch); with
  // ParamGrads::kCompute also overwrites p.grads with dL/dW, dL/db. Throws std::logic_error
  // before any forward, std::invalid_argument for a dy of the wrong shape.
  ConstView backward_input(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy,
                           ParamGrads param_grads = ParamGrads::kCompute);
  // Overwrites p.grads with dL/dW, dL/db and computes no dL/dx (neither W^T dY nor col2im):
  // a network's first layer, whose input gradient nobody reads (common/nn/network.h, backward).
  void backward_params(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy);

 private:
  // Checks dy against the last forward and returns dY contiguous (dy, or its copy in dy_).
  const Scalar* contiguous_dy(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy);
  void weight_grads(const LayerParams<Scalar>& p, const Scalar* g);
  int field() const { return opt_.kernel * opt_.kernel * in_.channels; }  // rows of cols_
  int pixels() const { return out_.height * out_.width; }
  void im2col(const Scalar* x, Eigen::Index ldx, int batch);
  void col2im(int batch);

  ImageShape in_, out_;
  Conv2dOptions opt_;
  int max_batch_;
  int batch_ = 0;
  AlignedBuffer<Scalar> cols_;   // field x pixels max_batch, the forward's gathered inputs
  AlignedBuffer<Scalar> y_;      // out_channels x pixels max_batch
  AlignedBuffer<Scalar> dy_;     // a copy of dy when its columns are not contiguous
  AlignedBuffer<Scalar> dcols_;  // field x pixels max_batch
  AlignedBuffer<Scalar> dx_;     // input size x max_batch
  GemmBlocking forward_gemm_, weight_grad_gemm_, input_grad_gemm_;
  GemmWorkspace<Scalar> workspace_;
};

using Conv2d = BasicConv2d<float>;

extern template class BasicConv2d<float>;
extern template class BasicConv2d<double>;

}  // namespace polyak::nn
