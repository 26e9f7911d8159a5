// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/conv2d.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::nn {
namespace {

using Eigen::Index;

std::string describe(const ImageShape& s) {
  return std::to_string(s.height) + " x " + std::to_string(s.width) + " x " + std::to_string(s.channels);
}

// floor((in + 2 padding - kernel) / stride) + 1, or 0 when the kernel does not fit.
int output_side(int in, const Conv2dOptions& o) {
  const int span = in + 2 * o.padding - o.kernel;
  return span < 0 ? 0 : span / o.stride + 1;
}

ImageShape checked_output(const ImageShape& in, const Conv2dOptions& o) {
  auto refuse = [&](const std::string& what) {
    throw std::invalid_argument("Conv2d on " + describe(in) + ": " + what);
  };
  if (in.height < 1 || in.width < 1 || in.channels < 1) refuse("the input's height, width and channels must be >= 1");
  if (o.out_channels < 1) refuse("out_channels must be >= 1, got " + std::to_string(o.out_channels));
  if (o.kernel < 1) refuse("kernel must be >= 1, got " + std::to_string(o.kernel));
  if (o.stride < 1) refuse("stride must be >= 1, got " + std::to_string(o.stride));
  if (o.padding < 0 || o.padding >= o.kernel) {
    refuse("padding must be in [0, kernel - 1] = [0, " + std::to_string(o.kernel - 1) + "], got " + std::to_string(o.padding));
  }
  const ImageShape out{output_side(in.height, o), output_side(in.width, o), o.out_channels};
  if (out.height < 1 || out.width < 1) {
    refuse("a kernel of " + std::to_string(o.kernel) + " does not fit the input padded by " + std::to_string(o.padding));
  }
  return out;
}

}  // namespace

template <typename Scalar>
BasicConv2d<Scalar>::BasicConv2d(ImageShape input, Conv2dOptions options, int max_batch)
    : in_(input), out_(checked_output(input, options)), opt_(options), max_batch_(max_batch) {
  if (max_batch < 1) throw std::invalid_argument("Conv2d: max_batch " + std::to_string(max_batch) + " < 1");
  const auto n = static_cast<std::size_t>(pixels()) * static_cast<std::size_t>(max_batch);
  const auto f = static_cast<std::size_t>(field());
  const auto oc = static_cast<std::size_t>(opt_.out_channels);
  cols_ = AlignedBuffer<Scalar>(f * n);
  dcols_ = AlignedBuffer<Scalar>(f * n);
  y_ = AlignedBuffer<Scalar>(oc * n);
  dy_ = AlignedBuffer<Scalar>(oc * n);
  dx_ = AlignedBuffer<Scalar>(static_cast<std::size_t>(in_.size()) * static_cast<std::size_t>(max_batch));
  const Index cols = static_cast<Index>(n);
  forward_gemm_ = gemm_blocking<Scalar>(opt_.out_channels, cols, field());
  weight_grad_gemm_ = gemm_blocking<Scalar>(opt_.out_channels, field(), cols);
  input_grad_gemm_ = gemm_blocking<Scalar>(field(), cols, opt_.out_channels);
  workspace_ = GemmWorkspace<Scalar>({forward_gemm_, weight_grad_gemm_, input_grad_gemm_});
}

template <typename Scalar>
void BasicConv2d<Scalar>::init_default(std::span<Scalar> values, Rng& rng) const {
  check_sizes("Conv2d", values.size(), std::size_t(num_params()), 0, 0);
  const double bound = 1.0 / std::sqrt(double(field()));
  for (Scalar& v : values) v = static_cast<Scalar>(rng.uniform(-bound, bound));
}

template <typename Scalar>
void BasicConv2d<Scalar>::im2col(const Scalar* x, Index ldx, int batch) {
  const int k = opt_.kernel, c = in_.channels, f = field();
  Scalar* col = cols_.data();
  for (int b = 0; b < batch; ++b) {
    const Scalar* image = x + b * ldx;
    for (int oy = 0; oy < out_.height; ++oy) {
      for (int ox = 0; ox < out_.width; ++ox, col += f) {
        Scalar* dst = col;
        const int ix0 = ox * opt_.stride - opt_.padding;
        const bool inside = ix0 >= 0 && ix0 + k <= in_.width;  // the kernel's row lies in the image
        for (int ky = 0; ky < k; ++ky) {
          const int iy = oy * opt_.stride - opt_.padding + ky;
          if (iy < 0 || iy >= in_.height) {
            std::fill_n(dst, k * c, Scalar(0));
            dst += k * c;
            continue;
          }
          const Scalar* row = image + Index(iy) * in_.width * c;
          if (inside) {  // k pixels of c channels side by side: one copy
            std::copy_n(row + Index(ix0) * c, k * c, dst);
            dst += k * c;
            continue;
          }
          for (int kx = 0; kx < k; ++kx, dst += c) {
            const int ix = ix0 + kx;
            if (ix < 0 || ix >= in_.width) {
              std::fill_n(dst, c, Scalar(0));
            } else {
              std::copy_n(row + Index(ix) * c, c, dst);
            }
          }
        }
      }
    }
  }
}

