#include "learner/critic_step.h"

namespace polyak::learner {

void step_critics(std::vector<std::unique_ptr<nn::CriticModel>>& critics, std::vector<std::unique_ptr<nn::Adam>>& adams,
                  const Eigen::MatrixXf& obs, const Eigen::MatrixXf& actions, const Eigen::RowVectorXf& y,
                  const Eigen::RowVectorXf& weights, Eigen::MatrixXf& dq, Eigen::RowVectorXf& td_abs, UpdateStats& stats,
                  Eigen::MatrixXf* obs_grad) {
  const float b = float(weights.size());  // the batch's B
  for (size_t i = 0; i < critics.size(); ++i) {
    auto q = critics[i]->forward(obs, actions, nn::Mode::kTrain);
    dq = q - y;
    if (i == 0) {
      td_abs = dq.cwiseAbs();
    } else {
      td_abs = td_abs.cwiseMax(dq.cwiseAbs());
    }
    stats.critic_loss += double(weights.cwiseProduct(dq.cwiseAbs2()).sum()) / b;
    if (i == 0) stats.q_mean = double(q.mean());
    dq = (2.0f / b) * weights.cwiseProduct(dq);
    if (obs_grad == nullptr) {
      critics[i]->backward(dq);
    } else if (i == 0) {
      *obs_grad = critics[i]->backward_observation(dq);
    } else {
      *obs_grad += critics[i]->backward_observation(dq);
    }
    adams[i]->step(critics[i]->params(), critics[i]->grads());
  }
  stats.critic_loss /= double(critics.size());
}

}  // namespace polyak::learner
