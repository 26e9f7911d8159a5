// GCC 12 flags its own AVX-512 intrinsics inlined by Eigen: see common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include "common/nn/gemm.h"

#include <gtest/gtest.h>

#include <Eigen/Core>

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

// Runs C += op_a(A) op_b(B) through gemm_accumulate on operands stored with padded leading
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
  gemm_accumulate<Scalar>(op_a, op_b, s.m, s.n, s.k, a_store.data(), a_store.rows(),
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
                  // every row block (1-4 vectors) and column remainder (1-6)
                  Shape{64, 100, 64}, Shape{16, 8, 8}, Shape{48, 13, 9}, Shape{112, 9, 10},
                  Shape{32, 14, 12}, Shape{256, 256, 256}, Shape{320, 11, 300},
                  // and just below its depth: packed
                  Shape{48, 13, 7}, Shape{112, 9, 3}}) {
    expect_matches_eigen<float>(op_a, op_b, s, gemm_blocking<float>(s.m, s.n, s.k));
    expect_matches_eigen<double>(op_a, op_b, s, gemm_blocking<double>(s.m, s.n, s.k));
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

INSTANTIATE_TEST_SUITE_P(AllTranspositions, GemmTest,
                         ::testing::Combine(::testing::Values(Op::kNoTrans, Op::kTrans),
                                            ::testing::Values(Op::kNoTrans, Op::kTrans)));

TEST(GemmTest, RefusesAWorkspaceSmallerThanTheBlocking) {
  const GemmBlocking blocking = gemm_blocking<float>(64, 64, 64);
  GemmWorkspace<float> small(blocking.lhs_pack_size() - 1, blocking.rhs_pack_size());
  MatrixXf a = MatrixXf::Ones(64, 64), b = a, c = a;
  EXPECT_THROW(gemm_accumulate<float>(Op::kNoTrans, Op::kNoTrans, 64, 64, 64, a.data(), 64,
                                      b.data(), 64, c.data(), 64, blocking, small),
               std::logic_error);
}

TEST(GemmTest, EmptyProductLeavesTheResultAlone) {
  MatrixXd c = MatrixXd::Constant(2, 2, 7.0);
  GemmWorkspace<double> none;
  gemm_accumulate<double>(Op::kNoTrans, Op::kNoTrans, 2, 2, 0, nullptr, 2, nullptr, 1, c.data(),
                          2, GemmBlocking{}, none);
  EXPECT_EQ(c, MatrixXd::Constant(2, 2, 7.0));
}

}  // namespace
}  // namespace polyak::nn
