// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/mlp.h"

#include <optional>

#include <algorithm>
#include <climits>
#include <cmath>
#include <cstdint>
#include <stdexcept>
#include <string>
#include <utility>

namespace polyak::nn {
namespace {

using Eigen::Index;

// y <- f(y) over n contiguous values. ReLU lets NaN through so that divergence shows.
template <typename Scalar>
void activate(Activation activation, Scalar* y, Index n) {
  switch (activation) {
    case Activation::kIdentity:
      return;
    case Activation::kRelu:
      for (Index i = 0; i < n; ++i) y[i] = y[i] < Scalar(0) ? Scalar(0) : y[i];
      return;
    case Activation::kTanh: {
      // Eigen's vectorised tanh (a rational approximation for float, std::tanh for double).
      Eigen::Map<Eigen::Array<Scalar, Eigen::Dynamic, 1>> values(y, n);
      values = values.tanh();
      return;
    }
  }
}

// g[:, j] <- src[:, j] * f'(a[:, j]) for every column j, where a = f(z) is the stored
// activation (f' is expressed through it: relu' = [a > 0], tanh' = 1 - a^2), and, when
// kSumColumns, db <- sum_j g[:, j] in the same pass. src may be g itself.
// a and g have leading dimension ld.
template <Activation kActivation, bool kSumColumns, typename Scalar>
void scale_by_derivative(const Scalar* src, Index ld_src, const Scalar* a, Scalar* g, Index ld,
                         Index rows, Index cols, Scalar* db) {
  if constexpr (kSumColumns) std::fill_n(db, rows, Scalar(0));
  for (Index j = 0; j < cols; ++j) {
    const Scalar* s = src + j * ld_src;
    const Scalar* aj = a + j * ld;
    Scalar* gj = g + j * ld;
    for (Index i = 0; i < rows; ++i) {
      Scalar v;
      if constexpr (kActivation == Activation::kIdentity) {
        v = s[i];
      } else if constexpr (kActivation == Activation::kRelu) {
        v = aj[i] > Scalar(0) ? s[i] : Scalar(0);
      } else {
        v = s[i] * (Scalar(1) - aj[i] * aj[i]);
      }
      gj[i] = v;
      if constexpr (kSumColumns) db[i] += v;
    }
  }
}

template <bool kSumColumns, typename Scalar>
void scale_by_derivative(Activation activation, const Scalar* src, Index ld_src,
                         const Scalar* a, Scalar* g, Index ld, Index rows, Index cols,
                         Scalar* db) {
  switch (activation) {
    case Activation::kIdentity:
      return scale_by_derivative<Activation::kIdentity, kSumColumns>(src, ld_src, a, g, ld,
                                                                     rows, cols, db);
    case Activation::kRelu:
      return scale_by_derivative<Activation::kRelu, kSumColumns>(src, ld_src, a, g, ld, rows,
                                                                 cols, db);
    case Activation::kTanh:
      return scale_by_derivative<Activation::kTanh, kSumColumns>(src, ld_src, a, g, ld, rows,
                                                                 cols, db);
  }
}

// db == nullptr: no bias gradient wanted.
template <typename Scalar>
void scale_by_derivative(Activation activation, const Scalar* src, Index ld_src,
                         const Scalar* a, Scalar* g, Index ld, Index rows, Index cols,
                         Scalar* db) {
  if (db != nullptr) {
    scale_by_derivative<true>(activation, src, ld_src, a, g, ld, rows, cols, db);
  } else {
    scale_by_derivative<false>(activation, src, ld_src, a, g, ld, rows, cols, db);
  }
}

// The leading dimension of a hidden layer's activations and deltas: whole 64-byte lines, so
// that the products read their columns in place (gemm.h) instead of copying a 300-row layer
// into a panel. Nothing reads the padding rows' values (they only fill vector lanes whose
// results are never stored): activations keep them zero, the ping-pong deltas may hold
// another layer's values there.
template <typename Scalar>
int padded_rows(int rows) {
  constexpr int kPerLine = 64 / static_cast<int>(sizeof(Scalar));
  return (rows + kPerLine - 1) / kPerLine * kPerLine;
}

std::string shape(Index rows, Index cols) {
  return std::to_string(rows) + "x" + std::to_string(cols);
}

}  // namespace

template <typename Scalar>
BasicMlp<Scalar>::BasicMlp(std::vector<int> sizes, Activation hidden, Activation output,
                           int max_batch)
    : sizes_(std::move(sizes)), hidden_(hidden), output_(output), max_batch_(max_batch) {
  if (sizes_.size() < 2) {
    throw std::invalid_argument("Mlp: sizes needs at least {input, output}");
  }
  for (int s : sizes_) {
    if (s <= 0) throw std::invalid_argument("Mlp: layer size " + std::to_string(s) + " <= 0");
  }
  if (max_batch_ < 1) {
    throw std::invalid_argument("Mlp: max_batch " + std::to_string(max_batch_) + " < 1");
  }

  const int num_layers = static_cast<int>(sizes_.size()) - 1;
  int64_t offset = 0;
  std::size_t lhs_pack = 0;
  std::size_t rhs_pack = 0;
  int max_width = 0;  // widest layer output: the size of a delta column
  for (int l = 0; l < num_layers; ++l) {
    Layer layer;
    layer.in = sizes_[l];
    layer.out = sizes_[l + 1];
    layer.activation = l + 1 == num_layers ? output_ : hidden_;
    layer.weight_offset = offset;
    offset += int64_t{layer.in} * layer.out;
    layer.bias_offset = offset;
    offset += layer.out;
    layer.forward_gemm = gemm_blocking<Scalar>(layer.out, max_batch_, layer.in);
    layer.weight_grad_gemm = gemm_blocking<Scalar>(layer.out, layer.in, max_batch_);
    layer.input_grad_gemm = gemm_blocking<Scalar>(layer.in, max_batch_, layer.out);
    layer.ld = l + 1 == num_layers ? layer.out : padded_rows<Scalar>(layer.out);
    for (const GemmBlocking& b :
         {layer.forward_gemm, layer.weight_grad_gemm, layer.input_grad_gemm}) {
      lhs_pack = std::max(lhs_pack, b.lhs_pack_size());
      rhs_pack = std::max(rhs_pack, b.rhs_pack_size());
    }
    max_width = std::max(max_width, layer.ld);
    layers_.push_back(layer);
  }
  if (offset > INT_MAX) throw std::invalid_argument("Mlp: more than INT_MAX parameters");

  params_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(offset));
  grads_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(offset));
  const auto columns = static_cast<std::size_t>(max_batch_);
  activations_.emplace_back(static_cast<std::size_t>(input_size()) * columns);
  for (const Layer& layer : layers_) {
    activations_.emplace_back(static_cast<std::size_t>(layer.ld) * columns);
  }
  for (auto& d : delta_) d = AlignedBuffer<Scalar>(static_cast<std::size_t>(max_width) * columns);
  input_grad_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(input_size()) * columns);
  gemm_workspace_ = GemmWorkspace<Scalar>(lhs_pack, rhs_pack);
}

