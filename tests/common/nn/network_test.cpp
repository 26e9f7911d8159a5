// A network of mixed layers: gradients of a chain with every kind of layer against central
// finite differences in double, in both modes (the CarRacing document's actor, 283,026
// parameters, is checked from its config in model_test.cpp); a convolutional network learning a small supervised
// image task with Adam; BatchNorm's running statistics used in inference; refusals naming
// the layer; no allocation per call.
#include "common/nn/network.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <algorithm>
#include <string>
#include <utility>
#include <vector>

#include "common/nn/adam.h"
#include "common/rng.h"
#include "tests/support/gradient_check.h"
#include "tests/support/allocation_counter.h"

namespace polyak::nn {
namespace {

using Eigen::MatrixXd;
using K = LayerSpec::Kind;
using ::testing::HasSubstr;

// Every kind of layer: an image through two convolutions (one padded) with BatchNorm2d,
// flattened, BatchNorm1d, dense, LayerNorm, tanh, dense.
const std::vector<LayerSpec> kEveryKind = {
    {.kind = K::kConv2d, .size = 3, .kernel = 3, .stride = 2, .padding = 1},
    {.kind = K::kBatchNorm, .epsilon = 1e-3},
    {.kind = K::kRelu},
    {.kind = K::kConv2d, .size = 4, .kernel = 2, .stride = 1},
    {.kind = K::kFlatten},
    {.kind = K::kBatchNorm, .epsilon = 1e-3},
    {.kind = K::kDense, .size = 5},
    {.kind = K::kLayerNorm, .epsilon = 1e-3},
    {.kind = K::kTanh},
    {.kind = K::kDense, .size = 2},
};

void expect_gradients_match(Mode mode) {
  BasicNetwork<double> net({7, 7, 2}, kEveryKind, 4);
  EXPECT_EQ(net.output_size(), 2);
  OwnedLayerParams<double> p(net.num_params(), net.num_state());
  Rng rng(1);
  net.init_default(p.values, p.state, rng);
  for (std::size_t i = 0; i < p.state.size(); ++i) p.state[i] += rng.uniform(0.1, 0.5);  // running statistics in use
  const std::vector<double> state = p.state;
  MatrixXd x = test::random_normal(rng, net.input_size(), 4);
  const MatrixXd r = test::random_normal(rng, 2, 4);
  auto loss = [&] {
    p.state = state;  // a training forward moves them; the loss does not read them
    return (net.forward(p.view(), x, mode).array() * r.array()).sum();
  };
  (void)loss();
  const MatrixXd dx = net.backward_input(p.view(), r, ParamGrads::kCompute);
  const std::vector<double> grads = p.grads;
  test::expect_central_differences(grads.data(), p.values.data(), grads.size(), loss, "parameter");
  test::expect_central_differences(dx.data(), x.data(), std::size_t(x.size()), loss, "input");
}

TEST(NetworkTest, TrainingGradientsOfEveryKindOfLayerMatchFiniteDifferences) { expect_gradients_match(Mode::kTrain); }

TEST(NetworkTest, InferenceGradientsMatchFiniteDifferences) { expect_gradients_match(Mode::kEval); }

// backward() (a learner's update, which reads no dL/dx) gives the parameter gradients
// backward_input gives, bit for bit, whether the first layer with parameters is a
// convolution after pixels on a frame stack, a dense layer, or a batch_norm.
TEST(NetworkTest, BackwardWithoutTheInputGradientGivesTheSameParameterGradients) {
  std::vector<LayerSpec> pixels_first = kEveryKind;
  pixels_first.insert(pixels_first.begin(), {.kind = K::kPixels});
  const std::vector<LayerSpec> dense_first = {{.kind = K::kDense, .size = 6}, {.kind = K::kRelu}, {.kind = K::kDense, .size = 2}};
  const std::vector<LayerSpec> norm_first = {{.kind = K::kBatchNorm}, {.kind = K::kDense, .size = 2}};
  const std::vector<std::pair<ImageShape, std::vector<LayerSpec>>> cases = {
      {{7, 7, 1, 2}, pixels_first}, {{1, 1, 9}, dense_first}, {{1, 1, 9}, norm_first}};
  for (const auto& [shape, layers] : cases) {
    BasicNetwork<double> net(shape, layers, 5);
    OwnedLayerParams<double> p(net.num_params(), net.num_state());
    Rng rng(4);
    net.init_default(p.values, p.state, rng);
    const std::vector<double> state = p.state;
    const MatrixXd x = test::random_normal(rng, net.input_size(), 5) * 40.0, r = test::random_normal(rng, 2, 5);
    (void)net.forward(p.view(), x, Mode::kTrain);
    (void)net.backward_input(p.view(), r, ParamGrads::kCompute);
    const std::vector<double> expected = p.grads;
    std::fill(p.grads.begin(), p.grads.end(), -7.0);
    p.state = state;
    (void)net.forward(p.view(), x, Mode::kTrain);
    net.backward(p.view(), r);
    EXPECT_EQ(p.grads, expected) << describe(layers[0]);
  }
}

// 8 x 8 images holding one bright bar of 4 pixels, horizontal or vertical, anywhere, on noise;
// the network says which (+1 or -1). Untrained it is right about half the time (130 of 256
// with a learning rate of 0); trained for 600 batches, 256 of 256 here.
TEST(NetworkTest, AConvolutionalNetworkLearnsASmallImageTask) {
  constexpr int kBatch = 32;
  const std::vector<LayerSpec> layers = {
      {.kind = K::kConv2d, .size = 8, .kernel = 3, .stride = 1, .padding = 1}, {.kind = K::kRelu},
      {.kind = K::kConv2d, .size = 8, .kernel = 3, .stride = 2}, {.kind = K::kBatchNorm}, {.kind = K::kRelu},
      {.kind = K::kDense, .size = 16}, {.kind = K::kRelu}, {.kind = K::kDense, .size = 1}, {.kind = K::kTanh},
  };
  Network net({8, 8, 1}, layers, kBatch);
  OwnedLayerParams<float> p(net.num_params(), net.num_state());
  Rng rng(7);
  net.init_default(p.values, p.state, rng);
  Adam adam(net.num_params(), {.learning_rate = 3e-3});
  auto make_batch = [&](Eigen::MatrixXf& x, Eigen::MatrixXf& y) {
    for (int j = 0; j < kBatch; ++j) {
      const bool horizontal = rng.uniform() < 0.5;
      const int at = int(rng.uniform() * 8), from = int(rng.uniform() * 4);
      for (int i = 0; i < 64; ++i) x(i, j) = float(0.2 * rng.uniform());
      for (int k = 0; k < 4; ++k) x(horizontal ? at * 8 + from + k : (from + k) * 8 + at, j) = 1.0f;
      y(0, j) = horizontal ? 1.0f : -1.0f;
    }
  };
  Eigen::MatrixXf x(64, kBatch), y(1, kBatch);
  for (int step = 0; step < 600; ++step) {
    make_batch(x, y);
    const Eigen::MatrixXf out = net.forward(p.view(), x, Mode::kTrain);
    net.backward_input(p.view(), (out - y) / float(kBatch), ParamGrads::kCompute);
    adam.step(p.values, p.grads);
  }
  int right = 0;
  for (int b = 0; b < 8; ++b) {  // 256 new images, in inference mode (running statistics)
    make_batch(x, y);
    const Eigen::MatrixXf out = net.forward(p.view(), x, Mode::kEval);
    for (int j = 0; j < kBatch; ++j) right += (out(0, j) > 0) == (y(0, j) > 0);
  }
  EXPECT_GE(right, 245) << "of 256";
}

TEST(LayerTextTest, EveryLayerReadsBackFromItsDescription) {
  const std::vector<LayerSpec> specs = {
      {.kind = K::kDense, .size = 400},
      {.kind = K::kConv2d, .size = 32, .kernel = 3, .stride = 2, .padding = 1},
      {.kind = K::kBatchNorm},
      {.kind = K::kBatchNorm, .momentum = 0.01, .epsilon = 1e-3},
      {.kind = K::kLayerNorm},
      {.kind = K::kLayerNorm, .epsilon = 1e-6},
      {.kind = K::kRelu}, {.kind = K::kTanh}, {.kind = K::kFlatten},
  };
  for (const LayerSpec& s : specs) {
    SCOPED_TRACE(describe(s));
    EXPECT_EQ(parse_layer(describe(s)), s);
  }
  EXPECT_EQ(describe(specs[3]), "batch_norm(momentum 0.01, epsilon 0.001)");
  EXPECT_EQ(describe(specs[2]), "batch_norm");
  EXPECT_EQ(parse_layer("  conv2d( 8 , kernel 4 )"), (LayerSpec{.kind = K::kConv2d, .size = 8, .kernel = 4}));
  EXPECT_EQ(parse_layer("batch_norm(epsilon 1e-3, momentum 0.5)"),
            (LayerSpec{.kind = K::kBatchNorm, .momentum = 0.5, .epsilon = 1e-3}));
}

TEST(LayerTextTest, BadTextIsRefusedNamingItWhatIsWrongAndTheForms) {
  auto refusal = [](const char* text) {
    try {
      (void)parse_layer(text);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(refusal("dense"), HasSubstr("layer 'dense': dense takes one argument, its units; layers are dense(UNITS), dense(out) (the output layer), conv2d("));
  EXPECT_THAT(refusal("dense(4x)"), HasSubstr("units must be an integer, got '4x'"));
  EXPECT_THAT(refusal("conv2d(8, kernal 3)"), HasSubstr("unknown argument 'kernal 3'"));
  EXPECT_THAT(refusal("conv2d(8, stride 2)"), HasSubstr("conv2d needs a kernel"));
  EXPECT_THAT(refusal("conv2d(8, kernel 3, kernel 4)"), HasSubstr("unknown argument 'kernel 4'"));
  EXPECT_THAT(refusal("conv2d(8, kernel)"), HasSubstr("'kernel' needs a value"));
  EXPECT_THAT(refusal("batch_norm(momentum fast)"), HasSubstr("momentum must be a number, got 'fast'"));
  EXPECT_THAT(refusal("layer_norm(momentum 0.1)"), HasSubstr("unknown argument 'momentum 0.1'"));
  EXPECT_THAT(refusal("relu(1)"), HasSubstr("relu takes no arguments"));
  EXPECT_THAT(refusal("relu()"), HasSubstr("empty parentheses"));
  EXPECT_THAT(refusal("dense(4"), HasSubstr("no closing ')'"));
  EXPECT_THAT(refusal("gelu"), HasSubstr("unknown layer 'gelu'"));
}

TEST(NetworkTest, RefusalsNameTheLayer) {
  auto refusal = [](ImageShape in, std::vector<LayerSpec> layers) {
    try {
      Network net(in, layers, 4);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(refusal({1, 1, 10}, {{.kind = K::kDense, .size = 4}, {.kind = K::kConv2d, .size = 2, .kernel = 1}}),
              HasSubstr("Network: layer 1, conv2d(2, kernel 1, stride 1, padding 0): needs an image, not a vector of 4"));
  EXPECT_THAT(refusal({4, 4, 1}, {{.kind = K::kFlatten}}), HasSubstr("layer 0, flatten: cannot come first"));
  EXPECT_THAT(refusal({4, 4, 1}, {{.kind = K::kConv2d, .size = 2, .kernel = 5}}), HasSubstr("does not fit the input"));
  EXPECT_THAT(refusal({4, 4, 1}, {{.kind = K::kDense, .size = 0}}), HasSubstr("layer 0, dense(0)"));
  EXPECT_THAT(refusal({4, 4, 1}, {}), HasSubstr("no layers"));
  Network net({4, 4, 1}, {{.kind = K::kDense, .size = 3}}, 4);
  OwnedLayerParams<float> wrong(net.num_params() + 1, 0);
  EXPECT_THROW(net.forward(wrong.view(), Eigen::MatrixXf::Zero(16, 2), Mode::kEval), std::invalid_argument);
}

TEST(NetworkTest, ForwardAndBackwardAllocateNothing) {
  Network net({9, 9, 2}, kEveryKind, 16);
  OwnedLayerParams<float> p(net.num_params(), net.num_state());
  Rng rng(3);
  net.init_default(p.values, p.state, rng);
  const Eigen::MatrixXf x = Eigen::MatrixXf::Random(net.input_size(), 16), dy = Eigen::MatrixXf::Random(2, 16);
  (void)net.forward(p.view(), x, Mode::kTrain);
  (void)net.backward_input(p.view(), dy);
  AllocationCounter counter;
  for (int i = 0; i < 3; ++i) {
    (void)net.forward(p.view(), x, Mode::kTrain);
    (void)net.backward_input(p.view(), dy, ParamGrads::kCompute);
    (void)net.forward(p.view(), x, Mode::kTrain);
    net.backward(p.view(), dy);
    (void)net.forward(p.view(), x.leftCols(3), Mode::kEval);
  }
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::nn
