// One optimiser step of each critic of a twin-critic rule (TD3, DDPG, SAC) on the mean
// importance-weighted squared Bellman error against its targets. Written once here because
// every such rule steps its critics the same way; only the target y differs.
#pragma once

#include <Eigen/Core>
#include <memory>
#include <vector>

#include "common/nn/adam.h"
#include "common/nn/critic_model.h"
#include "learner/algorithm.h"

namespace polyak::learner {

// For each critic i: q = Q_i(obs, actions) in training mode, loss mean w (q - y)^2 with w = `weights`, its
// gradient 2 w (q - y) / B backpropagated and one Adam step (each critic its own Adam: Adam
// is elementwise, so this equals one optimiser over all, as in the TD3 reference code).
// Writes `td_abs` = max_i |Q_i - y| before the step (the larger of the twins' TD errors, as
// Fujimoto et al. 2020, LAP: prioritized replay's new priorities), adds the loss averaged over
// the critics to stats.critic_loss and sets stats.q_mean = mean Q_1. `dq` (1 x B) is
// workspace. With `obs_grad` (obs_dim x B) writes into it the loss's dL/d(obs) summed over
// the critics (Algorithm::observation_grad). Allocates nothing.
void step_critics(std::vector<std::unique_ptr<nn::CriticModel>>& critics, std::vector<std::unique_ptr<nn::Adam>>& adams,
                  const Eigen::MatrixXf& obs, const Eigen::MatrixXf& actions, const Eigen::RowVectorXf& y,
                  const Eigen::RowVectorXf& weights, Eigen::MatrixXf& dq, Eigen::RowVectorXf& td_abs, UpdateStats& stats,
                  Eigen::MatrixXf* obs_grad = nullptr);

}  // namespace polyak::learner