template <typename Scalar>
const typename BasicMlp<Scalar>::Layer& BasicMlp<Scalar>::layer_at(int layer) const {
  if (layer < 0 || layer >= num_layers()) {
    throw std::out_of_range("Mlp: layer " + std::to_string(layer) + " of " +
                            std::to_string(num_layers()));
  }
  return layers_[static_cast<std::size_t>(layer)];
}

template <typename Scalar>
Eigen::Map<typename BasicMlp<Scalar>::Matrix> BasicMlp<Scalar>::weight(int layer) {
  const Layer& l = layer_at(layer);
  return {params_.data() + l.weight_offset, l.out, l.in};
}
template <typename Scalar>
Eigen::Map<const typename BasicMlp<Scalar>::Matrix> BasicMlp<Scalar>::weight(int layer) const {
  const Layer& l = layer_at(layer);
  return {params_.data() + l.weight_offset, l.out, l.in};
}
template <typename Scalar>
Eigen::Map<typename BasicMlp<Scalar>::Vector> BasicMlp<Scalar>::bias(int layer) {
  const Layer& l = layer_at(layer);
  return {params_.data() + l.bias_offset, l.out};
}
template <typename Scalar>
Eigen::Map<const typename BasicMlp<Scalar>::Vector> BasicMlp<Scalar>::bias(int layer) const {
  const Layer& l = layer_at(layer);
  return {params_.data() + l.bias_offset, l.out};
}
template <typename Scalar>
Eigen::Map<typename BasicMlp<Scalar>::Matrix> BasicMlp<Scalar>::weight_grad(int layer) {
  const Layer& l = layer_at(layer);
  return {grads_.data() + l.weight_offset, l.out, l.in};
}
template <typename Scalar>
Eigen::Map<const typename BasicMlp<Scalar>::Matrix> BasicMlp<Scalar>::weight_grad(
    int layer) const {
  const Layer& l = layer_at(layer);
  return {grads_.data() + l.weight_offset, l.out, l.in};
}
template <typename Scalar>
Eigen::Map<typename BasicMlp<Scalar>::Vector> BasicMlp<Scalar>::bias_grad(int layer) {
  const Layer& l = layer_at(layer);
  return {grads_.data() + l.bias_offset, l.out};
}
template <typename Scalar>
Eigen::Map<const typename BasicMlp<Scalar>::Vector> BasicMlp<Scalar>::bias_grad(
    int layer) const {
  const Layer& l = layer_at(layer);
  return {grads_.data() + l.bias_offset, l.out};
}

