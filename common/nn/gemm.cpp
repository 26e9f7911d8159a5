// GCC 12 reports its own AVX-512 intrinsics (the `__Y = __Y` idiom of _mm512_undefined_*)
// as maybe-uninitialized wherever Eigen's kernels inline them: GCC bug 105593, fixed in 12.3.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/gemm.h"

#include <Eigen/Core>

#include <algorithm>
#include <array>
#include <cstdint>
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
bool by_columns(Op op_b, Index n) { return n < kGemvColumnsBelow && op_b == Op::kNoTrans; }

// C += op_a(A) op_b(B) by GEMV or Eigen's packed GEBP.
template <typename Scalar>
void accumulate(Op op_a, Op op_b, Index m, Index n, Index k, const Scalar* a, Index lda,
                const Scalar* b, Index ldb, Scalar* c, Index ldc, const GemmBlocking& blocking,
                GemmWorkspace<Scalar>& workspace) {
  if (k == 0) return;
  if (n == 1) return gemv_column(op_a, op_b, m, k, a, lda, b, ldb, c);
  if (m == 1) return gemv_row(op_a, op_b, n, k, a, lda, b, ldb, c, ldc);
  if (by_columns(op_b, n)) {
    // A few columns (an actor's handful of environments): packing the weights costs more
    // than reading them once per column.
    for (Index j = 0; j < n; ++j) gemv_column(op_a, op_b, m, k, a, lda, b + j * ldb, ldb, c + j * ldc);
    return;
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

// The passes of GemmTerms for the paths that do not fuse them: before the product...
template <typename Scalar>
void apply_start(const GemmTerms<Scalar>& t, Index m, Index n, Scalar* c, Index ldc) {
  if (t.start == Start::kAccumulate) return;
  for (Index j = 0; j < n; ++j) {
    Scalar* cj = c + j * ldc;
    if (t.start == Start::kZero) std::fill_n(cj, m, Scalar(0));
    if (t.start == Start::kBias) std::copy_n(t.bias, m, cj);
  }
}

// ... and after it (Eigen's vectorised array expressions).
template <typename Scalar>
void apply_finish(const GemmTerms<Scalar>& t, Index m, Index n, Scalar* c, Index ldc) {
  using Array = Eigen::Array<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  Eigen::Map<Array, 0, Eigen::OuterStride<>> result(c, m, n, Eigen::OuterStride<>(ldc));
  // (x < 0) ? 0 : x, so that NaN passes.
  if (t.finish == Finish::kRelu) result = (result < Scalar(0)).select(Scalar(0), result);
  if (t.finish == Finish::kReluGate) {
    const Eigen::Map<const Array, 0, Eigen::OuterStride<>> gate(t.gate, m, n, Eigen::OuterStride<>(ldc));
    result = (gate > Scalar(0)).select(result, Scalar(0));
  }
  if (t.row_sums != nullptr) {
    Eigen::Map<Eigen::Array<Scalar, Eigen::Dynamic, 1>>(t.row_sums, m) += result.rowwise().sum();
  }
}

#if defined(__AVX512F__)
// C = start + A op(B), then finish, for float, A plain column-major, B plain or transposed,
// without packing either operand: a block of R x 16 rows and C columns of the result stays
// in R*C registers while the depth loop reads one column of A (R vectors, contiguous) and
// broadcasts one value of each column of op(B). For a layer's forward pass (A = weights,
// B = activations) and its weight gradient (g x^T) this skips the packing that costs Eigen's
// GEBP a fifth of the time at 64-64 x 100. The last of the R vectors of C and of the terms
// is masked to `tail` rows when kTail (a 300-row layer: 18 vectors and 12 rows); A is then
// a panel padded with zeros to whole vectors (masked loads in the depth loop cost a 300-row
// product 20%: tests/bench/nn_bench BM_Gemm).
struct BlockPass {
  bool first;  // this depth chunk starts the product: C comes from the terms' start
  bool last;   // and this one ends it: the terms' finish applies
};

// Every loop over the R x C block fully unrolled: GCC otherwise keeps the accumulators
// of the start and finish code in a stack array, 48 spills and reloads of 64 bytes around
// every depth loop. The 300x256x400 forward product alone +3% (tests/bench/nn_bench).
#define KERNEL_UNROLL _Pragma("GCC unroll 16")

template <bool kTransB, bool kTail, int R, int C>
void unpacked_block(Index k, const float* a, Index lda, const float* b, Index ldb, float* c,
                    Index ldc, __mmask16 tail, const GemmTerms<float>& t, BlockPass pass) {
  const auto mask = [tail](int r) -> __mmask16 { return kTail && r == R - 1 ? tail : 0xFFFF; };
  const auto load = [&](int r, const float* p) {
    return kTail && r == R - 1 ? _mm512_maskz_loadu_ps(tail, p) : _mm512_loadu_ps(p);
  };
  __m512 acc[R][C];
  if (!pass.first || t.start == Start::kAccumulate) {
    KERNEL_UNROLL
    for (int j = 0; j < C; ++j) {
      KERNEL_UNROLL
      for (int r = 0; r < R; ++r) acc[r][j] = load(r, c + j * ldc + 16 * r);
    }
  } else {
    KERNEL_UNROLL
    for (int r = 0; r < R; ++r) {
      const __m512 start = t.start == Start::kBias ? load(r, t.bias + 16 * r) : _mm512_setzero_ps();
      KERNEL_UNROLL
      for (int j = 0; j < C; ++j) acc[r][j] = start;
    }
  }
  // The next column block's C and the first lines of its B columns, into L1 while this
  // block computes: a block otherwise starts by waiting on them (the last block prefetches
  // past its C, harmlessly). With the unrolling, TD3 at 400-300 +2-3% (paired A/B,
  // tests/bench/learner_bench; alone each read +4-5% in unpaired medians on a noisy host).
  KERNEL_UNROLL
  for (int j = 0; j < C; ++j) {
    KERNEL_UNROLL
    for (int r = 0; r < R; ++r) {
      _mm_prefetch(reinterpret_cast<const char*>(c + (C + j) * ldc + 16 * r), _MM_HINT_T0);
    }
    if (!kTransB) {
      _mm_prefetch(reinterpret_cast<const char*>(b + (C + j) * ldb), _MM_HINT_T0);
      _mm_prefetch(reinterpret_cast<const char*>(b + (C + j) * ldb + 16), _MM_HINT_T0);
    }
  }
  for (Index p = 0; p < k; ++p) {
    __m512 column[R];
    KERNEL_UNROLL
    for (int r = 0; r < R; ++r) column[r] = _mm512_loadu_ps(a + p * lda + 16 * r);
    KERNEL_UNROLL
    for (int j = 0; j < C; ++j) {
      // op(B)(p, j): B(p, j), or B(j, p) when B enters transposed (a weight gradient g x^T).
      const __m512 x = _mm512_set1_ps(kTransB ? b[j + p * ldb] : b[p + j * ldb]);
      KERNEL_UNROLL
      for (int r = 0; r < R; ++r) acc[r][j] = _mm512_fmadd_ps(column[r], x, acc[r][j]);
    }
  }
  if (pass.last) {
    const __m512 zero = _mm512_setzero_ps();
    KERNEL_UNROLL
    for (int j = 0; j < C; ++j) {
      KERNEL_UNROLL
      for (int r = 0; r < R; ++r) {
        // max(0, x) returns its second operand when either is NaN: NaN passes.
        if (t.finish == Finish::kRelu) acc[r][j] = _mm512_max_ps(zero, acc[r][j]);
        if (t.finish == Finish::kReluGate) {
          const __m512 gate = load(r, t.gate + j * ldc + 16 * r);
          acc[r][j] = _mm512_maskz_mov_ps(_mm512_cmp_ps_mask(gate, zero, _CMP_GT_OQ), acc[r][j]);
        }
      }
    }
    if (t.row_sums != nullptr) {
      KERNEL_UNROLL
      for (int r = 0; r < R; ++r) {
        __m512 sum = load(r, t.row_sums + 16 * r);
        KERNEL_UNROLL
        for (int j = 0; j < C; ++j) sum = _mm512_add_ps(sum, acc[r][j]);
        _mm512_mask_storeu_ps(t.row_sums + 16 * r, mask(r), sum);
      }
    }
  }
  KERNEL_UNROLL
  for (int j = 0; j < C; ++j) {
    KERNEL_UNROLL
    for (int r = 0; r < R; ++r) _mm512_mask_storeu_ps(c + j * ldc + 16 * r, mask(r), acc[r][j]);
  }
}

#undef KERNEL_UNROLL

using UnpackedBlock = void (*)(Index, const float*, Index, const float*, Index, float*, Index,
                               __mmask16, const GemmTerms<float>&, BlockPass);
// Columns of a block of R vectors: R x C accumulators + R columns of A + 1 broadcast within
// the 32 registers, 4 x 6 and 3 x 8 using 29 and 28.
constexpr int kMaxUnpackedColumns = 12;
constexpr std::array<int, 4> kUnpackedColumns = {12, 12, 8, 6};
template <bool kTransB, bool kTail, int R, int... Cs>
constexpr std::array<UnpackedBlock, kMaxUnpackedColumns> unpacked_row(std::integer_sequence<int, Cs...>) {
  return {&unpacked_block<kTransB, kTail, R, Cs + 1>...};
}
template <bool kTransB, bool kTail, int R>
constexpr std::array<UnpackedBlock, kMaxUnpackedColumns> unpacked_row() {
  return unpacked_row<kTransB, kTail, R>(std::make_integer_sequence<int, kUnpackedColumns[R - 1]>());
}
template <bool kTransB, bool kTail>
constexpr std::array<std::array<UnpackedBlock, kMaxUnpackedColumns>, 4> kUnpackedBlocks = {
    unpacked_row<kTransB, kTail, 1>(), unpacked_row<kTransB, kTail, 2>(),
    unpacked_row<kTransB, kTail, 3>(), unpacked_row<kTransB, kTail, 4>()};

// Where the unpacked kernel serves: at least 16 rows, any depth. At a first layer's depth of
// 3 or 4 it is slower than Eigen's path for C += A B alone (C is loaded and stored for a few
// FMAs), but a layer starts from its bias and ends with its ReLU in registers, which made
// TD3 at 64-64 x 100 7% faster than with a depth of 8 or more (tests/bench/learner_bench).
bool unpacked_fits(Index m, Index k) { return m >= 16 && k >= 1; }

// Depth chunk: a 64-row panel of A over kUnpackedDepth columns (32 KiB) stays in L1 while
// every column block of C passes over it.
constexpr Index kUnpackedDepth = 128;
static_assert(kGemmPanelSize == 64 * kUnpackedDepth);

// Copies rows [0, rows) of `depth` columns of A into `panel` with leading dimension 64 and
// zeros past `rows` up to the next whole vector: the last row block of a ragged A reads
// whole vectors from there (their extra lanes are never stored; zeros, so that no stale
// subnormal slows the FMAs). Every row block of a ragged or unaligned A goes through the
// panel: reading the others in place, with loads that straddle cache lines, made TD3 at
// 400-300 5% slower (tests/bench/learner_bench).
// Vector by vector in registers: a memmove call per 64-value column cost TD3 at 400-300 3%.
void copy_panel(Index rows, Index depth, const float* a, Index lda, float* panel) {
  const Index whole = rows / 16;
  const auto tail = static_cast<__mmask16>((1u << (rows % 16)) - 1);
  for (Index p = 0; p < depth; ++p) {
    const float* column = a + p * lda;
    float* out = panel + 64 * p;
    for (Index r = 0; r < whole; ++r) _mm512_store_ps(out + 16 * r, _mm512_loadu_ps(column + 16 * r));
    if (tail != 0) _mm512_store_ps(out + 16 * whole, _mm512_maskz_loadu_ps(tail, column + 16 * whole));
  }
}

// r[i] = row i of a 16 x 16 tile -> r[j] = column j: interleave 32-bit, then 64-bit
// elements within 128-bit lanes, then the lanes themselves in two rounds.
inline void transpose16(__m512 r[16]) {
  __m512 t[16];
  for (int i = 0; i < 16; i += 2) {
    t[i] = _mm512_unpacklo_ps(r[i], r[i + 1]);
    t[i + 1] = _mm512_unpackhi_ps(r[i], r[i + 1]);
  }
  const auto pd = [](__m512 x) { return _mm512_castps_pd(x); };
  for (int i = 0; i < 16; i += 4) {
    r[i] = _mm512_castpd_ps(_mm512_unpacklo_pd(pd(t[i]), pd(t[i + 2])));
    r[i + 1] = _mm512_castpd_ps(_mm512_unpackhi_pd(pd(t[i]), pd(t[i + 2])));
    r[i + 2] = _mm512_castpd_ps(_mm512_unpacklo_pd(pd(t[i + 1]), pd(t[i + 3])));
    r[i + 3] = _mm512_castpd_ps(_mm512_unpackhi_pd(pd(t[i + 1]), pd(t[i + 3])));
  }
  for (int h = 0; h < 16; h += 8) {
    for (int q = 0; q < 4; ++q) {
      t[h + q] = _mm512_shuffle_f32x4(r[h + q], r[h + q + 4], 0x88);
      t[h + q + 4] = _mm512_shuffle_f32x4(r[h + q], r[h + q + 4], 0xdd);
    }
  }
  for (int q = 0; q < 8; ++q) {
    r[q] = _mm512_shuffle_f32x4(t[q], t[q + 8], 0x88);
    r[q + 8] = _mm512_shuffle_f32x4(t[q], t[q + 8], 0xdd);
  }
}

// The panel of A^T that copy_panel would give for a plain operand: rows [0, rows) and
// `depth` columns of A^T, where `a` points at A(p, i) of the k x m matrix A (so A^T(i + r,
// p + q) = a[q + r * lda]), zeros past `rows` up to the next whole vector. 16 x 16 tiles
// go through registers, the depth's edge by masked loads. Transposing panel by panel keeps
// A^T in L1 for the kernel that reads it next; a whole transposed copy of W beforehand
// went out to L2/L3 and back (TD3 at 400-300 +5.5%, the 400x256x300 input gradient alone
// +4.7%: paired A/B medians, tests/bench/learner_bench and nn_bench).
void transpose_panel(Index rows, Index depth, const float* a, Index lda, float* panel) {
  __m512 r[16];
  for (Index d0 = 0; d0 < depth; d0 += 16) {
    const Index dn = std::min<Index>(16, depth - d0);
    const auto depth_mask = static_cast<__mmask16>((1u << dn) - 1);
    for (Index r0 = 0; r0 < rows; r0 += 16) {
      const Index rn = std::min<Index>(16, rows - r0);
      // r[q] = A(p + d0 .. + 15, i + r0 + q): column r0 + q of the panel's rows, down the depth.
      for (Index q = 0; q < 16; ++q) {
        r[q] = q < rn ? _mm512_maskz_loadu_ps(depth_mask, a + d0 + (r0 + q) * lda) : _mm512_setzero_ps();
      }
      transpose16(r);
      // Now r[j] = A^T(i + r0 .. + 15, p + d0 + j), zeros past rn.
      for (Index j = 0; j < dn; ++j) _mm512_store_ps(panel + 64 * (d0 + j) + r0, r[j]);
    }
  }
}

// op_a(A) = A: a 64-byte aligned A whose lda is a multiple of 16 is read in place, whole
// vectors even when m is ragged (its columns are padded: gemm.h); any other A goes through
// the panel. op_a(A) = A^T (a layer's input gradient W^T g): every panel is transposed
// from A.
void unpacked_gemm(bool trans_a, bool trans_b, Index m, Index n, Index k, const float* a,
                   Index lda, const float* b, Index ldb, float* c, Index ldc,
                   const GemmTerms<float>& t, float* panel) {
  const bool ragged = m % 16 != 0;
  const bool aligned = !trans_a && lda % 16 == 0 && reinterpret_cast<std::uintptr_t>(a) % 64 == 0;
  const auto& blocks = trans_b ? (ragged ? kUnpackedBlocks<true, true> : kUnpackedBlocks<true, false>)
                               : (ragged ? kUnpackedBlocks<false, true> : kUnpackedBlocks<false, false>);
  const auto& whole = trans_b ? kUnpackedBlocks<true, false> : kUnpackedBlocks<false, false>;
  const Index vectors = (m + 15) / 16;
  // Row blocks of as equal a height as 4 vectors allow: 25 vectors (400 rows) as 4 x 4 + 3 x 3
  // rather than 6 x 4 + 1, whose single vector does 6 FMAs per 7 loads.
  const Index row_blocks = (vectors + 3) / 4;
  for (Index v = 0, block = 0; v < vectors; ++block) {
    const Index r = vectors / row_blocks + (block < vectors % row_blocks ? 1 : 0);
    const bool has_tail = ragged && v + r == vectors;
    const auto tail = static_cast<__mmask16>(has_tail ? (1u << (m % 16)) - 1 : 0xFFFF);
    const auto& row = has_tail ? blocks : whole;
    const Index i = 16 * v;
    // Chunks of equal depth: a short last chunk would load and store C for little work.
    const Index chunks = (k + kUnpackedDepth - 1) / kUnpackedDepth;
    const Index chunk = (k + chunks - 1) / chunks;
    for (Index p = 0; p < k; p += chunk) {
      const Index depth = std::min(chunk, k - p);
      const BlockPass pass{p == 0, p + depth == k};
      const float* ap = a + i + p * lda;
      Index ldp = lda;
      if (trans_a) {
        transpose_panel(std::min<Index>(16 * r, m - i), depth, a + p + i * lda, lda, panel);
        ap = panel;
        ldp = 64;
      } else if (!aligned) {
        copy_panel(std::min<Index>(16 * r, m - i), depth, ap, lda, panel);
        ap = panel;
        ldp = 64;
      }
      const Index max_cols = kUnpackedColumns[size_t(r - 1)];
      for (Index j = 0; j < n; j += max_cols) {
        const Index cols = std::min<Index>(max_cols, n - j);
        // Row p, column j of op(B).
        const float* bj = trans_b ? b + j + p * ldb : b + p + j * ldb;
        GemmTerms<float> shifted = t;  // the terms' vectors and gate, at this block
        if (t.bias != nullptr) shifted.bias = t.bias + i;
        if (t.gate != nullptr) shifted.gate = t.gate + i + j * ldc;
        if (t.row_sums != nullptr) shifted.row_sums = t.row_sums + i;
        row[size_t(r - 1)][size_t(cols - 1)](depth, ap, ldp, bj, ldb, c + j * ldc + i, ldc, tail,
                                             shifted, pass);
      }
    }
    v += r;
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
void gemm(Op op_a, Op op_b, Index m, Index n, Index k, const Scalar* a, Index lda,
          const Scalar* b, Index ldb, Scalar* c, Index ldc, const GemmBlocking& blocking,
          GemmWorkspace<Scalar>& workspace, const GemmTerms<Scalar>& terms) {
  if (m == 0 || n == 0) return;
  const bool packs = k > 0 && m > 1 && n > 1 && !by_columns(op_b, n);
  if (packs && (!workspace.covers(blocking) || blocking.kc <= 0 || blocking.mc <= 0 || blocking.nc <= 0)) {
    throw std::logic_error("gemm: the packing workspace does not cover the blocking");
  }
#if defined(__AVX512F__)
  if constexpr (std::is_same_v<Scalar, float>) {
    // A weight gradient of a narrow input (n < 8, B transposed) has no GEMV alternative. A
    // product that needs no packing may come with an empty workspace: no panel, no kernel.
    const bool wide = (n >= kGemvColumnsBelow || op_b == Op::kTrans) && workspace.panel.size() == kGemmPanelSize;
    if (wide && unpacked_fits(m, k)) {
      return unpacked_gemm(op_a == Op::kTrans, op_b == Op::kTrans, m, n, k, a, lda, b, ldb, c,
                           ldc, terms, workspace.panel.data());
    }
  }
#endif
  apply_start(terms, m, n, c, ldc);
  accumulate(op_a, op_b, m, n, k, a, lda, b, ldb, c, ldc, blocking, workspace);
  apply_finish(terms, m, n, c, ldc);
}

template GemmBlocking gemm_blocking<float>(Index, Index, Index);
template GemmBlocking gemm_blocking<double>(Index, Index, Index);
template void gemm<float>(Op, Op, Index, Index, Index, const float*, Index, const float*,
                          Index, float*, Index, const GemmBlocking&, GemmWorkspace<float>&,
                          const GemmTerms<float>&);
template void gemm<double>(Op, Op, Index, Index, Index, const double*, Index, const double*,
                           Index, double*, Index, const GemmBlocking&, GemmWorkspace<double>&,
                           const GemmTerms<double>&);

}  // namespace polyak::nn
