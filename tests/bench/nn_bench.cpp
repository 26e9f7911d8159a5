// Speed of the network library at TD3's working point: batch 256, 400-300 (Fujimoto et al.
// 2018) and 256-256 (CleanRL, SB3) hidden layers, input 4, output 1. GFLOP/s counts the
// multiply-adds of the GEMMs (2 flops each); element-wise passes are not counted.
//
// BM_EigenReference runs the same products as BM_MlpForwardBackward with plain Eigen
// expressions (which malloc their packing buffers per call): the library should match it.

// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include <benchmark/benchmark.h>

#include <Eigen/Core>

#include <algorithm>

#include <string>
#include <vector>

#include "common/nn/adam.h"
#include "common/nn/conv2d.h"
#include "common/nn/mlp.h"
#include "common/nn/polyak.h"
#include "common/rng.h"

namespace polyak::nn {
namespace {

using Eigen::MatrixXf;

constexpr int kBatch = 256;

MatrixXf random_matrix(Rng& rng, int rows, int cols) {
  MatrixXf m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<float>(rng.normal());
  return m;
}

// Flops of y = W x over the network.
double forward_flops(const std::vector<int>& sizes, int batch) {
  double flops = 0;
  for (std::size_t l = 0; l + 1 < sizes.size(); ++l) flops += 2.0 * batch * sizes[l] * sizes[l + 1];
  return flops;
}

// Flops of the backward pass: dW = g x^T for every layer when `params`, dx = W^T g for every
// layer but the first, and for the first too when `input`.
double backward_flops(const std::vector<int>& sizes, int batch, bool params, bool input) {
  double flops = 0;
  for (std::size_t l = 0; l + 1 < sizes.size(); ++l) {
    const double layer = 2.0 * batch * sizes[l] * sizes[l + 1];
    if (params) flops += layer;
    if (l > 0 || input) flops += layer;
  }
  return flops;
}

void set_gflops(benchmark::State& state, double flops_per_iteration) {
  state.counters["GFLOP/s"] =
      benchmark::Counter(flops_per_iteration * 1e-9, benchmark::Counter::kIsIterationInvariantRate);
}

void BM_MlpForward(benchmark::State& state, std::vector<int> sizes) {
  Mlp net(sizes, Activation::kRelu, Activation::kIdentity, kBatch);
  Rng rng(1);
  net.init_ddpg(rng);
  const MatrixXf x = random_matrix(rng, net.input_size(), kBatch);
  for (auto _ : state) {
    auto y = net.forward(x);
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  set_gflops(state, forward_flops(sizes, kBatch));
}

// An actor choosing one action: batch 1 runs on GEMV.
void BM_MlpForwardOneSample(benchmark::State& state, std::vector<int> sizes) {
  Mlp net(sizes, Activation::kRelu, Activation::kTanh, 1);
  Rng rng(1);
  net.init_ddpg(rng);
  const MatrixXf x = random_matrix(rng, net.input_size(), 1);
  for (auto _ : state) {
    auto y = net.forward(x);
    benchmark::DoNotOptimize(y.data());
    benchmark::ClobberMemory();
  }
  set_gflops(state, forward_flops(sizes, 1));
}

// A critic update's network work: forward, then dL/dparams.
void BM_MlpForwardBackward(benchmark::State& state, std::vector<int> sizes) {
  Mlp net(sizes, Activation::kRelu, Activation::kIdentity, kBatch);
  Rng rng(1);
  net.init_ddpg(rng);
  const MatrixXf x = random_matrix(rng, net.input_size(), kBatch);
  const MatrixXf dy = random_matrix(rng, net.output_size(), kBatch);
  for (auto _ : state) {
    auto y = net.forward(x);
    benchmark::DoNotOptimize(y.data());
    net.backward(dy);
    benchmark::ClobberMemory();
  }
  set_gflops(state, forward_flops(sizes, kBatch) + backward_flops(sizes, kBatch, true, false));
}

// The critic's part of an actor update: forward, then dQ/d(input) without weight gradients.
void BM_MlpForwardInputGradient(benchmark::State& state, std::vector<int> sizes) {
  Mlp net(sizes, Activation::kRelu, Activation::kIdentity, kBatch);
  Rng rng(1);
  net.init_ddpg(rng);
  const MatrixXf x = random_matrix(rng, net.input_size(), kBatch);
  const MatrixXf dy = MatrixXf::Constant(net.output_size(), kBatch, -1.0f / kBatch);
  for (auto _ : state) {
    net.forward(x);
    auto dx = net.backward_input(dy, ParamGrads::kSkip);
    benchmark::DoNotOptimize(dx.data());
    benchmark::ClobberMemory();
  }
  set_gflops(state, forward_flops(sizes, kBatch) + backward_flops(sizes, kBatch, false, true));
}

// The same products as BM_MlpForwardBackward, written as plain Eigen expressions.
void BM_EigenReference(benchmark::State& state, std::vector<int> sizes) {
  Rng rng(1);
  const std::size_t layers = sizes.size() - 1;
  std::vector<MatrixXf> w, dw, a, g;
  std::vector<Eigen::VectorXf> b, db;
  a.push_back(random_matrix(rng, sizes[0], kBatch));
  for (std::size_t l = 0; l < layers; ++l) {
    w.push_back(random_matrix(rng, sizes[l + 1], sizes[l]) * 0.05f);
    b.push_back(Eigen::VectorXf::Zero(sizes[l + 1]));
    dw.push_back(MatrixXf(sizes[l + 1], sizes[l]));
    db.push_back(Eigen::VectorXf(sizes[l + 1]));
    a.push_back(MatrixXf(sizes[l + 1], kBatch));
    g.push_back(MatrixXf(sizes[l + 1], kBatch));
  }
  const MatrixXf dy = random_matrix(rng, sizes.back(), kBatch);
  for (auto _ : state) {
    for (std::size_t l = 0; l < layers; ++l) {
      a[l + 1].noalias() = w[l] * a[l];
      a[l + 1].colwise() += b[l];
      if (l + 1 < layers) a[l + 1] = a[l + 1].cwiseMax(0.0f);
    }
    g[layers - 1] = dy;
    for (std::size_t l = layers; l-- > 0;) {
      dw[l].noalias() = g[l] * a[l].transpose();
      db[l] = g[l].rowwise().sum();
      if (l > 0) {
        g[l - 1].noalias() = w[l].transpose() * g[l];
        g[l - 1] = (a[l].array() > 0.0f).select(g[l - 1], 0.0f);
      }
    }
    benchmark::DoNotOptimize(dw[0].data());
    benchmark::ClobberMemory();
  }
  set_gflops(state, forward_flops(sizes, kBatch) + backward_flops(sizes, kBatch, true, false));
}

void BM_AdamStep(benchmark::State& state, std::vector<int> sizes) {
  Mlp net(sizes, Activation::kRelu, Activation::kIdentity, 1);
  Rng rng(1);
  net.init_ddpg(rng);
  std::fill(net.grads().begin(), net.grads().end(), 1e-3f);
  Adam adam(net.num_params());
  for (auto _ : state) {
    adam.step(net.params(), net.grads());
    benchmark::ClobberMemory();
  }
  state.counters["params"] = net.num_params();
  state.SetBytesProcessed(state.iterations() * net.num_params() * 5 * 4);  // p g m v r/w
}

void BM_PolyakAverage(benchmark::State& state, std::vector<int> sizes) {
  Mlp online(sizes, Activation::kRelu, Activation::kIdentity, 1);
  Rng rng(1);
  online.init_ddpg(rng);
  Mlp target = online;
  for (auto _ : state) {
    polyak_average(target.params(), online.params(), 0.005f);
    benchmark::ClobberMemory();
  }
  state.SetBytesProcessed(state.iterations() * online.num_params() * 3 * 4);
}

// One product of a layer, through gemm: forward W x (NN), weight gradient g x^T
// (NT) and input gradient W^T g (TN), with the shapes of the 400-300 and 256-256 layers at
// batch 256. Shows which products are below the update's average.
void BM_Gemm(benchmark::State& state, Op op_a, Op op_b, int m, int n, int k) {
  Rng rng(3);
  const MatrixXf a = op_a == Op::kNoTrans ? random_matrix(rng, m, k) : random_matrix(rng, k, m);
  const MatrixXf b = op_b == Op::kNoTrans ? random_matrix(rng, k, n) : random_matrix(rng, n, k);
  MatrixXf c = MatrixXf::Zero(m, n);
  const GemmBlocking blocking = gemm_blocking<float>(m, n, k);
  GemmWorkspace<float> ws(blocking.lhs_pack_size(), blocking.rhs_pack_size());
  for (auto _ : state) {
    gemm(op_a, op_b, m, n, k, a.data(), a.rows(), b.data(), b.rows(), c.data(), m, blocking, ws);
    benchmark::DoNotOptimize(c.data());
    benchmark::ClobberMemory();
  }
  set_gflops(state, 2.0 * m * n * k);
}

constexpr Op N = Op::kNoTrans;
constexpr Op T = Op::kTrans;
BENCHMARK_CAPTURE(BM_Gemm, fwd_300x256x400, N, N, 300, 256, 400)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, wgrad_300x400x256, N, T, 300, 400, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, igrad_400x256x300, T, N, 400, 256, 300)->Unit(benchmark::kMicrosecond);
// 304 rows: the 300-row layer without its ragged last vector, for comparison.
BENCHMARK_CAPTURE(BM_Gemm, fwd_304x256x400, N, N, 304, 256, 400)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, fwd_400x256x4, N, N, 400, 256, 4)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, wgrad_400x4x256, N, T, 400, 4, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, igrad_4x256x400, T, N, 4, 256, 400)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, fwd_256x256x256, N, N, 256, 256, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, wgrad_256x256x256, N, T, 256, 256, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, igrad_256x256x256, T, N, 256, 256, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, fwd_256x256x4, N, N, 256, 256, 4)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Gemm, igrad_300x256x1, T, N, 300, 256, 1)->Unit(benchmark::kMicrosecond);