template <typename Scalar>
void BasicMlp<Scalar>::swap_params(BasicMlp& other) {
  if (other.sizes_ != sizes_ || other.hidden_ != hidden_ || other.output_ != output_) {
    throw std::invalid_argument("Mlp::swap_params: the networks differ in sizes or activations");
  }
  std::swap(params_, other.params_);
}

template <typename Scalar>
void BasicMlp<Scalar>::swap_params(BasicModel<Scalar>& other) {
  auto* mlp = dynamic_cast<BasicMlp*>(&other);
  if (mlp == nullptr) throw std::invalid_argument("Mlp::swap_params: the other model is no MLP: " + other.describe());
  swap_params(*mlp);
}

template <typename Scalar>
std::vector<TensorInfo> BasicMlp<Scalar>::tensors() const {
  std::vector<TensorInfo> out;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    const std::string base = std::to_string(l);
    out.push_back({base + ".weight", {uint32_t(layer.out), uint32_t(layer.in)}, false, std::size_t(layer.weight_offset)});
    out.push_back({base + ".bias", {uint32_t(layer.out)}, false, std::size_t(layer.bias_offset)});
  }
  return out;
}

template <typename Scalar>
std::string BasicMlp<Scalar>::describe() const {
  auto name = [](Activation a) { return a == Activation::kRelu ? "relu" : a == Activation::kTanh ? "tanh" : "identity"; };
  std::string sizes;
  for (int s : sizes_) sizes += (sizes.empty() ? "" : "-") + std::to_string(s);
  return "mlp " + sizes + " (" + name(hidden_) + ", " + name(output_) + ")";
}

template <typename Scalar>
void BasicMlp<Scalar>::init_ddpg(Rng& rng, Scalar final_layer_scale) {
  if (!(final_layer_scale >= Scalar(0))) {
    throw std::invalid_argument("Mlp::init_ddpg: final_layer_scale must be >= 0");
  }
  fill_uniform(rng, final_layer_scale);
}

template <typename Scalar>
void BasicMlp<Scalar>::init_default(Rng& rng) {
  fill_uniform(rng, std::nullopt);
}

template <typename Scalar>
void BasicMlp<Scalar>::init(Rng& rng, std::optional<double> final_layer_bound) {
  if (final_layer_bound) {
    init_ddpg(rng, static_cast<Scalar>(*final_layer_bound));
  } else {
    init_default(rng);
  }
}

template <typename Scalar>
void BasicMlp<Scalar>::fill_uniform(Rng& rng, std::optional<double> final_bound) {
  for (const Layer& layer : layers_) {
    const bool final_layer = &layer == &layers_.back();
    const double bound = final_layer && final_bound ? *final_bound : 1.0 / std::sqrt(double{1.0} * layer.in);
    Scalar* w = params_.data() + layer.weight_offset;
    for (Index i = 0; i < Index{layer.in} * layer.out; ++i) {
      w[i] = static_cast<Scalar>(rng.uniform(-bound, bound));
    }
    Scalar* b = params_.data() + layer.bias_offset;
    for (Index i = 0; i < layer.out; ++i) b[i] = static_cast<Scalar>(rng.uniform(-bound, bound));
  }
}

template <typename Scalar>
typename BasicMlp<Scalar>::ConstView BasicMlp<Scalar>::forward(Eigen::Ref<const Matrix> x) {
  const Index batch = x.cols();
  if (x.rows() != input_size() || batch < 1 || batch > max_batch_) {
    throw std::invalid_argument("Mlp::forward: x is " + shape(x.rows(), batch) + ", expected " +
                                std::to_string(input_size()) + "x[1, " +
                                std::to_string(max_batch_) + "]");
  }
  batch_ = static_cast<int>(batch);
  Eigen::Map<Matrix>(activations_[0].data(), input_size(), batch) = x;
  for (std::size_t l = 0; l < layers_.size(); ++l) {
    const Layer& layer = layers_[l];
    const Scalar* w = params_.data() + layer.weight_offset;
    const Scalar* b = params_.data() + layer.bias_offset;
    const Scalar* in = activations_[l].data();
    const Index ld_in = l == 0 ? input_size() : layers_[l - 1].ld;
    Scalar* y = activations_[l + 1].data();
    // y = f(W x + b), the ReLU inside the product (a value never leaves the registers).
    const bool relu = layer.activation == Activation::kRelu;
    gemm(Op::kNoTrans, Op::kNoTrans, layer.out, batch, layer.in, w, layer.out, in, ld_in, y,
         layer.ld, layer.forward_gemm, gemm_workspace_,
         {.start = Start::kBias, .bias = b, .finish = relu ? Finish::kRelu : Finish::kNone});
    if (!relu) {
      for (Index j = 0; j < batch; ++j) activate(layer.activation, y + j * layer.ld, layer.out);
    }
  }
  return output();
}

