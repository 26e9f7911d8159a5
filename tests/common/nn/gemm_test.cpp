// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/gemm.h"

#include <gtest/gtest.h>

#include <Eigen/Core>

#include <cmath>
#include <limits>
#include <stdexcept>
#include <tuple>
#include <type_traits>

namespace polyak::nn {
namespace {

using Eigen::Index;
using Eigen::MatrixXd;
using Eigen::MatrixXf;

struct Shape {
  Index m, n, k;
};

// Runs C += op_a(A) op_b(B) through gemm on operands stored with padded leading
// dimensions (3 extra rows) and compares the result with Eigen's own product.
template <typename Scalar>
void expect_matches_eigen(Op op_a, Op op_b, Shape s, const GemmBlocking& blocking) {
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  const Index pad = 3;
  const Index a_rows = op_a == Op::kNoTrans ? s.m : s.k;
  const Index a_cols = op_a == Op::kNoTrans ? s.k : s.m;
  const Index b_rows = op_b == Op::kNoTrans ? s.k : s.n;
  const Index b_cols = op_b == Op::kNoTrans ? s.n : s.k;
  const Matrix a_store = Matrix::Random(a_rows + pad, a_cols);
  const Matrix b_store = Matrix::Random(b_rows + pad, b_cols);
  Matrix c_store = Matrix::Random(s.m + pad, s.n);
  const auto a = a_store.topRows(a_rows);
  const auto b = b_store.topRows(b_rows);
  const Matrix op_a_value = op_a == Op::kNoTrans ? Matrix(a) : Matrix(a.transpose());
  const Matrix op_b_value = op_b == Op::kNoTrans ? Matrix(b) : Matrix(b.transpose());
  const Matrix expected = c_store.topRows(s.m) + op_a_value * op_b_value;
  const Matrix padding_before = c_store.bottomRows(pad);

  GemmWorkspace<Scalar> workspace(blocking.lhs_pack_size(), blocking.rhs_pack_size());
  gemm<Scalar>(op_a, op_b, s.m, s.n, s.k, a_store.data(), a_store.rows(),
                          b_store.data(), b_store.rows(), c_store.data(), c_store.rows(),
                          blocking, workspace);
  const Scalar tolerance = std::is_same_v<Scalar, float> ? Scalar(1e-4) : Scalar(1e-12);
  EXPECT_TRUE(c_store.topRows(s.m).isApprox(expected, tolerance))
      << "m=" << s.m << " n=" << s.n << " k=" << s.k;
  // The padding rows of C are not written.
  EXPECT_EQ(Matrix(c_store.bottomRows(pad)), padding_before);
}

class GemmTest : public ::testing::TestWithParam<std::tuple<Op, Op>> {};

TEST_P(GemmTest, AccumulatesTheSameProductAsEigen) {
  const auto [op_a, op_b] = GetParam();
  // Odd sizes that are not multiples of the kernel's register blocks, vectors (GEMV path),
  // a depth of 1, and layer-like shapes.
  for (Shape s : {Shape{7, 5, 3}, Shape{1, 9, 4}, Shape{9, 1, 4}, Shape{1, 1, 6},
                  Shape{33, 17, 1}, Shape{300, 64, 400}, Shape{400, 300, 64},
                  // rows a multiple of 16 and depth >= 8 (the unpacked AVX-512 kernel):
                  // row blocks of 1-4 vectors with column remainders
                  Shape{64, 100, 64}, Shape{16, 8, 8}, Shape{48, 13, 9}, Shape{112, 9, 10},
                  Shape{32, 14, 12}, Shape{256, 256, 256}, Shape{320, 11, 300},
                  // ragged rows (a masked last vector over a zero-padded panel) and depths
                  // over one chunk of 128 (C stored and reloaded between chunks)
                  Shape{17, 8, 8}, Shape{44, 13, 130}, Shape{300, 20, 257}, Shape{31, 6, 9},
                  // and just below its depth: packed
                  Shape{48, 13, 7}, Shape{112, 9, 3}}) {
    expect_matches_eigen<float>(op_a, op_b, s, gemm_blocking<float>(s.m, s.n, s.k));
    expect_matches_eigen<double>(op_a, op_b, s, gemm_blocking<double>(s.m, s.n, s.k));
  }
}

TEST_P(GemmTest, EveryRowBlockAndColumnRemainderOfTheUnpackedKernel) {
  // Blocks of 1-4 vectors (16-64 rows, ragged 300 = 4+4+4+4+3) take 12, 12, 8 and 6
  // columns at a time: every remainder of each.
  const auto [op_a, op_b] = GetParam();
  for (Index m : {Index{16}, Index{32}, Index{48}, Index{64}, Index{300}}) {
    for (Index n = 8; n <= 8 + 12; ++n) {
      expect_matches_eigen<float>(op_a, op_b, Shape{m, n, 9}, gemm_blocking<float>(m, n, 9));
    }
  }
}

TEST_P(GemmTest, AnyBlockingGivesTheSameProduct) {
  const auto [op_a, op_b] = GetParam();
  // Blocks far smaller than the product: many kc, mc and nc steps, ragged last blocks.
  const GemmBlocking tiny{5, 48, 8};
  expect_matches_eigen<float>(op_a, op_b, Shape{101, 37, 23}, tiny);
  expect_matches_eigen<double>(op_a, op_b, Shape{101, 37, 23}, tiny);
  // A blocking computed for a larger shape serves a smaller one (the network's case).
  expect_matches_eigen<float>(op_a, op_b, Shape{300, 5, 400}, gemm_blocking<float>(300, 256, 400));
}

// The terms against their definition: C = start + op_a(A) op_b(B), then the finish, then
// row_sums += the rows' sums; on every path (unpacked, ragged, GEMV, packed, empty depth).
template <typename Scalar>
void expect_terms_match(Op op_a, Op op_b, Shape s, Start start, Finish finish, bool sums) {
  using Matrix = Eigen::Matrix<Scalar, Eigen::Dynamic, Eigen::Dynamic>;
  using Vector = Eigen::Matrix<Scalar, Eigen::Dynamic, 1>;
  const Matrix a = op_a == Op::kNoTrans ? Matrix::Random(s.m, s.k) : Matrix::Random(s.k, s.m);
  const Matrix b = op_b == Op::kNoTrans ? Matrix::Random(s.k, s.n) : Matrix::Random(s.n, s.k);
  const Vector bias = Vector::Random(s.m);
  // A gate with zeros, negatives and positives, as a ReLU layer's output has.
  Matrix gate = Matrix::Random(s.m, s.n);
  gate = (gate.array() < Scalar(-0.3)).select(Scalar(0), gate);
  Matrix c = Matrix::Random(s.m, s.n);
  Vector row_sums = Vector::Random(s.m);

  Matrix expected = start == Start::kAccumulate ? c : Matrix::Zero(s.m, s.n);
  if (start == Start::kBias) expected.colwise() += bias;
  if (s.k > 0) {
    expected += (op_a == Op::kNoTrans ? Matrix(a) : Matrix(a.transpose())) *
                (op_b == Op::kNoTrans ? Matrix(b) : Matrix(b.transpose()));
  }
  if (finish == Finish::kRelu) expected = expected.cwiseMax(Scalar(0));
  if (finish == Finish::kReluGate) expected = (gate.array() > 0).select(expected, Scalar(0));
  const Vector expected_sums = row_sums + expected.rowwise().sum();

  const GemmBlocking blocking = gemm_blocking<Scalar>(s.m, s.n, s.k);
  GemmWorkspace<Scalar> workspace(blocking.lhs_pack_size(), blocking.rhs_pack_size());
  const GemmTerms<Scalar> terms{.start = start, .bias = bias.data(), .finish = finish,
                                .gate = gate.data(), .row_sums = sums ? row_sums.data() : nullptr};
  gemm<Scalar>(op_a, op_b, s.m, s.n, s.k, a.data(), a.rows(), b.data(), b.rows(), c.data(), s.m,
               blocking, workspace, terms);
  const Scalar tolerance = std::is_same_v<Scalar, float> ? Scalar(1e-4) : Scalar(1e-12);
  const auto where = ::testing::Message() << "m=" << s.m << " n=" << s.n << " k=" << s.k
                                          << " start=" << int(start) << " finish=" << int(finish);
  EXPECT_TRUE(c.isApprox(expected, tolerance) || (c - expected).norm() < tolerance) << where;
  if (sums) {
    EXPECT_TRUE(row_sums.isApprox(expected_sums, tolerance)) << where;
  }
}

TEST_P(GemmTest, StartsAndFinishesAsTheTermsSay) {
  const auto [op_a, op_b] = GetParam();
  for (Shape s : {Shape{64, 100, 64}, Shape{300, 20, 140}, Shape{17, 9, 8}, Shape{48, 13, 3},
                  Shape{7, 5, 3}, Shape{9, 1, 4}, Shape{1, 9, 4}, Shape{33, 17, 0}}) {
    for (Start start : {Start::kAccumulate, Start::kZero, Start::kBias}) {
      for (Finish finish : {Finish::kNone, Finish::kRelu, Finish::kReluGate}) {
        for (bool sums : {false, true}) {
          expect_terms_match<float>(op_a, op_b, s, start, finish, sums);
          expect_terms_match<double>(op_a, op_b, s, start, finish, sums);
        }
      }
    }
  }
}

TEST(GemmTest, ReluLetsNaNThroughOnEveryPath) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (Index m : {Index{64}, Index{300}, Index{5}}) {  // unpacked, ragged unpacked, packed
    const Index n = 8, k = 8;
    MatrixXf a = MatrixXf::Ones(m, k), b = MatrixXf::Ones(k, n), c = MatrixXf::Zero(m, n);
    a(m - 1, 0) = nan;
    const GemmBlocking blocking = gemm_blocking<float>(m, n, k);
    GemmWorkspace<float> workspace(blocking.lhs_pack_size(), blocking.rhs_pack_size());
    gemm<float>(Op::kNoTrans, Op::kNoTrans, m, n, k, a.data(), m, b.data(), k, c.data(), m,
                blocking, workspace, {.start = Start::kZero, .finish = Finish::kRelu});
    EXPECT_TRUE(std::isnan(c(m - 1, 0))) << "m=" << m;
    EXPECT_EQ(c(0, 0), 8.0f) << "m=" << m;
  }
}

TEST(GemmTest, ReadsAPaddedRaggedAInPlaceAndIgnoresItsPadding) {
  // A aligned with lda a multiple of 16: read in place as whole vectors, rows m..lda-1 too.
  // NaN there must reach neither C nor the row sums (a Mlp's ping-pong deltas hold another
  // layer's values in those rows).
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (const Shape s : {Shape{300, 20, 140}, Shape{17, 9, 8}, Shape{300, 256, 400}}) {
    for (const Op op_b : {Op::kNoTrans, Op::kTrans}) {
      const Index lda = (s.m + 15) / 16 * 16;
      AlignedBuffer<float> a_store(static_cast<std::size_t>(lda * s.k));
      Eigen::Map<MatrixXf> a_padded(a_store.data(), lda, s.k);
      a_padded.setConstant(nan);
      const MatrixXf a = MatrixXf::Random(s.m, s.k);
      a_padded.topRows(s.m) = a;
      const MatrixXf b = op_b == Op::kNoTrans ? MatrixXf::Random(s.k, s.n) : MatrixXf::Random(s.n, s.k);
      const Eigen::VectorXf bias = Eigen::VectorXf::Random(s.m);
      MatrixXf c = MatrixXf::Zero(s.m, s.n);
      Eigen::VectorXf sums = Eigen::VectorXf::Zero(s.m);
      const GemmBlocking blocking = gemm_blocking<float>(s.m, s.n, s.k);
      GemmWorkspace<float> workspace(blocking.lhs_pack_size(), blocking.rhs_pack_size());
      gemm<float>(Op::kNoTrans, op_b, s.m, s.n, s.k, a_store.data(), lda, b.data(), b.rows(),
                  c.data(), s.m, blocking, workspace,
                  {.start = Start::kBias, .bias = bias.data(), .finish = Finish::kRelu,
                   .row_sums = sums.data()});
      MatrixXf expected = a * (op_b == Op::kNoTrans ? b : MatrixXf(b.transpose()));
      expected.colwise() += bias;
      expected = expected.cwiseMax(0.0f);
      const auto where = ::testing::Message() << "m=" << s.m << " n=" << s.n << " k=" << s.k;
      EXPECT_TRUE(c.allFinite()) << where;
      EXPECT_TRUE(c.isApprox(expected, 1e-4f)) << where;
      EXPECT_TRUE(sums.isApprox(Eigen::VectorXf(expected.rowwise().sum()), 1e-4f)) << where;
    }
  }
}

INSTANTIATE_TEST_SUITE_P(AllTranspositions, GemmTest,
                         ::testing::Combine(::testing::Values(Op::kNoTrans, Op::kTrans),
                                            ::testing::Values(Op::kNoTrans, Op::kTrans)));

TEST(GemmTest, RefusesAWorkspaceSmallerThanTheBlocking) {
  const GemmBlocking blocking = gemm_blocking<float>(64, 64, 64);
  GemmWorkspace<float> small(blocking.lhs_pack_size() - 1, blocking.rhs_pack_size());
  MatrixXf a = MatrixXf::Ones(64, 64), b = a, c = a;
  EXPECT_THROW(gemm<float>(Op::kNoTrans, Op::kNoTrans, 64, 64, 64, a.data(), 64,
                                      b.data(), 64, c.data(), 64, blocking, small),
               std::logic_error);
}

TEST(GemmTest, AVectorProductNeedsNoWorkspace) {
  // n = 1 goes to GEMV: an empty workspace will do, also for ragged rows and B transposed.
  const MatrixXf a = MatrixXf::Random(300, 4), b = MatrixXf::Random(1, 4);
  MatrixXf c = MatrixXf::Zero(300, 1);
  GemmWorkspace<float> none;
  gemm<float>(Op::kNoTrans, Op::kTrans, 300, 1, 4, a.data(), 300, b.data(), 1, c.data(), 300,
              GemmBlocking{}, none);
  EXPECT_TRUE(c.isApprox(a * b.transpose(), 1e-5f));
}

TEST(GemmTest, EmptyProductLeavesTheResultAlone) {
  MatrixXd c = MatrixXd::Constant(2, 2, 7.0);
  GemmWorkspace<double> none;
  gemm<double>(Op::kNoTrans, Op::kNoTrans, 2, 2, 0, nullptr, 2, nullptr, 1, c.data(),
                          2, GemmBlocking{}, none);
  EXPECT_EQ(c, MatrixXd::Constant(2, 2, 7.0));
}

}  // namespace
}  // namespace polyak::nn
