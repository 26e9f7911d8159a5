// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/dense.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::nn {

using Eigen::Index;

template <typename Scalar>
BasicDense<Scalar>::BasicDense(int in, int out, int max_batch) : in_(in), out_(out), max_batch_(max_batch) {
  if (in < 1 || out < 1 || max_batch < 1) {
    throw std::invalid_argument("Dense: in, out and max_batch must be >= 1, got " + std::to_string(in) + ", " +
                                std::to_string(out) + ", " + std::to_string(max_batch));
  }
  const auto b = static_cast<std::size_t>(max_batch);
  x_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(in) * b);
  dx_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(in) * b);
  y_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(out) * b);
  dy_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(out) * b);
  forward_gemm_ = gemm_blocking<Scalar>(out, max_batch, in);
  weight_grad_gemm_ = gemm_blocking<Scalar>(out, in, max_batch);
  input_grad_gemm_ = gemm_blocking<Scalar>(in, max_batch, out);
  workspace_ = GemmWorkspace<Scalar>({forward_gemm_, weight_grad_gemm_, input_grad_gemm_});
}

template <typename Scalar>
void BasicDense<Scalar>::init_uniform(std::span<Scalar> values, Rng& rng, std::optional<double> bound) const {
  check_sizes("Dense", values.size(), std::size_t(num_params()), 0, 0);
  const double b = bound ? *bound : 1.0 / std::sqrt(double(in_));
  for (Scalar& v : values) v = static_cast<Scalar>(rng.uniform(-b, b));
}

template <typename Scalar>
typename BasicDense<Scalar>::ConstView BasicDense<Scalar>::forward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> x,
                                                                   Mode) {
  check_sizes("Dense", p.values.size(), std::size_t(num_params()), p.state.size(), 0);
  if (x.rows() != in_ || x.cols() < 1 || x.cols() > max_batch_) {
    throw std::invalid_argument("Dense::forward: x is " + std::to_string(x.rows()) + "x" + std::to_string(x.cols()) +
                                ", expected " + std::to_string(in_) + " x [1, " + std::to_string(max_batch_) + "]");
  }
  batch_ = static_cast<int>(x.cols());
  for (Index j = 0; j < batch_; ++j) std::copy_n(x.data() + j * x.outerStride(), in_, x_.data() + j * in_);
  const Scalar* w = p.values.data();
  gemm<Scalar>(Op::kNoTrans, Op::kNoTrans, out_, batch_, in_, w, out_, x_.data(), in_, y_.data(), out_, forward_gemm_,
               workspace_, {.start = Start::kBias, .bias = w + Index(out_) * in_});
  return ConstView(y_.data(), out_, batch_);
}

template <typename Scalar>
void BasicDense<Scalar>::check_backward(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy) const {
  check_sizes("Dense", p.values.size(), std::size_t(num_params()), p.state.size(), 0);
  if (batch_ == 0) throw std::logic_error("Dense::backward_input before any forward");
  if (dy.rows() != out_ || dy.cols() != batch_) {
    throw std::invalid_argument("Dense::backward_input: dy is " + std::to_string(dy.rows()) + "x" +
                                std::to_string(dy.cols()) + ", expected " + std::to_string(out_) + "x" + std::to_string(batch_));
  }
}

template <typename Scalar>
void BasicDense<Scalar>::weight_grads(const LayerParams<Scalar>& p) {
  check_grads("Dense", p.grads.size(), std::size_t(num_params()));
  Scalar* dw = p.grads.data();
  gemm<Scalar>(Op::kNoTrans, Op::kTrans, out_, in_, batch_, dy_.data(), out_, x_.data(), in_, dw, out_,
               weight_grad_gemm_, workspace_, {.start = Start::kZero});
  Scalar* db = dw + Index(out_) * in_;
  std::fill_n(db, out_, Scalar(0));
  for (Index j = 0; j < batch_; ++j) {
    for (int o = 0; o < out_; ++o) db[o] += dy_.data()[j * out_ + o];
  }
}

template <typename Scalar>
typename BasicDense<Scalar>::ConstView BasicDense<Scalar>::backward_input(const LayerParams<Scalar>& p,
                                                                          Eigen::Ref<const Matrix> dy,
                                                                          ParamGrads param_grads) {
  check_backward(p, dy);
  for (Index j = 0; j < batch_; ++j) std::copy_n(dy.data() + j * dy.outerStride(), out_, dy_.data() + j * out_);
  if (param_grads == ParamGrads::kCompute) weight_grads(p);
  gemm<Scalar>(Op::kTrans, Op::kNoTrans, in_, batch_, out_, p.values.data(), out_, dy_.data(), out_, dx_.data(), in_,
               input_grad_gemm_, workspace_, {.start = Start::kZero});
  return ConstView(dx_.data(), in_, batch_);
}

template <typename Scalar>
void BasicDense<Scalar>::backward_params(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy) {
  check_backward(p, dy);
  for (Index j = 0; j < batch_; ++j) std::copy_n(dy.data() + j * dy.outerStride(), out_, dy_.data() + j * out_);
  weight_grads(p);
}

template class BasicDense<float>;
template class BasicDense<double>;

}  // namespace polyak::nn
