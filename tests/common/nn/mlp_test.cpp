// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/mlp.h"

#include <gtest/gtest.h>

#include <Eigen/Core>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <ostream>
#include <stdexcept>
#include <string>
#include <vector>

#include "common/rng.h"

namespace polyak::nn {
namespace {

using Eigen::MatrixXd;
using Eigen::MatrixXf;
using MlpD = BasicMlp<double>;

MatrixXd random_normal(Rng& rng, int rows, int cols) {
  MatrixXd m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = rng.normal();
  return m;
}

// The test loss L = sum(r .* y) for a fixed random r, so that dL/dy = r exactly.
double weighted_output(MlpD& net, const MatrixXd& x, const MatrixXd& r) {
  return net.forward(x).cwiseProduct(r).sum();
}

// Central differences in double: truncation error ~h^2, rounding ~1e-16 / h, both far below
// the tolerance.
constexpr double kStep = 1e-6;
constexpr double kRelTol = 1e-6;
constexpr double kAbsTol = 1e-9;

void expect_gradient_near(double analytic, double numeric, const std::string& what) {
  EXPECT_NEAR(analytic, numeric, kAbsTol + kRelTol * std::abs(numeric)) << what;
}

std::vector<double> numeric_param_gradient(MlpD& net, const MatrixXd& x, const MatrixXd& r) {
  std::vector<double> g(static_cast<std::size_t>(net.num_params()));
  auto p = net.params();
  for (std::size_t k = 0; k < p.size(); ++k) {
    const double saved = p[k];
    p[k] = saved + kStep;
    const double up = weighted_output(net, x, r);
    p[k] = saved - kStep;
    const double down = weighted_output(net, x, r);
    p[k] = saved;
    g[k] = (up - down) / (2 * kStep);
  }
  return g;
}

MatrixXd numeric_input_gradient(MlpD& net, const MatrixXd& x, const MatrixXd& r) {
  MatrixXd g(x.rows(), x.cols());
  MatrixXd probe = x;
  for (Eigen::Index i = 0; i < x.size(); ++i) {
    probe.data()[i] = x.data()[i] + kStep;
    const double up = weighted_output(net, probe, r);
    probe.data()[i] = x.data()[i] - kStep;
    const double down = weighted_output(net, probe, r);
    probe.data()[i] = x.data()[i];
    g.data()[i] = (up - down) / (2 * kStep);
  }
  return g;
}

const char* name_of(Activation a) {
  switch (a) {
    case Activation::kIdentity: return "Identity";
    case Activation::kRelu: return "Relu";
    case Activation::kTanh: return "Tanh";
  }
  return "?";
}

struct GradientCase {
  std::vector<int> sizes;
  Activation hidden;
  Activation output;
  int batch;
};

void PrintTo(const GradientCase& c, std::ostream* os) {
  *os << "sizes {";
  for (std::size_t i = 0; i < c.sizes.size(); ++i) *os << (i ? ", " : "") << c.sizes[i];
  *os << "}, hidden " << name_of(c.hidden) << ", output " << name_of(c.output) << ", batch "
      << c.batch;
}

std::string case_name(const ::testing::TestParamInfo<GradientCase>& info) {
  const GradientCase& c = info.param;
  std::string name = c.sizes.size() == 2 ? "OneLayer" : "Deep";
  if (c.sizes.size() > 2) name += std::string(name_of(c.hidden)) + "Hidden";
  return name + name_of(c.output) + "OutputBatch" + std::to_string(c.batch);
}

class MlpGradientTest : public ::testing::TestWithParam<GradientCase> {
 protected:
  MlpGradientTest()
      : net_(GetParam().sizes, GetParam().hidden, GetParam().output, /*max_batch=*/8) {
    Rng rng(7);
    net_.init_default(rng);
    x_ = random_normal(rng, net_.input_size(), GetParam().batch);
    r_ = random_normal(rng, net_.output_size(), GetParam().batch);
  }

