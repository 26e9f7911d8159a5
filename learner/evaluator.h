// Evaluation of the deterministic policy (noise off) over M episodes, run by the learner
// on environments of its own. All M episodes advance together, one batched forward pass
// per step. Episode e always starts from seed eval_episode_seed(run_seed, e), so
// successive evaluations are compared on the same starting states (and `polyak eval` of a
// finished run, with the run's seed, starts from them too).
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "actor/env.h"
#include "actor/network_policy.h"
#include "common/rng.h"

namespace polyak::learner {

struct EvalResult {
  double mean = 0;
  double std = 0;  // population standard deviation over episodes
  int episodes = 0;
  std::vector<double> returns;
};

// The mean and population standard deviation (divided by the count, not count - 1) of
// episode returns; eval.csv's return_std and `polyak eval` report this one.
EvalResult summarise_returns(std::vector<double> returns);

class Evaluator {
 public:
  Evaluator(const std::string& env_id, int episodes, const std::vector<int>& hidden, uint64_t run_seed);

  // Evaluates the actor whose parameters are `actor_params` (flat, Mlp layout).
  EvalResult run(std::span<const float> actor_params);

 private:
  std::vector<std::unique_ptr<Env>> envs_;
  std::unique_ptr<NetworkPolicy> policy_;
  std::vector<uint64_t> seeds_;
  Eigen::MatrixXf obs_;  // obs_dim x M
  std::vector<float> action_;
};

// The reset seed of evaluation episode `episode` of a run seeded `run_seed`.
inline uint64_t eval_episode_seed(uint64_t run_seed, int episode) {
  return derive_seed(run_seed, SeedStream::kEvaluation, uint64_t(episode));
}

}  // namespace polyak::learner
