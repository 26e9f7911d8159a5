// DQN on a discretised action space (Mnih et al. 2015, "Human-level control through deep
// reinforcement learning"), with double-DQN targets (van Hasselt, Guez, Silver 2016) and
// a branching head (Tavakoli, Pardo, Kormushev 2018, "Action Branching Architectures for
// Deep Reinforcement Learning"): the baseline the source document sets against DDPG on
// BipedalWalker.
//
// The action space. Each of the |A| action dimensions is split into k bins
// (learner.dqn_bins), bin j standing for the action -1 + 2j / (k - 1) in normalised units,
// endpoints included. The Q network has one output per dimension and bin, k |A| in all
// (common/policy_head.h, PolicyHead::kBranchingQ): Q_d(s, j) is the value of setting
// dimension d to bin j. Branching, not the joint index: the joint action space has k^|A|
// actions (11 bins on the walker's 4 joints: 14,641 outputs), the branching head k |A|
// (44), and it is what BDQ showed to work on such tasks; for one dimension (Pendulum) the
// two are the same network.
//
// The target (BDQ's, eq. 6, with double DQN): every dimension d picks its bin by the
// online network, a*_d = argmax_j Q_d(s', j), the target network values it, and the
// dimensions share one target
//     y = r + discount * (1 / |A|) sum_d Q'_d(s', a*_d)
// (discount = gamma^n, 0 past a terminal state). The loss is the importance-weighted mean
// over transitions and dimensions of (Q_d(s, a_d) - y)^2, with a_d the bin of the stored
// action.
//
// The replay keeps continuous actions, not indices: what an actor stores is the action it
// took in [-1, 1], as for every algorithm, so a replay is not tied to the algorithm that
// filled it. The learner maps each value to its nearest bin (the uniform random actions of
// actor.random_steps included), which for an action the actors took from the bins is the
// bin itself.
//
// Targets follow either by Polyak averaging (learner.tau) or by a hard copy every
// learner.dqn_target_period updates (Mnih et al. 2015: every 10,000 updates).
// Initialisation: PyTorch's Linear default (as SB3's and CleanRL's DQN). update()
// allocates nothing: every intermediate lives in buffers sized at construction.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <vector>

#include "common/nn/adam.h"
#include "common/nn/model.h"
#include "common/rng.h"
#include "learner/algorithm.h"
#include "replay/transition.h"

namespace polyak::learner {

struct DqnOptions {
  int obs_dim = 0;
  int action_dim = 0;
  int bins = 11;             // k, values per action dimension (>= 2)
  std::vector<int> hidden = {256, 256};
  NetworkLayers layers;  // image observations, a Q network of layers (learner/algorithm.h; no critic)
  int batch_size = 256;
  double lr = 1e-3;          // Adam learning rate of the Q network (learner.critic_lr)
  double tau = 0.005;        // Polyak averaging rate of the target, when target_period is 0
  int target_period = 0;     // > 0: copy the target every target_period updates instead
  // nullopt: PyTorch's default initialisation of every layer; a value b: Lillicrap et al.'s,
  // the final layer U(-b, b) (learner.init, learner.init_final_scale).
  std::optional<double> final_layer_bound;
  uint64_t seed = 0;
  // The discount gamma^n is not an option: each transition carries its own (replay).
};

// The options of a run (learner.dqn_bins, learner.dqn_target_period, learner.tau,
// learner.critic_lr, learner.hidden, learner.batch_size) for an environment of these
// dimensions.
DqnOptions dqn_options(const RunConfig& config, int obs_dim, int action_dim, nn::ImageShape observation = {});

class Dqn final : public Algorithm {
 public:
  // Throws std::invalid_argument on dimensions < 1, bins < 2 or a negative target period.
  explicit Dqn(const DqnOptions& options);
  Dqn(const Dqn&) = delete;
  Dqn& operator=(const Dqn&) = delete;

  // One gradient step of the Q network on the batch, then the target (averaged, or copied
  // when the period is reached).
  UpdateStats update(const replay::Batch& batch) override;
  // Per transition of the last update's batch: mean over dimensions of |Q_d(s, a_d) - y|
  // before the step.
  const Eigen::RowVectorXf& td_errors() const override { return td_abs_; }
  uint64_t updates() const override { return updates_; }
  // The online Q network (k |A| outputs): what the actors act greedily (or not) on.
  const nn::Model& policy() const override { return *q_; }
  // Networks ("q", "q_target"), optimiser ("adam_q"), the random stream and the update count.
  void save(StateWriter& out) const override;
  void restore(const StateReader& in) override;

  // The bin of normalised action value `a` (clamped into [-1, 1]) of k bins.
  static int bin_of(float a, int bins);
  // The shared target y of every transition of the batch, into `target` (1 x B). Public
  // for tests.
  void compute_target(const replay::Batch& batch, Eigen::Ref<Eigen::RowVectorXf> target);

  const DqnOptions& options() const { return options_; }
  nn::Model& q() { return *q_; }
  nn::Model& q_target() { return *q_target_; }
  const nn::Adam& optimizer() const { return adam_; }

 private:
  DqnOptions options_;
  Rng rng_;  // draws the initial weights; saved so that a resumed run keeps the stream
  std::unique_ptr<nn::Model> q_, q_target_;
  nn::Adam adam_;
  uint64_t updates_ = 0;
  // Workspace (batch-sized).
  Eigen::MatrixXi greedy_;     // |A| x B: argmax_j Q_d(s', j) of the online network
  Eigen::RowVectorXf target_;  // 1 x B
  Eigen::MatrixXf dq_;         // k|A| x B: dL/dQ, zero but at the taken bins
  Eigen::RowVectorXf td_abs_;  // 1 x B
};

}  // namespace polyak::learner