  MlpD net_;
  MatrixXd x_;
  MatrixXd r_;
};

TEST_P(MlpGradientTest, ParamGradientsMatchCentralDifferences) {
  net_.forward(x_);
  net_.backward(r_);
  const std::vector<double> analytic(net_.grads().begin(), net_.grads().end());
  const std::vector<double> numeric = numeric_param_gradient(net_, x_, r_);
  double largest = 0;
  for (std::size_t k = 0; k < analytic.size(); ++k) {
    expect_gradient_near(analytic[k], numeric[k], "param " + std::to_string(k));
    largest = std::max(largest, std::abs(numeric[k]));
  }
  EXPECT_GT(largest, 1e-2);  // a dead network would pass the comparison trivially
}

TEST_P(MlpGradientTest, InputGradientsMatchCentralDifferences) {
  net_.forward(x_);
  const MatrixXd analytic = net_.backward_input(r_);
  const MatrixXd numeric = numeric_input_gradient(net_, x_, r_);
  for (Eigen::Index i = 0; i < analytic.size(); ++i) {
    expect_gradient_near(analytic.data()[i], numeric.data()[i], "input " + std::to_string(i));
  }
  EXPECT_GT(numeric.cwiseAbs().maxCoeff(), 1e-2);
}

INSTANTIATE_TEST_SUITE_P(
    EveryLayerKind, MlpGradientTest,
    ::testing::Values(
        GradientCase{{4, 3}, Activation::kIdentity, Activation::kIdentity, 1},
        GradientCase{{4, 3}, Activation::kIdentity, Activation::kIdentity, 6},
        GradientCase{{4, 3}, Activation::kIdentity, Activation::kRelu, 1},
        GradientCase{{4, 3}, Activation::kIdentity, Activation::kRelu, 6},
        GradientCase{{4, 3}, Activation::kIdentity, Activation::kTanh, 1},
        GradientCase{{4, 3}, Activation::kIdentity, Activation::kTanh, 6},
        GradientCase{{4, 7, 5, 3}, Activation::kRelu, Activation::kIdentity, 1},
        GradientCase{{4, 7, 5, 3}, Activation::kRelu, Activation::kIdentity, 6},
        GradientCase{{4, 7, 5, 3}, Activation::kRelu, Activation::kTanh, 1},
        GradientCase{{4, 7, 5, 3}, Activation::kRelu, Activation::kTanh, 6},
        GradientCase{{4, 7, 5, 3}, Activation::kTanh, Activation::kIdentity, 6},
        GradientCase{{4, 7, 5, 3}, Activation::kTanh, Activation::kRelu, 8}),
    case_name);

// A TD3 critic Q(s, a) takes [obs; action]; the actor update needs dQ/da, the action rows of
// the input gradient.
TEST(MlpTest, CriticInputGradientForActionRowsMatchesCentralDifferences) {
  const int obs = 3, act = 2, batch = 5;
  MlpD critic({obs + act, 16, 12, 1}, Activation::kRelu, Activation::kIdentity, batch);
  Rng rng(11);
  critic.init_default(rng);
  MatrixXd x(obs + act, batch);
  x << random_normal(rng, obs, batch), random_normal(rng, act, batch);
  // The actor loss -mean(Q): dL/dQ = -1/batch for every sample.
  const MatrixXd dq = MatrixXd::Constant(1, batch, -1.0 / batch);

  critic.forward(x);
  const MatrixXd dx = critic.backward_input(dq);
  const MatrixXd numeric = numeric_input_gradient(critic, x, dq);
  ASSERT_EQ(dx.rows(), obs + act);
  ASSERT_EQ(dx.cols(), batch);
  for (int i = obs; i < obs + act; ++i) {
    for (int j = 0; j < batch; ++j) {
      expect_gradient_near(dx(i, j), numeric(i, j), "dQ/da row " + std::to_string(i));
    }
  }
}

// The whole deterministic policy gradient: L(theta) = -mean Q([s; pi_theta(s)]), with the
// critic's input gradient fed into the actor's backward pass.
TEST(MlpTest, ActorGradientThroughCriticMatchesCentralDifferences) {
  const int obs = 3, act = 2, batch = 4;
  MlpD actor({obs, 10, 8, act}, Activation::kRelu, Activation::kTanh, batch);
  MlpD critic({obs + act, 12, 1}, Activation::kRelu, Activation::kIdentity, batch);
  Rng rng(5);
  actor.init_default(rng);
  critic.init_default(rng);
  const MatrixXd s = random_normal(rng, obs, batch);
  const MatrixXd dq = MatrixXd::Constant(1, batch, -1.0 / batch);
  MatrixXd sa(obs + act, batch);
  auto loss = [&] {
    sa << s, actor.forward(s);
    return critic.forward(sa).cwiseProduct(dq).sum();
  };

  loss();
  const auto dx = critic.backward_input(dq, ParamGrads::kSkip);
  actor.backward(dx.bottomRows(act));
  const std::vector<double> analytic(actor.grads().begin(), actor.grads().end());

  auto p = actor.params();
  for (std::size_t k = 0; k < p.size(); ++k) {
    const double saved = p[k];
    p[k] = saved + kStep;
    const double up = loss();
    p[k] = saved - kStep;
    const double down = loss();
    p[k] = saved;
    expect_gradient_near(analytic[k], (up - down) / (2 * kStep), "actor param " + std::to_string(k));
  }
}

TEST(MlpTest, InputOnlyBackwardGivesTheFullBackwardsInputGradientAndLeavesGradsUntouched) {
  MlpD net({6, 20, 15, 2}, Activation::kRelu, Activation::kTanh, 16);
  Rng rng(3);
  net.init_default(rng);
  const MatrixXd x = random_normal(rng, 6, 16);
  const MatrixXd dy = random_normal(rng, 2, 16);
  net.forward(x);

  std::fill(net.grads().begin(), net.grads().end(), 42.0);
  const MatrixXd input_only = net.backward_input(dy, ParamGrads::kSkip);
  EXPECT_TRUE(std::all_of(net.grads().begin(), net.grads().end(),
                          [](double g) { return g == 42.0; }));

  const MatrixXd full = net.backward_input(dy, ParamGrads::kCompute);
  EXPECT_EQ(input_only, full);  // the same operations in the same order: bit-identical
  const std::vector<double> with_input(net.grads().begin(), net.grads().end());
  net.backward(dy);
  EXPECT_EQ(with_input, std::vector<double>(net.grads().begin(), net.grads().end()));
}

TEST(MlpTest, FloatBackwardThroughRaggedLayersMatchesDouble) {
  // 300 and 37 rows: hidden activations and deltas are stored padded to whole cache lines
  // and the float kernels read them in place; the double network (checked against finite
  // differences above) takes Eigen's paths. Twice, so that the ping-pong deltas hold the
  // other layer's values in their padding the second time.
  Mlp net({5, 300, 37, 2}, Activation::kRelu, Activation::kTanh, 64);
  MlpD reference({5, 300, 37, 2}, Activation::kRelu, Activation::kTanh, 64);
  Rng rng(7);
  net.init_default(rng);
  std::copy(net.params().begin(), net.params().end(), reference.params().begin());
  for (int round = 0; round < 2; ++round) {
    const MatrixXd x = random_normal(rng, 5, 48);
    const MatrixXd dy = random_normal(rng, 2, 48);
    const MatrixXd y = reference.forward(x);
    EXPECT_TRUE(net.forward(x.cast<float>()).cast<double>().isApprox(y, 1e-5));
    const MatrixXd dx = reference.backward_input(dy, ParamGrads::kCompute);
    EXPECT_TRUE(net.backward_input(dy.cast<float>(), ParamGrads::kCompute)
                    .cast<double>()
                    .isApprox(dx, 1e-4));
    const Eigen::Map<const Eigen::VectorXf> grads(net.grads().data(), net.num_params());
    const Eigen::Map<const Eigen::VectorXd> expected(reference.grads().data(),
                                                     reference.num_params());
    EXPECT_TRUE(grads.cast<double>().isApprox(expected, 1e-4)) << "round " << round;
  }
}

TEST(MlpTest, ForwardOnABatchEqualsColumnByColumnForward) {
  // Wide enough that the batch runs through the packed GEMM and single columns through GEMV.
  Mlp net({17, 300, 200, 3}, Activation::kRelu, Activation::kTanh, 64);
  Rng rng(1);
  net.init_default(rng);
  const MatrixXf x = random_normal(rng, 17, 40).cast<float>();
  const MatrixXf batched = net.forward(x);
  ASSERT_EQ(batched.rows(), 3);
  ASSERT_EQ(batched.cols(), 40);
  for (int j = 0; j < 40; ++j) {
    const MatrixXf column = net.forward(x.col(j));
    EXPECT_TRUE(column.isApprox(batched.col(j), 1e-5f)) << "column " << j;
  }
}

TEST(MlpTest, SmallerBatchThanMaxBatchMatchesANetworkBuiltForThatBatch) {
  MlpD big({5, 9, 4}, Activation::kTanh, Activation::kIdentity, 32);
  MlpD exact({5, 9, 4}, Activation::kTanh, Activation::kIdentity, 3);
  Rng rng(2);
  big.init_default(rng);
  std::copy(big.params().begin(), big.params().end(), exact.params().begin());
  const MatrixXd x = random_normal(rng, 5, 3);
  const MatrixXd dy = random_normal(rng, 4, 3);

  EXPECT_TRUE(MatrixXd(big.forward(x)).isApprox(MatrixXd(exact.forward(x)), 1e-14));
  EXPECT_EQ(big.batch(), 3);
  const MatrixXd dx_big = big.backward_input(dy, ParamGrads::kCompute);
  const MatrixXd dx_exact = exact.backward_input(dy, ParamGrads::kCompute);
  EXPECT_TRUE(dx_big.isApprox(dx_exact, 1e-14));
  for (std::size_t k = 0; k < big.grads().size(); ++k) {
    EXPECT_NEAR(big.grads()[k], exact.grads()[k], 1e-14) << k;
  }
}

// A critic's dL/dQ is naturally a row vector; any dense 1 x batch expression will do.
TEST(MlpTest, BackwardTakesDyAsARowVectorABlockOrAMatrix) {
  Mlp net({3, 8, 1}, Activation::kRelu, Activation::kIdentity, 16);
  Rng rng(6);
  net.init_default(rng);
  const MatrixXf x = random_normal(rng, 3, 10).cast<float>();
  const MatrixXf dy = random_normal(rng, 1, 10).cast<float>();
  net.forward(x);
  net.backward(dy);
  const std::vector<float> expected(net.grads().begin(), net.grads().end());

  const Eigen::RowVectorXf row = dy;
  net.backward(row);
  EXPECT_EQ(std::vector<float>(net.grads().begin(), net.grads().end()), expected);

  MatrixXf wide = MatrixXf::Zero(3, 16);
  wide.block(1, 0, 1, 10) = dy;  // a strided row: Eigen::Ref copies it
  net.backward(wide.block(1, 0, 1, 10));
  EXPECT_EQ(std::vector<float>(net.grads().begin(), net.grads().end()), expected);

  MatrixXf preallocated = MatrixXf::Zero(1, 16);
  preallocated.leftCols(10) = dy;
  net.backward(preallocated.leftCols(10));
  EXPECT_EQ(std::vector<float>(net.grads().begin(), net.grads().end()), expected);
}

TEST(MlpTest, ForwardRefusesABatchOutsideOneToMaxBatch) {
  Mlp net({3, 4, 2}, Activation::kRelu, Activation::kIdentity, 8);
  EXPECT_THROW(net.forward(MatrixXf::Zero(3, 9)), std::invalid_argument);
  EXPECT_THROW(net.forward(MatrixXf::Zero(3, 0)), std::invalid_argument);
  EXPECT_NO_THROW(net.forward(MatrixXf::Zero(3, 8)));
  EXPECT_NO_THROW(net.forward(MatrixXf::Zero(3, 1)));
}

TEST(MlpTest, ForwardRefusesTheWrongNumberOfInputRows) {
  Mlp net({3, 4, 2}, Activation::kRelu, Activation::kIdentity, 8);
  EXPECT_THROW(net.forward(MatrixXf::Zero(4, 2)), std::invalid_argument);
}

TEST(MlpTest, BackwardRefusesToRunBeforeAnyForward) {
  Mlp net({3, 4, 2}, Activation::kRelu, Activation::kIdentity, 8);
  EXPECT_THROW(net.backward(MatrixXf::Zero(2, 1)), std::logic_error);
  EXPECT_THROW(net.backward_input(MatrixXf::Zero(2, 1)), std::logic_error);
}

TEST(MlpTest, BackwardRefusesADyShapedUnlikeTheLastOutput) {
  Mlp net({3, 4, 2}, Activation::kRelu, Activation::kIdentity, 8);
  net.forward(MatrixXf::Zero(3, 5));
  EXPECT_THROW(net.backward(MatrixXf::Zero(2, 4)), std::invalid_argument);
  EXPECT_THROW(net.backward(MatrixXf::Zero(1, 5)), std::invalid_argument);
  EXPECT_NO_THROW(net.backward(MatrixXf::Zero(2, 5)));
}

TEST(MlpTest, ConstructorRefusesImpossibleShapes) {
  EXPECT_THROW(Mlp({3}, Activation::kRelu, Activation::kIdentity, 8), std::invalid_argument);
  EXPECT_THROW(Mlp({3, 0, 2}, Activation::kRelu, Activation::kIdentity, 8),
               std::invalid_argument);
  EXPECT_THROW(Mlp({3, 2}, Activation::kRelu, Activation::kIdentity, 0), std::invalid_argument);
}

TEST(MlpTest, ParamsAreWeightThenBiasPerLayerInOneAlignedBuffer) {
  Mlp net({3, 5, 2}, Activation::kRelu, Activation::kIdentity, 4);
  EXPECT_EQ(net.input_size(), 3);
  EXPECT_EQ(net.output_size(), 2);
  EXPECT_EQ(net.num_layers(), 2);
  EXPECT_EQ(net.layer_sizes(), (std::vector<int>{3, 5, 2}));
  EXPECT_EQ(net.num_params(), 3 * 5 + 5 + 5 * 2 + 2);  // = 32
  EXPECT_EQ(net.params().size(), 32u);
  EXPECT_EQ(net.grads().size(), 32u);
  const float* p = net.params().data();
  EXPECT_EQ(net.weight(0).data(), p);
  EXPECT_EQ(net.bias(0).data(), p + 15);
  EXPECT_EQ(net.weight(1).data(), p + 20);
  EXPECT_EQ(net.bias(1).data(), p + 30);
  EXPECT_EQ(net.weight_grad(1).data(), net.grads().data() + 20);
  EXPECT_EQ(net.weight(1).rows(), 2);
  EXPECT_EQ(net.weight(1).cols(), 5);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(p) % 64, 0u);
  EXPECT_EQ(reinterpret_cast<std::uintptr_t>(net.grads().data()) % 64, 0u);
  EXPECT_THROW(net.weight(2), std::out_of_range);
  EXPECT_THROW(net.bias(-1), std::out_of_range);

