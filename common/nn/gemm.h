// Matrix products that never touch the heap.
//
// `dst.noalias() = a * b` in Eigen 3.4 allocates its packing buffers with malloc on every
// call once they exceed EIGEN_STACK_ALLOCATION_LIMIT (128 KiB), which every 400x300 layer
// product at batch 256 does (about 0.5 MiB). Here the cache blocking is computed once, when
// a network is built, and the packing goes into buffers the caller owns; the product itself
// is Eigen's own GEBP kernel, except where an unpacked AVX-512 kernel of ours is faster
// (C += A op(B) with A plain: a layer's forward pass and weight gradient; see gemm.cpp), and
// one GEMV per column for fewer than 8 columns. The bias, the ReLU and the ReLU's derivative
// ride along with the product (GemmTerms) instead of being separate passes over memory.
//
// This reaches into Eigen::internal (general_matrix_matrix_product, level3_blocking), whose
// signatures are those of Eigen 3.4; gemm.cpp refuses to compile against another series.
#pragma once

#include <Eigen/Core>

#include <algorithm>
#include <cstddef>
#include <initializer_list>

#include "common/nn/aligned_buffer.h"

namespace polyak::nn {

// Whether a column-major operand enters a product as itself or transposed.
enum class Op { kNoTrans, kTrans };

// Cache block sizes of one product shape (depth kc, rows mc, columns nc), from Eigen's
// heuristic for this CPU's caches. Any blocking gives the right product for any shape (the
// kernel clamps blocks to the actual sizes and loops over the rest); the one computed for
// the shape at hand is the fast one.
struct GemmBlocking {
  Eigen::Index kc = 0;
  Eigen::Index mc = 0;
  Eigen::Index nc = 0;

  std::size_t lhs_pack_size() const { return static_cast<std::size_t>(kc * mc); }
  std::size_t rhs_pack_size() const { return static_cast<std::size_t>(kc * nc); }
};

// The blocking of C (m x n) += A (m x k) * B (k x n).
template <typename Scalar>
GemmBlocking gemm_blocking(Eigen::Index m, Eigen::Index n, Eigen::Index k);

// Rows x depth of the lhs panel the unpacked kernel copies A into when A's columns are not
// whole 64-byte lines (a 300-row layer), or transposes A into when it enters transposed (a
// layer's input gradient W^T g): gemm.cpp.
inline constexpr std::size_t kGemmPanelSize = 64 * 128;

// Packing buffers for the lhs and rhs blocks, sized once for the largest blocking they serve,
// and the unpacked kernel's aligned lhs panel.
template <typename Scalar>
struct GemmWorkspace {
  GemmWorkspace() = default;
  GemmWorkspace(std::size_t lhs_size, std::size_t rhs_size)
      : lhs(lhs_size), rhs(rhs_size), panel(kGemmPanelSize) {}
  // Large enough for each of `blockings` (a layer's forward and backward products).
  explicit GemmWorkspace(std::initializer_list<GemmBlocking> blockings)
      : GemmWorkspace(largest(blockings, &GemmBlocking::lhs_pack_size), largest(blockings, &GemmBlocking::rhs_pack_size)) {}

  bool covers(const GemmBlocking& b) const {
    return b.lhs_pack_size() <= lhs.size() && b.rhs_pack_size() <= rhs.size() &&
           panel.size() == kGemmPanelSize;
  }

  AlignedBuffer<Scalar> lhs;
  AlignedBuffer<Scalar> rhs;
  AlignedBuffer<Scalar> panel;

 private:
  static std::size_t largest(std::initializer_list<GemmBlocking> blockings, std::size_t (GemmBlocking::*size)() const) {
    std::size_t most = 0;
    for (const GemmBlocking& b : blockings) most = std::max(most, (b.*size)());
    return most;
  }
};

// What a product starts from and what happens to it before it is stored: the passes a
// layer would otherwise make over its output, done while the result is in registers.
enum class Start {
  kAccumulate,  // C += op_a(A) op_b(B)
  kZero,        // C  = op_a(A) op_b(B)
  kBias,        // C  = op_a(A) op_b(B) + bias 1^T (bias: m values)
};
enum class Finish {
  kNone,
  kRelu,      // C <- max(0, C); NaN stays NaN so that divergence shows
  kReluGate,  // C(i, j) <- gate(i, j) > 0 ? C(i, j) : 0 (gate: a ReLU layer's output, m x n
              // with leading dimension ldc): back-propagation through that ReLU
};
template <typename Scalar>
struct GemmTerms {
  Start start = Start::kAccumulate;
  const Scalar* bias = nullptr;
  Finish finish = Finish::kNone;
  const Scalar* gate = nullptr;
  Scalar* row_sums = nullptr;  // if set, row_sums[i] += sum_j C(i, j) of the finished C
};

// C = start + op_a(A) * op_b(B), then finish; all column-major with leading dimensions lda,
// ldb, ldc; op_a(A) is m x k and op_b(B) is k x n. C must not overlap A, B or the terms'
// vectors. When A is 64-byte aligned and lda is a multiple of 16 (of 64 bytes), its columns
// are read as whole vectors: rows up to m rounded up to 16, so every column, the last too,
// must have lda readable values (their values past m do not matter; zeros are fastest).
// `workspace` must cover `blocking` (std::logic_error otherwise). Products with
// m == 1 or n == 1 go to Eigen's GEMV, whose temporaries are on the stack while a vector
// stays under 128 KiB. Allocates nothing.
template <typename Scalar>
void gemm(Op op_a, Op op_b, Eigen::Index m, Eigen::Index n, Eigen::Index k, const Scalar* a,
          Eigen::Index lda, const Scalar* b, Eigen::Index ldb, Scalar* c, Eigen::Index ldc,
          const GemmBlocking& blocking, GemmWorkspace<Scalar>& workspace,
          const GemmTerms<Scalar>& terms = {});

extern template GemmBlocking gemm_blocking<float>(Eigen::Index, Eigen::Index, Eigen::Index);
extern template GemmBlocking gemm_blocking<double>(Eigen::Index, Eigen::Index, Eigen::Index);
extern template void gemm<float>(Op, Op, Eigen::Index, Eigen::Index, Eigen::Index, const float*,
                                 Eigen::Index, const float*, Eigen::Index, float*, Eigen::Index,
                                 const GemmBlocking&, GemmWorkspace<float>&,
                                 const GemmTerms<float>&);
extern template void gemm<double>(Op, Op, Eigen::Index, Eigen::Index, Eigen::Index, const double*,
                                  Eigen::Index, const double*, Eigen::Index, double*,
                                  Eigen::Index, const GemmBlocking&, GemmWorkspace<double>&,
                                  const GemmTerms<double>&);

}  // namespace polyak::nn
