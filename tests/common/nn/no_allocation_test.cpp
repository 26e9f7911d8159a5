// The hot loop of a learner allocates nothing: forward, backward, the Adam step, Polyak
// averaging and the loss are checked here with every heap allocation of the process counted
// (tests/support/allocation_counter.h, which also counts Eigen's std::malloc).

// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include <gtest/gtest.h>

#include <Eigen/Core>

#include <atomic>
#include <cerrno>
#include <cstddef>
#include <cstdlib>
#include <new>
#include <vector>

#include "common/nn/adam.h"
#include "common/nn/loss.h"
#include "common/nn/mlp.h"
#include "common/nn/polyak.h"
#include "common/rng.h"
#include "tests/support/allocation_counter.h"

namespace {
void* volatile g_sink;  // keeps the positive-control allocations from being elided
}  // namespace

namespace polyak::nn {
namespace {

using Eigen::MatrixXf;

MatrixXf random_matrix(Rng& rng, int rows, int cols) {
  MatrixXf m(rows, cols);
  for (Eigen::Index i = 0; i < m.size(); ++i) m.data()[i] = static_cast<float>(rng.normal());
  return m;
}

TEST(NoAllocationTest, TheCounterSeesNewAndMalloc) {
  AllocationCounter counter;
  g_sink = new int(3);
  delete static_cast<int*>(g_sink);
  EXPECT_GE(counter.count(), 1);
#if POLYAK_COUNTS_MALLOC
  const long after_new = counter.count();
  g_sink = std::malloc(16);
  std::free(g_sink);
  EXPECT_EQ(counter.count(), after_new + 1);
#endif
}

#if POLYAK_COUNTS_MALLOC
// Why common/nn/gemm.h exists: a plain Eigen product of a 400x300 layer at batch 256 mallocs
// its packing buffers on every call.
TEST(NoAllocationTest, ThePlainEigenProductOfALayerDoesAllocate) {
  const MatrixXf w = MatrixXf::Random(300, 400);
  const MatrixXf x = MatrixXf::Random(400, 256);
  MatrixXf y(300, 256);
  AllocationCounter counter;
  y.noalias() = w * x;
  EXPECT_GT(counter.count(), 0);
}
#endif

struct NetworkCase {
  std::vector<int> sizes;
  Activation hidden;
  Activation output;
};

TEST(NoAllocationTest, ForwardAndBackwardAllocateNothing) {
  Rng rng(1);
  for (const NetworkCase& c : {NetworkCase{{23, 400, 300, 1}, Activation::kRelu,
                                           Activation::kIdentity},   // a TD3 critic
                               NetworkCase{{17, 400, 300, 6}, Activation::kRelu,
                                           Activation::kTanh},       // a TD3 actor
                               NetworkCase{{4, 256, 256, 1}, Activation::kTanh,
                                           Activation::kRelu}}) {
    Mlp net(c.sizes, c.hidden, c.output, 256);
    net.init_ddpg(rng);
    for (int batch : {256, 100, 1}) {
      const MatrixXf x = random_matrix(rng, net.input_size(), batch);
      const MatrixXf dy = random_matrix(rng, net.output_size(), batch);
      AllocationCounter counter;
      net.forward(x);
      net.backward(dy);
      net.backward_input(dy, ParamGrads::kSkip);
      net.backward_input(dy, ParamGrads::kCompute);
      net.forward(x.leftCols(batch / 2 + 1));  // a block of a larger matrix binds without a copy
      EXPECT_EQ(counter.count(), 0) << "sizes[1] " << c.sizes[1] << ", batch " << batch;
    }
  }
}

TEST(NoAllocationTest, AdamStepPolyakAverageAndLossAllocateNothing) {
  Mlp online({23, 400, 300, 1}, Activation::kRelu, Activation::kIdentity, 256);
  Rng rng(2);
  online.init_ddpg(rng);
  Mlp target = online;
  Adam adam(online.num_params());
  const MatrixXf x = random_matrix(rng, 23, 256);
  const MatrixXf y = random_matrix(rng, 1, 256);
  MatrixXf dq(1, 256);

  AllocationCounter counter;
  const float loss = mse_loss(online.forward(x), y, dq);
  online.backward(dq);
  adam.step(online.params(), online.grads());
  polyak_average(target.params(), online.params(), 0.005f);
  EXPECT_EQ(counter.count(), 0);
  EXPECT_GT(loss, 0.0f);
}

}  // namespace
}  // namespace polyak::nn
