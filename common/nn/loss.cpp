#include "common/nn/loss.h"

#include <stdexcept>

namespace polyak::nn {

float mse_loss(Eigen::Ref<const Eigen::MatrixXf> prediction,
               Eigen::Ref<const Eigen::MatrixXf> target, Eigen::Ref<Eigen::MatrixXf> grad) {
  if (prediction.rows() != target.rows() || prediction.cols() != target.cols() ||
      grad.rows() != prediction.rows() || grad.cols() != prediction.cols()) {
    throw std::invalid_argument("mse_loss: prediction, target and grad shapes differ");
  }
  const auto size = static_cast<float>(prediction.size());
  if (prediction.size() == 0) return 0.0f;
  grad = prediction - target;
  const float loss = grad.squaredNorm() / size;
  grad *= 2.0f / size;
  return loss;
}

}  // namespace polyak::nn
