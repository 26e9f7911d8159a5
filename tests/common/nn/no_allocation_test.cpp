// The hot loop of a learner allocates nothing: forward, backward, the Adam step, Polyak
// averaging and the loss are checked here with every heap allocation of the process counted.
//
// Counting operator new alone would miss Eigen, whose internal buffers come from std::malloc
// (Eigen::internal::aligned_malloc). So this executable also interposes the C allocator
// (malloc, calloc, realloc, aligned_alloc, memalign, posix_memalign), forwarding to glibc's
// __libc_* entry points: a definition in the executable takes precedence over libc's for
// every caller, shared libraries included. Under AddressSanitizer, which owns the C
// allocator, only operator new is counted.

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

#if defined(__SANITIZE_ADDRESS__)
#define POLYAK_COUNTS_MALLOC 0
#else
#define POLYAK_COUNTS_MALLOC 1
#endif

namespace {

std::atomic<bool> g_counting{false};
std::atomic<long> g_allocations{0};

void note_allocation() {
  if (g_counting.load(std::memory_order_relaxed)) {
    g_allocations.fetch_add(1, std::memory_order_relaxed);
  }
}

// Counts the heap allocations made while it is alive.
class AllocationCounter {
 public:
  AllocationCounter() {
    g_allocations = 0;
    g_counting = true;
  }
  ~AllocationCounter() { g_counting = false; }
  long count() const { return g_allocations.load(); }
};

void* volatile g_sink;  // keeps the positive-control allocations from being elided

}  // namespace

#if POLYAK_COUNTS_MALLOC
extern "C" {
void* __libc_malloc(std::size_t size);
void* __libc_calloc(std::size_t count, std::size_t size);
void* __libc_realloc(void* p, std::size_t size);
void* __libc_memalign(std::size_t alignment, std::size_t size);
void __libc_free(void* p);

void* malloc(std::size_t size) noexcept {
  note_allocation();
  return __libc_malloc(size);
}
void* calloc(std::size_t count, std::size_t size) noexcept {
  note_allocation();
  return __libc_calloc(count, size);
}
void* realloc(void* p, std::size_t size) noexcept {
  note_allocation();
  return __libc_realloc(p, size);
}
void* aligned_alloc(std::size_t alignment, std::size_t size) noexcept {
  note_allocation();
  return __libc_memalign(alignment, size);
}
void* memalign(std::size_t alignment, std::size_t size) noexcept {
  note_allocation();
  return __libc_memalign(alignment, size);
}
int posix_memalign(void** out, std::size_t alignment, std::size_t size) noexcept {
  note_allocation();
  void* p = __libc_memalign(alignment, size);
  if (p == nullptr) return ENOMEM;
  *out = p;
  return 0;
}
void free(void* p) noexcept { __libc_free(p); }
}  // extern "C"
#endif  // POLYAK_COUNTS_MALLOC

// Replaceable global allocation functions: the counting that works under every build.
void* operator new(std::size_t size) {
  note_allocation();
  if (void* p = std::malloc(size == 0 ? 1 : size)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size) { return ::operator new(size); }
void* operator new(std::size_t size, std::align_val_t alignment) {
  note_allocation();
  const auto a = static_cast<std::size_t>(alignment);
  const std::size_t rounded = (size + a - 1) / a * a;  // aligned_alloc wants a multiple
  if (void* p = std::aligned_alloc(a, rounded == 0 ? a : rounded)) return p;
  throw std::bad_alloc();
}
void* operator new[](std::size_t size, std::align_val_t alignment) {
  return ::operator new(size, alignment);
}
void operator delete(void* p) noexcept { std::free(p); }
void operator delete[](void* p) noexcept { std::free(p); }
void operator delete(void* p, std::size_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t) noexcept { std::free(p); }
void operator delete(void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::align_val_t) noexcept { std::free(p); }
void operator delete(void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }
void operator delete[](void* p, std::size_t, std::align_val_t) noexcept { std::free(p); }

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