// A convolution's forward pass and its backward pass (dW and dx): im2col, the three products,
// col2im. GFLOP/s counts the products (2 flops per multiply-add, 3 products), so the gathers
// and scatters show as the distance to the plain GEMM.
void BM_Conv2dForwardBackward(benchmark::State& state, ImageShape in, Conv2dOptions o, int batch) {
  Conv2d conv(in, o, batch);
  OwnedLayerParams<float> p(conv.num_params(), conv.num_state());
  Rng rng(1);
  conv.init_default(p.values, rng);
  const MatrixXf x = random_matrix(rng, in.size(), batch);
  const MatrixXf dy = random_matrix(rng, conv.output_shape().size(), batch);
  for (auto _ : state) {
    auto y = conv.forward(p.view(), x);
    benchmark::DoNotOptimize(y.data());
    auto dx = conv.backward_input(p.view(), dy, ParamGrads::kCompute);
    benchmark::DoNotOptimize(dx.data());
    benchmark::ClobberMemory();
  }
  const ImageShape out = conv.output_shape();
  const double product = 2.0 * batch * out.height * out.width * out.channels * o.kernel * o.kernel * in.channels;
  set_gflops(state, 3 * product);
}

// The CarRacing document's trunk at its batch of 64, and DrQ-v2's first two layers (84 x 84,
// a stack of 3 RGB frames, 32 channels, batch 256).
BENCHMARK_CAPTURE(BM_Conv2dForwardBackward, doc1_96x96x1_k4s4, ImageShape{96, 96, 1}, Conv2dOptions{4, 4, 4, 0}, 64)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Conv2dForwardBackward, doc2_24x24x4_k4s2, ImageShape{24, 24, 4}, Conv2dOptions{8, 4, 2, 0}, 64)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Conv2dForwardBackward, doc3_11x11x8_k4s2, ImageShape{11, 11, 8}, Conv2dOptions{12, 4, 2, 0}, 64)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Conv2dForwardBackward, drq1_84x84x9_k3s2, ImageShape{84, 84, 9}, Conv2dOptions{32, 3, 2, 0}, 256)->Unit(benchmark::kMillisecond);
BENCHMARK_CAPTURE(BM_Conv2dForwardBackward, drq2_41x41x32_k3s1, ImageShape{41, 41, 32}, Conv2dOptions{32, 3, 1, 0}, 256)->Unit(benchmark::kMillisecond);

const std::vector<int> k400x300 = {4, 400, 300, 1};
const std::vector<int> k256x256 = {4, 256, 256, 1};

BENCHMARK_CAPTURE(BM_MlpForwardBackward, 400_300, k400x300)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_MlpForwardBackward, 256_256, k256x256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_EigenReference, 400_300, k400x300)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_EigenReference, 256_256, k256x256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_MlpForward, 400_300, k400x300)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_MlpForward, 256_256, k256x256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_MlpForwardOneSample, 400_300, k400x300)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_MlpForwardInputGradient, 400_300, k400x300)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_MlpForwardInputGradient, 256_256, k256x256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_AdamStep, 400_300, k400x300)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_PolyakAverage, 400_300, k400x300)->Unit(benchmark::kMicrosecond);

}  // namespace
}  // namespace polyak::nn

BENCHMARK_MAIN();