  net.weight(0)(1, 2) = 7.0f;  // column-major: element (1, 2) is at 2 * rows + 1
  EXPECT_EQ(p[2 * 5 + 1], 7.0f);
}

TEST(MlpTest, ForwardComputesTheAffineMapAndActivation) {
  Mlp net({2, 2}, Activation::kIdentity, Activation::kRelu, 2);
  net.weight(0) << 1.0f, 2.0f,  //
      -1.0f, 0.5f;
  net.bias(0) << 0.5f, -1.0f;
  MatrixXf x(2, 2);
  x << 1.0f, -1.0f,  //
      2.0f, 0.0f;
  const MatrixXf y = net.forward(x);
  // Column 0: W [1; 2] + b = [5.5; -1] -> relu [5.5; 0].
  // Column 1: W [-1; 0] + b = [-0.5; 0] -> relu [0; 0].
  EXPECT_EQ(y(0, 0), 5.5f);
  EXPECT_EQ(y(1, 0), 0.0f);
  EXPECT_EQ(y(0, 1), 0.0f);
  EXPECT_EQ(y(1, 1), 0.0f);
}

TEST(MlpTest, InitDdpgKeepsEveryLayerWithinItsBoundAndUsesTheSpread) {
  Mlp net({10, 400, 300, 1}, Activation::kRelu, Activation::kTanh, 4);
  Rng rng(123);
  net.init_ddpg(rng);
  // Hidden layers: 1/sqrt(fan_in); final layer: 3e-3 (Lillicrap et al. 2015, supp. 7).
  const std::vector<float> bounds = {1.0f / std::sqrt(10.0f), 1.0f / std::sqrt(400.0f), 3e-3f};
  for (int l = 0; l < net.num_layers(); ++l) {
    const float bound = bounds[static_cast<std::size_t>(l)];
    for (const auto& values : {MatrixXf(net.weight(l)), MatrixXf(net.bias(l))}) {
      EXPECT_LE(values.maxCoeff(), bound) << "layer " << l;
      EXPECT_GE(values.minCoeff(), -bound) << "layer " << l;
    }
    const MatrixXf w = net.weight(l);
    EXPECT_GT(w.maxCoeff(), 0.95f * bound) << "layer " << l;
    EXPECT_LT(w.minCoeff(), -0.95f * bound) << "layer " << l;
    // Uniform on [-b, b] has mean 0 and variance b^2 / 3.
    const double mean = w.cast<double>().mean();
    const double var = (w.cast<double>().array() - mean).square().mean();
    EXPECT_NEAR(var, bound * bound / 3.0, 0.1 * bound * bound / 3.0) << "layer " << l;
  }
}

TEST(MlpTest, InitDefaultUsesOneOverSqrtFanInForEveryLayer) {
  Mlp net({16, 64, 2}, Activation::kRelu, Activation::kIdentity, 4);
  Rng rng(9);
  net.init_default(rng);
  for (int l = 0; l < net.num_layers(); ++l) {
    const float bound = 1.0f / std::sqrt(static_cast<float>(net.layer_sizes()[l]));
    const MatrixXf w = net.weight(l);
    EXPECT_LE(w.cwiseAbs().maxCoeff(), bound);
    EXPECT_GT(w.cwiseAbs().maxCoeff(), 0.8f * bound);
    EXPECT_LE(net.bias(l).cwiseAbs().maxCoeff(), bound);
  }
}

TEST(MlpTest, InitIsAFunctionOfTheSeed) {
  Mlp a({4, 8, 2}, Activation::kRelu, Activation::kIdentity, 1);
  Mlp b = a;
  Mlp c = a;
  Rng ra(77), rb(77), rc(78);
  a.init_ddpg(ra);
  b.init_ddpg(rb);
  c.init_ddpg(rc);
  EXPECT_TRUE(std::equal(a.params().begin(), a.params().end(), b.params().begin()));
  EXPECT_FALSE(std::equal(a.params().begin(), a.params().end(), c.params().begin()));
}

TEST(MlpTest, ACopyIsAnIndependentNetwork) {
  Mlp online({4, 8, 2}, Activation::kRelu, Activation::kTanh, 3);
  Rng rng(4);
  online.init_default(rng);
  Mlp target = online;  // how target networks start
  const MatrixXf x = random_normal(rng, 4, 3).cast<float>();
  EXPECT_EQ(MatrixXf(target.forward(x)), MatrixXf(online.forward(x)));

  target.params()[0] += 1.0f;
  const MatrixXf y_online = online.forward(x);
  EXPECT_NE(MatrixXf(target.forward(x)), y_online);
  EXPECT_EQ(online.params()[0] + 1.0f, target.params()[0]);
}

// The float network computes what the double one does, to float precision: the float path
// (Eigen's float tanh, float GEMM kernels) is covered by the double gradient checks.
TEST(MlpTest, FloatNetworkMatchesDoubleNetwork) {
  const std::vector<int> sizes = {6, 64, 48, 2};
  MlpD net_d(sizes, Activation::kTanh, Activation::kTanh, 16);
  Mlp net_f(sizes, Activation::kTanh, Activation::kTanh, 16);
  MlpD relu_d(sizes, Activation::kRelu, Activation::kIdentity, 16);
  Mlp relu_f(sizes, Activation::kRelu, Activation::kIdentity, 16);
  Rng rng(8);
  for (auto [d, f] : {std::pair{&net_d, &net_f}, std::pair{&relu_d, &relu_f}}) {
    f->init_default(rng);
    std::copy(f->params().begin(), f->params().end(), d->params().begin());
    const MatrixXf x = random_normal(rng, 6, 16).cast<float>();
    const MatrixXf dy = random_normal(rng, 2, 16).cast<float>();
    d->forward(x.cast<double>());
    f->forward(x);
    EXPECT_TRUE(f->output().cast<double>().isApprox(d->output(), 1e-5));
    const MatrixXd dx_d = d->backward_input(dy.cast<double>(), ParamGrads::kCompute);
    const MatrixXf dx_f = f->backward_input(dy, ParamGrads::kCompute);
    EXPECT_TRUE(dx_f.cast<double>().isApprox(dx_d, 1e-5));
    const Eigen::Map<const Eigen::VectorXd> g_d(d->grads().data(), d->num_params());
    const Eigen::Map<const Eigen::VectorXf> g_f(f->grads().data(), f->num_params());
    EXPECT_TRUE(g_f.cast<double>().isApprox(g_d, 1e-5));
  }
}

}  // namespace
}  // namespace polyak::nn