template <typename Scalar>
typename BasicMlp<Scalar>::ConstView BasicMlp<Scalar>::output() const {
  return {activations_.back().data(), output_size(), batch_};
}

template <typename Scalar>
void BasicMlp<Scalar>::check_dy(const Eigen::Ref<const Matrix>& dy) const {
  if (batch_ == 0) throw std::logic_error("Mlp::backward before any forward");
  if (dy.rows() != output_size() || dy.cols() != batch_) {
    throw std::invalid_argument("Mlp::backward: dy is " + shape(dy.rows(), dy.cols()) +
                                ", the last forward gave " + shape(output_size(), batch_));
  }
}

template <typename Scalar>
void BasicMlp<Scalar>::backward(Eigen::Ref<const Matrix> dy) {
  check_dy(dy);
  backpropagate(dy, ParamGrads::kCompute, /*input_grad=*/false);
}

template <typename Scalar>
typename BasicMlp<Scalar>::ConstView BasicMlp<Scalar>::backward_input(
    Eigen::Ref<const Matrix> dy, ParamGrads param_grads) {
  check_dy(dy);
  backpropagate(dy, param_grads, /*input_grad=*/true);
  return {input_grad_.data(), input_size(), batch_};
}

// With g_l = dL/dz_l (z_l = W_l x_l + b_l, the pre-activation of layer l, out_l x batch):
//   g_top = dy * f'(z_top),  dW_l = g_l x_l^T,  db_l = g_l 1,
//   g_{l-1} = (W_l^T g_l) * f'(z_{l-1}),  dL/dx = W_0^T g_0.
template <typename Scalar>
void BasicMlp<Scalar>::backpropagate(const Eigen::Ref<const Matrix>& dy, ParamGrads param_grads,
                                     bool input_grad) {
  const bool with_params = param_grads == ParamGrads::kCompute;
  const Index batch = batch_;
  const int top = num_layers() - 1;
  Scalar* g = delta_[0].data();
  Scalar* g_below = delta_[1].data();

  const Layer& last = layers_[static_cast<std::size_t>(top)];
  scale_by_derivative(last.activation, dy.data(), dy.outerStride(),
                      activations_.back().data(), g, Index{last.ld}, last.out, batch,
                      with_params ? grads_.data() + last.bias_offset : nullptr);
  for (int l = top; l >= 0; --l) {
    const Layer& layer = layers_[static_cast<std::size_t>(l)];
    const Scalar* x = activations_[static_cast<std::size_t>(l)].data();  // input of layer l
    const Index ld_x = l == 0 ? input_size() : layers_[static_cast<std::size_t>(l - 1)].ld;
    const Scalar* w = params_.data() + layer.weight_offset;
    if (with_params) {
      Scalar* dw = grads_.data() + layer.weight_offset;
      gemm(Op::kNoTrans, Op::kTrans, layer.out, layer.in, batch, g, layer.ld, x, ld_x, dw,
           layer.out, layer.weight_grad_gemm, gemm_workspace_, {.start = Start::kZero});
    }
    if (l > 0) {
      // x is the activation of layer l - 1: g_{l-1} = (W^T g) * f'(x). Through a ReLU the
      // derivative and the bias gradient (the row sums) ride along with the product.
      const Layer& below = layers_[static_cast<std::size_t>(l - 1)];
      Scalar* db = with_params ? grads_.data() + below.bias_offset : nullptr;
      if (below.activation == Activation::kRelu) {
        if (db != nullptr) std::fill_n(db, below.out, Scalar(0));
        gemm(Op::kTrans, Op::kNoTrans, layer.in, batch, layer.out, w, layer.out, g, layer.ld,
             g_below, ld_x, layer.input_grad_gemm, gemm_workspace_,
             {.start = Start::kZero, .finish = Finish::kReluGate, .gate = x, .row_sums = db});
      } else {
        gemm(Op::kTrans, Op::kNoTrans, layer.in, batch, layer.out, w, layer.out, g, layer.ld,
             g_below, ld_x, layer.input_grad_gemm, gemm_workspace_, {.start = Start::kZero});
        scale_by_derivative(below.activation, g_below, ld_x, x, g_below, ld_x, layer.in, batch,
                            db);
      }
      std::swap(g, g_below);
    } else if (input_grad) {
      gemm(Op::kTrans, Op::kNoTrans, layer.in, batch, layer.out, w, layer.out, g, layer.ld,
           input_grad_.data(), layer.in, layer.input_grad_gemm, gemm_workspace_,
           {.start = Start::kZero});
    }
  }
}

template class BasicMlp<float>;
template class BasicMlp<double>;

}  // namespace polyak::nn
