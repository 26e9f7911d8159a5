// Layer normalisation: outputs against each sample's own mean and variance computed here,
// gradients against central finite differences in double, refusals, no allocation.
#include "common/nn/layer_norm.h"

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

TEST(LayerNormTest, EachSampleIsNormalisedByItsOwnFeaturesThenScaledPerFeature) {
  BasicLayerNorm<double> ln(7, 1e-5, 4);
  OwnedLayerParams<double> p(ln.num_params(), ln.num_state());
  Rng rng(1);
  for (double& v : p.values) v = rng.uniform(-1.5, 1.5);
  const MatrixXd x = test::random_normal(rng, 7, 4, 2.0, 1.0);
  const MatrixXd y = ln.forward(p.view(), x);
  for (int j = 0; j < 4; ++j) {
    const double mean = x.col(j).mean();
    const double var = (x.col(j).array() - mean).square().mean();
    for (int f = 0; f < 7; ++f) {
      EXPECT_NEAR(y(f, j), p.values[std::size_t(f)] * (x(f, j) - mean) / std::sqrt(var + 1e-5) + p.values[std::size_t(7 + f)],
                  1e-12);
    }
  }
  // One sample at a time gives the same: no statistics across the batch.
  const MatrixXd one = ln.forward(p.view(), x.col(2));
  EXPECT_LT((one - y.col(2)).cwiseAbs().maxCoeff(), 1e-15);
}

TEST(LayerNormTest, GradientsMatchCentralFiniteDifferences) {
  BasicLayerNorm<double> ln(6, 1e-3, 3);
  OwnedLayerParams<double> p(ln.num_params(), ln.num_state());
  Rng rng(2);
  for (double& v : p.values) v = rng.uniform(0.5, 1.5);
  MatrixXd x = test::random_normal(rng, 6, 3, 2.0, 1.0);
  const MatrixXd r = test::random_normal(rng, 6, 3, 2.0, 1.0);
  auto loss = [&] { return (ln.forward(p.view(), x).array() * r.array()).sum(); };
  (void)loss();
  const MatrixXd dx = ln.backward_input(p.view(), r, ParamGrads::kCompute);
  const std::vector<double> grads = p.grads;
  test::expect_central_differences(grads.data(), p.values.data(), grads.size(), loss, "parameter");
  test::expect_central_differences(dx.data(), x.data(), std::size_t(x.size()), loss, "input");
}

TEST(LayerNormTest, RefusalsAndNoAllocation) {
  auto refusal = [](int features, double epsilon, int max_batch) {
    try {
      LayerNorm ln(features, epsilon, max_batch);
    } catch (const std::invalid_argument& e) {
      return std::string(e.what());
    }
    return std::string("accepted");
  };
  EXPECT_THAT(refusal(1, 1e-5, 4), HasSubstr("features must be >= 2, got 1"));
  EXPECT_THAT(refusal(4, 0, 4), HasSubstr("epsilon must be > 0"));
  EXPECT_THAT(refusal(4, 1e-5, 0), HasSubstr("max_batch 0 < 1"));
  LayerNorm ln(50, 1e-5, 8);
  OwnedLayerParams<float> p(ln.num_params(), ln.num_state());
  ln.init_default(p.values);
  EXPECT_THROW(ln.backward_input(p.view(), Eigen::MatrixXf::Zero(50, 8)), std::logic_error);
  EXPECT_THROW(ln.forward(p.view(), Eigen::MatrixXf::Zero(49, 8)), std::invalid_argument);
  const Eigen::MatrixXf x = Eigen::MatrixXf::Random(50, 8), dy = Eigen::MatrixXf::Random(50, 8);
  (void)ln.forward(p.view(), x);
  (void)ln.backward_input(p.view(), dy);
  AllocationCounter counter;
  (void)ln.forward(p.view(), x);
  (void)ln.backward_input(p.view(), dy);
  EXPECT_EQ(counter.count(), 0);
}

}  // namespace
}  // namespace polyak::nn
