// GCC 12 reports its own AVX-512 intrinsics (the `__Y = __Y` idiom of _mm512_undefined_*)
// as maybe-uninitialized wherever Eigen's kernels inline them: GCC bug 105593, fixed in 12.3.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/gemm.h"

#include <Eigen/Core>

#include <stdexcept>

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
