// Batch normalisation: training-mode outputs against the batch statistics computed here,
// the running statistics' update with the unbiased variance, inference with the running
// statistics (and the difference between the two modes), gradients in both modes against
// central finite differences in double (in training mode through the batch's mean and
// variance), per-channel statistics over channels-last pixels, refusals, no allocation.
#include "common/nn/batch_norm.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <string>
#include <vector>

#include "common/rng.h"
#include "tests/support/gradient_check.h"
#include "tests/support/allocation_counter.h"

namespace polyak::nn {
namespace {

using Eigen::MatrixXd;
using ::testing::HasSubstr;

// A layer with its own buffers: gamma and beta random, the running statistics at their start.
struct Bn {
  Bn(int features, int channels, BatchNormOptions o, int max_batch, Rng& rng)
      : layer(features, channels, o, max_batch), p(layer.num_params(), layer.num_state()) {
    layer.init_default(p.values, p.state);
    for (double& v : p.values) v = rng.uniform(0.5, 1.5);
  }
  MatrixXd forward(const MatrixXd& x, Mode mode) { return layer.forward(p.view(), x, mode); }
  MatrixXd backward(const MatrixXd& dy) { return layer.backward_input(p.view(), dy, ParamGrads::kCompute); }
  double gamma(int k) const { return p.values[std::size_t(k)]; }
  double beta(int k) const { return p.values[std::size_t(layer.channels() + k)]; }
  double running_mean(int k) const { return p.state[std::size_t(k)]; }
  double running_var(int k) const { return p.state[std::size_t(layer.channels() + k)]; }
  BasicBatchNorm<double> layer;
  OwnedLayerParams<double> p;
};

// Channel k's values: features k, k + channels, ... of every column.
std::vector<double> channel_values(const MatrixXd& x, int channels, int k) {
  std::vector<double> v;
  for (Eigen::Index j = 0; j < x.cols(); ++j) {
    for (Eigen::Index f = k; f < x.rows(); f += channels) v.push_back(x(f, j));
  }
  return v;
}

TEST(BatchNormTest, TrainingNormalisesByTheBatchAndMovesTheRunningStatisticsWithTheUnbiasedVariance) {
  for (const int channels : {6, 3, 1}) {  // BatchNorm1d, and 2 or 6 pixels per channel
    SCOPED_TRACE(channels);
    Rng rng(1);
    Bn bn(6, channels, {.momentum = 0.25, .epsilon = 1e-3}, 8, rng);
    const MatrixXd x = test::random_normal(rng, 6, 5, 2.0, 3.0);
    const MatrixXd y = bn.forward(x, Mode::kTrain);
    for (int k = 0; k < channels; ++k) {
      const std::vector<double> v = channel_values(x, channels, k);
      double mean = 0, var = 0;
      for (double e : v) mean += e / double(v.size());
      for (double e : v) var += (e - mean) * (e - mean) / double(v.size());
      const double gamma = bn.gamma(k), beta = bn.beta(k);
      for (Eigen::Index j = 0; j < x.cols(); ++j) {
        for (Eigen::Index f = k; f < 6; f += channels) {
          EXPECT_NEAR(y(f, j), gamma * (x(f, j) - mean) / std::sqrt(var + 1e-3) + beta, 1e-12);
        }
      }
      const double unbiased = var * double(v.size()) / double(v.size() - 1);
      EXPECT_NEAR(bn.running_mean(k), 0.75 * 0 + 0.25 * mean, 1e-12);
      EXPECT_NEAR(bn.running_var(k), 0.75 * 1 + 0.25 * unbiased, 1e-12);
    }
  }
}

TEST(BatchNormTest, InferenceUsesTheRunningStatisticsAndChangesNothing) {
  Rng rng(2);
  Bn bn(4, 4, {}, 8, rng);
  for (int i = 0; i < 50; ++i) (void)bn.forward(test::random_normal(rng, 4, 8, 3.0, -2.0), Mode::kTrain);
  const std::vector<double> running = bn.p.state;
  EXPECT_NEAR(running[0], -2.0, 0.5);  // the running mean has moved to the data's
  EXPECT_NEAR(running[4], 9.0, 3.0);   // and the variance
  const MatrixXd x = test::random_normal(rng, 4, 3, 3.0, -2.0);
  const MatrixXd y = bn.forward(x, Mode::kEval);
  EXPECT_EQ(bn.p.state, running);
  for (int f = 0; f < 4; ++f) {
    for (int j = 0; j < 3; ++j) {
      const double expected = bn.gamma(f) * (x(f, j) - running[std::size_t(f)]) /
                                  std::sqrt(running[std::size_t(4 + f)] + 1e-5) + bn.beta(f);
      EXPECT_NEAR(y(f, j), expected, 1e-12);
    }
  }
  // One sample: inference takes it, training cannot normalise it.
  EXPECT_NO_THROW(bn.forward(x.leftCols(1), Mode::kEval));
  const MatrixXd train = bn.forward(x, Mode::kTrain);
  EXPECT_GT((train - y).cwiseAbs().maxCoeff(), 0.1);  // the modes differ
}

// L = sum(r .* y): every gradient against (L(p + h) - L(p - h)) / 2h, the running statistics
// restored around each evaluation (a training forward moves them; the loss does not see them).
void expect_gradients_match(int features, int channels, Mode mode) {
  Rng rng(3);
  Bn bn(features, channels, {.momentum = 0.1, .epsilon = 1e-3}, 6, rng);
  std::vector<double> running = bn.p.state;
  running[0] = 0.5;
  running[std::size_t(channels)] = 2.0;
  auto restore = [&] { bn.p.state = running; };
  MatrixXd x = test::random_normal(rng, features, 5, 1.5, 0.5);
  const MatrixXd r = test::random_normal(rng, features, 5);
  auto loss = [&] {
    restore();
    return (bn.forward(x, mode).array() * r.array()).sum();
  };
  (void)loss();
  const MatrixXd dx = bn.backward(r);
  const std::vector<double> grads = bn.p.grads;
  test::expect_central_differences(grads.data(), bn.p.values.data(), grads.size(), loss, "parameter");
  test::expect_central_differences(dx.data(), x.data(), std::size_t(x.size()), loss, "input");
}

TEST(BatchNormTest, TrainingGradientsMatchFiniteDifferencesThroughTheBatchStatistics) {
  expect_gradients_match(5, 5, Mode::kTrain);
  expect_gradients_match(12, 3, Mode::kTrain);
}

TEST(BatchNormTest, InferenceGradientsMatchFiniteDifferences) {
  expect_gradients_match(5, 5, Mode::kEval);
  expect_gradients_match(12, 4, Mode::kEval);
}

TEST(BatchNormTest, RefusalsNameTheValueAndWhatIsAllowed) {
  auto refusal = [](int features, int channels, BatchNormOptions o, int max_batch = 4) {
    try {
      BatchNorm bn(features, channels, o, max_batch);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(refusal(0, 1, {}), HasSubstr("features and channels must be >= 1, got 0 and 1"));
  EXPECT_THAT(refusal(10, 4, {}), HasSubstr("10 features are not a whole number of pixels of 4 channels"));
  EXPECT_THAT(refusal(4, 4, {.momentum = 0}), HasSubstr("momentum must be in (0, 1]"));
  EXPECT_THAT(refusal(4, 4, {.momentum = 1.5}), HasSubstr("momentum must be in (0, 1]"));
  EXPECT_THAT(refusal(4, 4, {.epsilon = 0}), HasSubstr("epsilon must be > 0"));
  EXPECT_THAT(refusal(4, 4, {}, 0), HasSubstr("max_batch 0 < 1"));
  BatchNorm bn(4, 4, {}, 4);
  OwnedLayerParams<float> p(bn.num_params(), bn.num_state());
  bn.init_default(p.values, p.state);
  EXPECT_THROW(bn.backward_input(p.view(), Eigen::MatrixXf::Zero(4, 2)), std::logic_error);
  OwnedLayerParams<float> no_state(bn.num_params(), 0);
  EXPECT_THROW(bn.forward(no_state.view(), Eigen::MatrixXf::Zero(4, 2), Mode::kEval), std::invalid_argument);
  try {
    (void)bn.forward(p.view(), Eigen::MatrixXf::Zero(4, 1), Mode::kTrain);
    ADD_FAILURE() << "a batch of one was normalised";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("training needs at least 2 values per channel, got 1"));
  }
  EXPECT_THROW(bn.forward(p.view(), Eigen::MatrixXf::Zero(5, 2), Mode::kTrain), std::invalid_argument);
  EXPECT_THROW(bn.forward(p.view(), Eigen::MatrixXf::Zero(4, 5), Mode::kEval), std::invalid_argument);
}

TEST(BatchNormTest, ForwardAndBackwardAllocateNothing) {
  BatchNorm bn(192, 192, {}, 64);
  OwnedLayerParams<float> p(bn.num_params(), bn.num_state());
  bn.init_default(p.values, p.state);
  const Eigen::MatrixXf x = Eigen::MatrixXf::Random(192, 64);
  const Eigen::MatrixXf dy = Eigen::MatrixXf::Random(192, 64);
  (void)bn.forward(p.view(), x, Mode::kTrain);
  (void)bn.backward_input(p.view(), dy);
  AllocationCounter counter;
  for (int i = 0; i < 3; ++i) {
    (void)bn.forward(p.view(), x, Mode::kTrain);
    (void)bn.backward_input(p.view(), dy, ParamGrads::kCompute);
    (void)bn.forward(p.view(), x.leftCols(1), Mode::kEval);
  }
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::nn
