// How an actor explores: from the policy network's output for one observation to the
// action it takes, in normalised units [-1, 1]. The kind comes with the algorithm, through
// its policy head (common/policy_head.h), in make_exploration alone:
//
//   kTanh          the output plus exploration noise (actor/noise.h: actor.noise, and the
//                  actor's own scale actor.noise_sigma_per_actor), clipped (TD3, DDPG);
//   kTanhGaussian  a sample of the policy itself, tanh(mean + std eps) (SAC); actor.noise
//                  plays no part.
//   kBranchingQ    epsilon-greedy over the bins, epsilon per actor (RunConfig::epsilon:
//                  Ape-X's epsilon^(1 + alpha i / (N - 1))) (DQN).
//
// A new head is one more Exploration and one more case in make_exploration.
#pragma once

#include <memory>
#include <span>

#include "common/config.h"
#include "common/rng.h"

namespace polyak {

// One environment's exploration. Not thread-safe.
class Exploration {
 public:
  virtual ~Exploration() = default;
  // Called at the start of every episode.
  virtual void reset() = 0;
  // Writes the action (action.size() values in [-1, 1]) for one observation, given the
  // policy network's output for it (policy_output_size(head) values). Allocation-free.
  virtual void act(std::span<const float> policy_output, std::span<float> action) = 0;
};

// The exploration of actor `actor_id` under `config` (run.algo's policy head; the noise
// keys for a kTanh head), for actions of `action_dim` values, drawing from `rng`. Throws
// std::invalid_argument naming a parameter out of range.
std::unique_ptr<Exploration> make_exploration(const RunConfig& config, int actor_id, int action_dim, Rng rng);

}  // namespace polyak
