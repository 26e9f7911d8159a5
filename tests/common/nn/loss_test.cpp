#include "common/nn/loss.h"

#include <gtest/gtest.h>

#include <stdexcept>

namespace polyak::nn {
namespace {

using Eigen::MatrixXf;

TEST(MseLossTest, ReturnsTheMeanSquaredErrorAndItsGradient) {
  MatrixXf prediction(1, 4), target(1, 4), grad(1, 4);
  prediction << 1.0f, 2.0f, 3.0f, 4.0f;
  target << 0.0f, 2.0f, 5.0f, 3.0f;
  // Errors 1, 0, -2, 1: loss (1 + 0 + 4 + 1) / 4 = 1.5; gradient 2 e / 4 = e / 2.
  EXPECT_FLOAT_EQ(mse_loss(prediction, target, grad), 1.5f);
  MatrixXf expected(1, 4);
  expected << 0.5f, 0.0f, -1.0f, 0.5f;
  EXPECT_EQ(grad, expected);
}

TEST(MseLossTest, WritesIntoABlockOfAPreallocatedMatrix) {
  MatrixXf workspace = MatrixXf::Constant(1, 8, 9.0f);
  const MatrixXf prediction = MatrixXf::Constant(1, 2, 1.0f);
  const MatrixXf target = MatrixXf::Zero(1, 2);
  EXPECT_FLOAT_EQ(mse_loss(prediction, target, workspace.leftCols(2)), 1.0f);
  EXPECT_EQ(workspace(0, 0), 1.0f);  // 2 * 1 / 2
  EXPECT_EQ(workspace(0, 2), 9.0f);  // untouched beyond the block
}

TEST(MseLossTest, RefusesMismatchedShapes) {
  MatrixXf a(1, 3), b(1, 2), g(1, 3);
  EXPECT_THROW(mse_loss(a, b, g), std::invalid_argument);
}

}  // namespace
}  // namespace polyak::nn
