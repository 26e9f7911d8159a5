// Losses with their gradients, for the explicit backward passes of Mlp.
#pragma once

#include <Eigen/Core>

namespace polyak::nn {

// Mean squared error over all elements, as torch.nn.functional.mse_loss with
// reduction="mean": returns mean((prediction - target)^2) and writes its gradient
// 2 (prediction - target) / size into grad. All three have the same shape
// (std::invalid_argument otherwise); grad may be a block of a larger preallocated matrix.
// Allocates nothing.
float mse_loss(Eigen::Ref<const Eigen::MatrixXf> prediction,
               Eigen::Ref<const Eigen::MatrixXf> target, Eigen::Ref<Eigen::MatrixXf> grad);

}  // namespace polyak::nn
