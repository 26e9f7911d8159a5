// Evaluation of the deterministic policy (noise off) over M episodes, run by the learner
// on environments of its own. All M episodes advance together, one batched forward pass
// per step. Episode e always starts from seed derive_seed(run_seed, kEvalStream, e), so
// successive evaluations are compared on the same starting states.
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "actor/env.h"
#include "actor/network_policy.h"

namespace polyak::learner {

struct EvalResult {
  double mean = 0;
  double std = 0;  // population standard deviation over episodes
  int episodes = 0;
  std::vector<double> returns;
};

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

inline constexpr uint64_t kEvalStream = 3;

}  // namespace polyak::learner
