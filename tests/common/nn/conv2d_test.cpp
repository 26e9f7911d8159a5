// The convolution layer: its forward pass against a direct convolution written from the
// definition, its gradients (weights, bias, input) against central finite differences in
// double, the output shapes of the CarRacing document's trunk (96 x 96 x 1 -> 24 x 24 x 4 ->
// 11 x 11 x 8 -> 4 x 4 x 12: kernels of 4, strides 4, 2, 2, no padding, the only square
// kernels that give its 283,026 actor parameters), refusals, and no allocation per call.
#include "common/nn/conv2d.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <string>
#include <vector>

#include "common/rng.h"
#include "tests/support/gradient_check.h"
#include "tests/support/allocation_counter.h"

namespace polyak::nn {
namespace {

using Eigen::MatrixXd;
using ::testing::HasSubstr;

// y[b](oy, ox, o) = b_o + sum over (ky, kx, c) of W(o, (ky k + kx) C + c) x[b](iy, ix, c),
// iy = oy stride - padding + ky (likewise x), zero outside the image: the definition.
MatrixXd direct_convolution(const BasicConv2d<double>& conv, const std::vector<double>& params, const MatrixXd& x) {
  const ImageShape in = conv.input_shape(), out = conv.output_shape();
  const Conv2dOptions& o = conv.options();
  const int field = o.kernel * o.kernel * in.channels;
  const double* w = params.data();
  const double* bias = w + o.out_channels * field;
  MatrixXd y(out.size(), x.cols());
  for (Eigen::Index b = 0; b < x.cols(); ++b) {
    for (int oy = 0; oy < out.height; ++oy) {
      for (int ox = 0; ox < out.width; ++ox) {
        for (int oc = 0; oc < o.out_channels; ++oc) {
          double sum = bias[oc];
          for (int ky = 0; ky < o.kernel; ++ky) {
            for (int kx = 0; kx < o.kernel; ++kx) {
              const int iy = oy * o.stride - o.padding + ky, ix = ox * o.stride - o.padding + kx;
              if (iy < 0 || iy >= in.height || ix < 0 || ix >= in.width) continue;
              for (int c = 0; c < in.channels; ++c) {
                sum += w[oc + o.out_channels * ((ky * o.kernel + kx) * in.channels + c)] *
                       x((iy * in.width + ix) * in.channels + c, b);
              }
            }
          }
          y((oy * out.width + ox) * out.channels + oc, b) = sum;
        }
      }
    }
  }
  return y;
}

struct Case {
  ImageShape in;
  Conv2dOptions options;
  int batch;
};

const std::vector<Case> kCases = {
    {{7, 6, 2}, {.out_channels = 3, .kernel = 3, .stride = 1, .padding = 0}, 3},
    {{8, 9, 3}, {.out_channels = 4, .kernel = 3, .stride = 2, .padding = 1}, 2},
    {{11, 11, 8}, {.out_channels = 12, .kernel = 4, .stride = 2, .padding = 0}, 2},  // drops a row and a column
    {{5, 5, 1}, {.out_channels = 2, .kernel = 5, .stride = 3, .padding = 2}, 4},
    {{4, 4, 20}, {.out_channels = 17, .kernel = 1, .stride = 1, .padding = 0}, 3},
};

TEST(Conv2dTest, ForwardIsTheDirectConvolution) {
  for (const Case& c : kCases) {
    SCOPED_TRACE(std::to_string(c.in.height) + "x" + std::to_string(c.in.width) + "x" + std::to_string(c.in.channels));
    BasicConv2d<double> conv(c.in, c.options, c.batch);
    OwnedLayerParams<double> p(conv.num_params(), conv.num_state());
    Rng rng(1);
    conv.init_default(p.values, rng);
    const MatrixXd x = test::random_normal(rng, c.in.size(), c.batch);
    const MatrixXd y = conv.forward(p.view(), x);
    EXPECT_LT((y - direct_convolution(conv, p.values, x)).cwiseAbs().maxCoeff(), 1e-12);
  }
}

// L = sum(r .* y) for a fixed random r: dL/dy = r. Each gradient against (L(p + h) - L(p - h)) / 2h.
TEST(Conv2dTest, GradientsMatchCentralFiniteDifferences) {
  for (const Case& c : kCases) {
    SCOPED_TRACE(std::to_string(c.in.height) + "x" + std::to_string(c.in.width) + "x" + std::to_string(c.in.channels));
    BasicConv2d<double> conv(c.in, c.options, c.batch);
    OwnedLayerParams<double> params(conv.num_params(), conv.num_state());
    Rng rng(2);
    conv.init_default(params.values, rng);
    MatrixXd x = test::random_normal(rng, c.in.size(), c.batch);
    const MatrixXd r = test::random_normal(rng, conv.output_shape().size(), c.batch);
    auto loss = [&] { return (conv.forward(params.view(), x).array() * r.array()).sum(); };
    (void)loss();
    const MatrixXd dx = conv.backward_input(params.view(), r, ParamGrads::kCompute);
    const std::vector<double> grads = params.grads;
    test::expect_central_differences(grads.data(), params.values.data(), grads.size(), loss, "parameter");
    test::expect_central_differences(dx.data(), x.data(), std::size_t(x.size()), loss, "input");
  }
}

TEST(Conv2dTest, SkippingTheParameterGradientsLeavesThemAndGivesTheSameInputGradient) {
  const Case& c = kCases[1];
  BasicConv2d<double> conv(c.in, c.options, c.batch);
  OwnedLayerParams<double> p(conv.num_params(), conv.num_state());
  Rng rng(3);
  conv.init_default(p.values, rng);
  const MatrixXd x = test::random_normal(rng, c.in.size(), c.batch);
  const MatrixXd r = test::random_normal(rng, conv.output_shape().size(), c.batch);
  (void)conv.forward(p.view(), x);
  const MatrixXd with = conv.backward_input(p.view(), r, ParamGrads::kCompute);
  const std::vector<double> grads = p.grads;
  const MatrixXd without = conv.backward_input(p.view(), r, ParamGrads::kSkip);
  EXPECT_EQ(with, without);
  EXPECT_EQ(p.grads, grads);
}

TEST(Conv2dTest, TheCarRacingDocumentsTrunkHasItsShapesAndParameterCounts) {
  const Conv2d c1({96, 96, 1}, {.out_channels = 4, .kernel = 4, .stride = 4}, 64);
  const Conv2d c2(c1.output_shape(), {.out_channels = 8, .kernel = 4, .stride = 2}, 64);
  const Conv2d c3(c2.output_shape(), {.out_channels = 12, .kernel = 4, .stride = 2}, 64);
  EXPECT_EQ(c1.output_shape(), (ImageShape{24, 24, 4}));
  EXPECT_EQ(c2.output_shape(), (ImageShape{11, 11, 8}));
  EXPECT_EQ(c3.output_shape(), (ImageShape{4, 4, 12}));
  EXPECT_EQ(c3.output_shape().size(), 192);
  EXPECT_EQ(c1.num_params(), 68);
  EXPECT_EQ(c2.num_params(), 520);
  EXPECT_EQ(c3.num_params(), 1548);
}

TEST(Conv2dTest, RefusalsNameTheValueAndWhatIsAllowed) {
  auto refusal = [](ImageShape in, Conv2dOptions o, int max_batch = 1) {
    try {
      Conv2d conv(in, o, max_batch);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(refusal({8, 8, 0}, {}), HasSubstr("Conv2d on 8 x 8 x 0: the input's height, width and channels must be >= 1"));
  EXPECT_THAT(refusal({8, 8, 1}, {.kernel = 0}), HasSubstr("kernel must be >= 1, got 0"));
  EXPECT_THAT(refusal({8, 8, 1}, {.stride = 0}), HasSubstr("stride must be >= 1, got 0"));
  EXPECT_THAT(refusal({8, 8, 1}, {.out_channels = 0}), HasSubstr("out_channels must be >= 1, got 0"));
  EXPECT_THAT(refusal({8, 8, 1}, {.kernel = 3, .padding = 3}), HasSubstr("padding must be in [0, kernel - 1] = [0, 2], got 3"));
  EXPECT_THAT(refusal({4, 8, 1}, {.kernel = 5}), HasSubstr("a kernel of 5 does not fit the input padded by 0"));
  EXPECT_THAT(refusal({8, 8, 1}, {}, 0), HasSubstr("max_batch 0 < 1"));
  Conv2d conv({6, 6, 2}, {.out_channels = 3}, 4);
  OwnedLayerParams<float> p(conv.num_params(), conv.num_state());
  EXPECT_THROW(conv.backward_input(p.view(), Eigen::MatrixXf::Zero(48, 1)), std::logic_error);
  EXPECT_THROW(conv.forward(p.view(), Eigen::MatrixXf::Zero(71, 2)), std::invalid_argument);
  EXPECT_THROW(conv.forward(p.view(), Eigen::MatrixXf::Zero(72, 5)), std::invalid_argument);
  OwnedLayerParams<float> short_params(conv.num_params() - 1, 0);
  try {
    (void)conv.forward(short_params.view(), Eigen::MatrixXf::Zero(72, 2));
    ADD_FAILURE() << "ran on too few parameters";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("Conv2d: given 56 parameters and 0 state values, it has 57 and 0"));
  }
  (void)conv.forward(p.view(), Eigen::MatrixXf::Zero(72, 2));
  EXPECT_THROW(conv.backward_input(p.view(), Eigen::MatrixXf::Zero(48, 1)), std::invalid_argument);
}

TEST(Conv2dTest, ForwardAndBackwardAllocateNothing) {
  Conv2d conv({24, 24, 4}, {.out_channels = 8, .kernel = 4, .stride = 2}, 64);
  OwnedLayerParams<float> p(conv.num_params(), conv.num_state());
  Rng rng(4);
  conv.init_default(p.values, rng);
  const Eigen::MatrixXf x = Eigen::MatrixXf::Random(conv.input_shape().size(), 64);
  const Eigen::MatrixXf dy = Eigen::MatrixXf::Random(conv.output_shape().size(), 64);
  (void)conv.forward(p.view(), x);
  (void)conv.backward_input(p.view(), dy);
  AllocationCounter counter;
  for (int i = 0; i < 3; ++i) {
    (void)conv.forward(p.view(), x);
    (void)conv.backward_input(p.view(), dy, ParamGrads::kCompute);
    (void)conv.backward_input(p.view(), dy.leftCols(64), ParamGrads::kSkip);
  }
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::nn