template <typename Scalar>
void BasicConv2d<Scalar>::col2im(int batch) {
  const int k = opt_.kernel, c = in_.channels, f = field();
  std::fill_n(dx_.data(), static_cast<std::size_t>(in_.size()) * static_cast<std::size_t>(batch), Scalar(0));
  const Scalar* col = dcols_.data();
  for (int b = 0; b < batch; ++b) {
    Scalar* image = dx_.data() + Index(b) * in_.size();
    for (int oy = 0; oy < out_.height; ++oy) {
      for (int ox = 0; ox < out_.width; ++ox, col += f) {
        const Scalar* src = col;
        const int ix0 = ox * opt_.stride - opt_.padding;
        const bool inside = ix0 >= 0 && ix0 + k <= in_.width;
        for (int ky = 0; ky < k; ++ky) {
          const int iy = oy * opt_.stride - opt_.padding + ky;
          if (iy < 0 || iy >= in_.height) {  // padding
            src += k * c;
            continue;
          }
          Scalar* row = image + Index(iy) * in_.width * c;
          if (inside) {  // k pixels of c channels side by side
            Scalar* dst = row + Index(ix0) * c;
            for (int i = 0; i < k * c; ++i) dst[i] += src[i];
            src += k * c;
            continue;
          }
          for (int kx = 0; kx < k; ++kx, src += c) {
            const int ix = ix0 + kx;
            if (ix < 0 || ix >= in_.width) continue;  // padding
            Scalar* dst = row + Index(ix) * c;
            for (int ch = 0; ch < c; ++ch) dst[ch] += src[ch];
          }
        }
      }
    }
  }
}

template <typename Scalar>
typename BasicConv2d<Scalar>::ConstView BasicConv2d<Scalar>::forward(const LayerParams<Scalar>& p,
                                                                     Eigen::Ref<const Matrix> x, Mode) {
  check_sizes("Conv2d", p.values.size(), std::size_t(num_params()), p.state.size(), 0);
  if (x.rows() != in_.size() || x.cols() < 1 || x.cols() > max_batch_) {
    throw std::invalid_argument("Conv2d::forward: x is " + std::to_string(x.rows()) + "x" + std::to_string(x.cols()) +
                                ", expected " + std::to_string(in_.size()) + " (" + describe(in_) + ") x [1, " +
                                std::to_string(max_batch_) + "]");
  }
  batch_ = static_cast<int>(x.cols());
  im2col(x.data(), x.outerStride(), batch_);
  const Index n = Index(pixels()) * batch_;
  const Scalar* w = p.values.data();
  const Scalar* bias = w + Index(opt_.out_channels) * field();
  gemm<Scalar>(Op::kNoTrans, Op::kNoTrans, opt_.out_channels, n, field(), w, opt_.out_channels, cols_.data(), field(),
               y_.data(), opt_.out_channels, forward_gemm_, workspace_, {.start = Start::kBias, .bias = bias});
  return ConstView(y_.data(), out_.size(), batch_);
}

template <typename Scalar>
const Scalar* BasicConv2d<Scalar>::contiguous_dy(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy) {
  check_sizes("Conv2d", p.values.size(), std::size_t(num_params()), p.state.size(), 0);
  if (batch_ == 0) throw std::logic_error("Conv2d::backward_input before any forward");
  if (dy.rows() != out_.size() || dy.cols() != batch_) {
    throw std::invalid_argument("Conv2d::backward_input: dy is " + std::to_string(dy.rows()) + "x" +
                                std::to_string(dy.cols()) + ", expected " + std::to_string(out_.size()) + "x" +
                                std::to_string(batch_));
  }
  // dY as (out_channels x pixels batch): the columns of dy one after another.
  if (dy.outerStride() == dy.rows()) return dy.data();
  for (Index j = 0; j < dy.cols(); ++j) std::copy_n(dy.data() + j * dy.outerStride(), dy.rows(), dy_.data() + j * dy.rows());
  return dy_.data();
}

template <typename Scalar>
void BasicConv2d<Scalar>::weight_grads(const LayerParams<Scalar>& p, const Scalar* g) {
  check_grads("Conv2d", p.grads.size(), std::size_t(num_params()));
  const int oc = opt_.out_channels;
  const Index n = Index(pixels()) * batch_;
  Scalar* dw = p.grads.data();
  gemm<Scalar>(Op::kNoTrans, Op::kTrans, oc, field(), n, g, oc, cols_.data(), field(), dw, oc, weight_grad_gemm_,
               workspace_, {.start = Start::kZero});
  Scalar* db = dw + Index(oc) * field();
  std::fill_n(db, oc, Scalar(0));
  for (Index j = 0; j < n; ++j) {
    for (int o = 0; o < oc; ++o) db[o] += g[j * oc + o];
  }
}

template <typename Scalar>
typename BasicConv2d<Scalar>::ConstView BasicConv2d<Scalar>::backward_input(const LayerParams<Scalar>& p,
                                                                            Eigen::Ref<const Matrix> dy,
                                                                            ParamGrads param_grads) {
  const Scalar* g = contiguous_dy(p, dy);
  if (param_grads == ParamGrads::kCompute) weight_grads(p, g);
  const int oc = opt_.out_channels;
  gemm<Scalar>(Op::kTrans, Op::kNoTrans, field(), Index(pixels()) * batch_, oc, p.values.data(), oc, g, oc,
               dcols_.data(), field(), input_grad_gemm_, workspace_, {.start = Start::kZero});
  col2im(batch_);
  return ConstView(dx_.data(), in_.size(), batch_);
}

template <typename Scalar>
void BasicConv2d<Scalar>::backward_params(const LayerParams<Scalar>& p, Eigen::Ref<const Matrix> dy) {
  weight_grads(p, contiguous_dy(p, dy));
}

template class BasicConv2d<float>;
template class BasicConv2d<double>;

}  // namespace polyak::nn
