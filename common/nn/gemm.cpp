// GCC 12 reports its own AVX-512 intrinsics (the `__Y = __Y` idiom of _mm512_undefined_*)
// as maybe-uninitialized wherever Eigen's kernels inline them: GCC bug 105593, fixed in 12.3.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/gemm.h"

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <immintrin.h>
#include <stdexcept>
#include <type_traits>
#include <utility>

#if !(EIGEN_WORLD_VERSION == 3 && EIGEN_MAJOR_VERSION == 4)
#error "gemm.cpp calls Eigen 3.4 internals (general_matrix_matrix_product); re-check them"
#endif

namespace polyak::nn {
namespace {

using Eigen::Index;

// Eigen's blocking object, pointed at buffers we own: Eigen then packs into them instead of
// allocating (see ei_declare_aligned_stack_constructed_variable in GeneralMatrixMatrix.h).
template <typename Scalar>
class BorrowedBlocking : public Eigen::internal::level3_blocking<Scalar, Scalar> {
 public:
  BorrowedBlocking(const GemmBlocking& b, GemmWorkspace<Scalar>& ws) {
    this->m_kc = b.kc;
    this->m_mc = b.mc;
    this->m_nc = b.nc;
    this->m_blockA = ws.lhs.data();
    this->m_blockB = ws.rhs.data();
  }
};

template <typename Scalar, int LhsOrder, int RhsOrder>
void packed_gemm(Index m, Index n, Index k, const Scalar* a, Index lda, const Scalar* b,
                 Index ldb, Scalar* c, Index ldc, const GemmBlocking& blocking,
                 GemmWorkspace<Scalar>& ws) {
  BorrowedBlocking<Scalar> borrowed(blocking, ws);
  Eigen::internal::general_matrix_matrix_product<Index, Scalar, LhsOrder, false, Scalar, RhsOrder,
                                                 false, Eigen::ColMajor, 1>::run(m, n, k, a, lda, b,
                                                                                 ldb, c, 1, ldc,
                                                                                 Scalar(1),
                                                                                 borrowed, nullptr);
}

template <typename Scalar>
using StridedMap = Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>, 0,
                              Eigen::OuterStride<>>;
template <typename Scalar>
using StridedVector =
    Eigen::Map<const Eigen::Matrix<Scalar, Eigen::Dynamic, 1>, 0, Eigen::InnerStride<>>;

// c (contiguous, m) += op_a(A) * v, where v is column 0 of op_b(B).
template <typename Scalar>
void gemv_column(Op op_a, Op op_b, Index m, Index k, const Scalar* a, Index lda,
                 const Scalar* b, Index ldb, Scalar* c) {
  Eigen::Map<Eigen::Matrix<Scalar, Eigen::Dynamic, 1>> dst(c, m);
  // op_b(B) is k x 1: B itself (contiguous) or the transpose of a 1 x k row (stride ldb).
  const StridedVector<Scalar> v(b, k, Eigen::InnerStride<>(op_b == Op::kNoTrans ? 1 : ldb));
  if (op_a == Op::kNoTrans) {
    dst.noalias() += StridedMap<Scalar>(a, m, k, Eigen::OuterStride<>(lda)) * v;
  } else {
    dst.noalias() += StridedMap<Scalar>(a, k, m, Eigen::OuterStride<>(lda)).transpose() * v;
  }
}

// c (row 0 of C, stride ldc, n) += u^T * op_b(B), where u^T is row 0 of op_a(A).
template <typename Scalar>
void gemv_row(Op op_a, Op op_b, Index n, Index k, const Scalar* a, Index lda, const Scalar* b,
              Index ldb, Scalar* c, Index ldc) {
  Eigen::Map<Eigen::Matrix<Scalar, 1, Eigen::Dynamic>, 0, Eigen::InnerStride<>> dst(
      c, n, Eigen::InnerStride<>(ldc));
  // op_a(A) is 1 x k: a row of A (stride lda) or the transpose of a k x 1 column (contiguous).
  const StridedVector<Scalar> u(a, k, Eigen::InnerStride<>(op_a == Op::kNoTrans ? lda : 1));
  if (op_b == Op::kNoTrans) {
    dst.noalias() += u.transpose() * StridedMap<Scalar>(b, k, n, Eigen::OuterStride<>(ldb));
  } else {
    dst.noalias() +=
        u.transpose() * StridedMap<Scalar>(b, n, k, Eigen::OuterStride<>(ldb)).transpose();
  }
}

constexpr Index kGemvColumnsBelow = 8;  // measured: tests/bench/actor_bench, 256-256 at 4 environments

#if defined(__AVX512F__)
// C += A op(B) for float, A plain column-major, B plain or transposed, without packing
// either operand: a block of R x 16 rows and C columns of the result stays in R*C registers
// while the depth loop reads one column of A (R vectors, contiguous) and broadcasts one
// value of each column of op(B). For a layer's forward pass (A = weights, B = activations)
// and its weight gradient (g x^T) this skips the packing that costs Eigen's GEBP a fifth of
// the time at 64-64 x 100.
template <bool kTransB, int R, int C>
void unpacked_block(Index k, const float* a, Index lda, const float* b, Index ldb, float* c, Index ldc) {
  __m512 acc[R][C];
  for (int j = 0; j < C; ++j) {
    for (int r = 0; r < R; ++r) acc[r][j] = _mm512_loadu_ps(c + j * ldc + 16 * r);
  }
  for (Index p = 0; p < k; ++p) {
    __m512 column[R];
    for (int r = 0; r < R; ++r) column[r] = _mm512_loadu_ps(a + p * lda + 16 * r);
    for (int j = 0; j < C; ++j) {
      // op(B)(p, j): B(p, j), or B(j, p) when B enters transposed (a weight gradient g x^T).
      const __m512 x = _mm512_set1_ps(kTransB ? b[j + p * ldb] : b[p + j * ldb]);
      for (int r = 0; r < R; ++r) acc[r][j] = _mm512_fmadd_ps(column[r], x, acc[r][j]);
    }
  }
  for (int j = 0; j < C; ++j) {
    for (int r = 0; r < R; ++r) _mm512_storeu_ps(c + j * ldc + 16 * r, acc[r][j]);
  }
}

using UnpackedBlock = void (*)(Index, const float*, Index, const float*, Index, float*, Index);
template <bool kTransB, int R, int... Cs>
constexpr std::array<UnpackedBlock, sizeof...(Cs)> unpacked_row(std::integer_sequence<int, Cs...>) {
  return {&unpacked_block<kTransB, R, Cs + 1>...};
}
constexpr int kUnpackedColumns = 6;  // 4 x 6 accumulators + 4 columns + 1 broadcast: 29 of 32 registers
template <bool kTransB>
constexpr std::array<std::array<UnpackedBlock, kUnpackedColumns>, 4> kUnpackedBlocks = {
    unpacked_row<kTransB, 1>(std::make_integer_sequence<int, kUnpackedColumns>()),
    unpacked_row<kTransB, 2>(std::make_integer_sequence<int, kUnpackedColumns>()),
    unpacked_row<kTransB, 3>(std::make_integer_sequence<int, kUnpackedColumns>()),
    unpacked_row<kTransB, 4>(std::make_integer_sequence<int, kUnpackedColumns>())};

// Where the unpacked kernel serves: rows a multiple of 16 (whole vectors) and a depth of 8
// or more (below, loading and storing C dominates and Eigen's path is faster). Measured
// with tests/bench/learner_bench (TD3 updates/s): 64-64 x 100 7.5k -> 8.9k, 256-256 x 256
// 292 -> 316, 400-300 unchanged (its 300-row layers stay packed: a masked last vector made
// them slower there).
bool unpacked_fits(Index m, Index k) { return m % 16 == 0 && k >= 8; }

void unpacked_gemm(bool trans_b, Index m, Index n, Index k, const float* a, Index lda, const float* b, Index ldb,
                   float* c, Index ldc) {
  const auto& blocks = trans_b ? kUnpackedBlocks<true> : kUnpackedBlocks<false>;
  for (Index i = 0; i < m; i += 64) {
    const Index r = std::min<Index>(4, (m - i) / 16);
    for (Index j = 0; j < n; j += kUnpackedColumns) {
      const Index cols = std::min<Index>(kUnpackedColumns, n - j);
      const float* bj = trans_b ? b + j : b + j * ldb;  // column j of op(B)
      blocks[size_t(r - 1)][size_t(cols - 1)](k, a + i, lda, bj, ldb, c + j * ldc + i, ldc);
    }
  }
}
#endif

}  // namespace

template <typename Scalar>
GemmBlocking gemm_blocking(Index m, Index n, Index k) {
  // As gemm_blocking_space does for a column-major destination with l3 blocking.
  GemmBlocking b{k, m, n};
  Eigen::internal::computeProductBlockingSizes<Scalar, Scalar, 1>(b.kc, b.mc, b.nc, Index(1));
  return b;
}

template <typename Scalar>
void gemm_accumulate(Op op_a, Op op_b, Index m, Index n, Index k, const Scalar* a, Index lda,
                     const Scalar* b, Index ldb, Scalar* c, Index ldc,
                     const GemmBlocking& blocking, GemmWorkspace<Scalar>& workspace) {
  if (m == 0 || n == 0 || k == 0) return;
  if (n == 1) return gemv_column(op_a, op_b, m, k, a, lda, b, ldb, c);
  if (m == 1) return gemv_row(op_a, op_b, n, k, a, lda, b, ldb, c, ldc);
  if (n < kGemvColumnsBelow && op_b == Op::kNoTrans) {
    // A few columns (an actor's handful of environments): packing the weights costs more
    // than reading them once per column.
    for (Index j = 0; j < n; ++j) gemv_column(op_a, op_b, m, k, a, lda, b + j * ldb, ldb, c + j * ldc);
    return;
  }
  if (!workspace.covers(blocking) || blocking.kc <= 0 || blocking.mc <= 0 || blocking.nc <= 0) {
    throw std::logic_error("gemm_accumulate: the packing workspace does not cover the blocking");
  }
#if defined(__AVX512F__)
  if constexpr (std::is_same_v<Scalar, float>) {
    if (op_a == Op::kNoTrans && n >= kGemvColumnsBelow && unpacked_fits(m, k)) {
      return unpacked_gemm(op_b == Op::kTrans, m, n, k, a, lda, b, ldb, c, ldc);
    }
  }
#endif
  constexpr int kCol = Eigen::ColMajor;
  constexpr int kRow = Eigen::RowMajor;  // a transposed column-major operand
  const bool ta = op_a == Op::kTrans;
  const bool tb = op_b == Op::kTrans;
  if (!ta && !tb) packed_gemm<Scalar, kCol, kCol>(m, n, k, a, lda, b, ldb, c, ldc, blocking, workspace);
  if (!ta && tb) packed_gemm<Scalar, kCol, kRow>(m, n, k, a, lda, b, ldb, c, ldc, blocking, workspace);
  if (ta && !tb) packed_gemm<Scalar, kRow, kCol>(m, n, k, a, lda, b, ldb, c, ldc, blocking, workspace);
  if (ta && tb) packed_gemm<Scalar, kRow, kRow>(m, n, k, a, lda, b, ldb, c, ldc, blocking, workspace);
}

template GemmBlocking gemm_blocking<float>(Index, Index, Index);
template GemmBlocking gemm_blocking<double>(Index, Index, Index);
template void gemm_accumulate<float>(Op, Op, Index, Index, Index, const float*, Index,
                                     const float*, Index, float*, Index, const GemmBlocking&,
                                     GemmWorkspace<float>&);
template void gemm_accumulate<double>(Op, Op, Index, Index, Index, const double*, Index,
                                      const double*, Index, double*, Index, const GemmBlocking&,
                                      GemmWorkspace<double>&);

}  // namespace polyak::nn
