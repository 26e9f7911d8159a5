#include "learner/evaluator.h"

#include <algorithm>
#include <cmath>

#include "actor/envs/registry.h"

namespace polyak::learner {

Evaluator::Evaluator(const std::string& env_id, int episodes, const std::vector<int>& hidden, uint64_t run_seed) {
  for (int e = 0; e < episodes; ++e) {
    envs_.push_back(make_env(env_id));
    seeds_.push_back(eval_episode_seed(run_seed, e));
  }
  const int od = envs_[0]->observation_space().size();
  policy_ = std::make_unique<NetworkPolicy>(od, hidden, envs_[0]->action_space(), episodes);
  obs_.resize(od, episodes);
  action_.resize(size_t(envs_[0]->action_space().size()));
}

EvalResult Evaluator::run(std::span<const float> actor_params) {
  std::ranges::copy(actor_params, policy_->network().params().begin());
  const int m = int(envs_.size());
  const int od = int(obs_.rows());
  const size_t ad = action_.size();
  std::vector<double> returns(m, 0.0);
  std::vector<bool> done(m, false);
  for (int e = 0; e < m; ++e) envs_[e]->reset(seeds_[e], {obs_.col(e).data(), size_t(od)});
  int active = m;
  while (active > 0) {
    // Finished episodes keep their last observation; their actions are ignored.
    auto a = policy_->forward(obs_);
    for (int e = 0; e < m; ++e) {
      if (done[e]) continue;
      scale_action(policy_->action_space(), {a.col(e).data(), ad}, action_);
      const auto r = envs_[e]->step(action_, {obs_.col(e).data(), size_t(od)});
      returns[e] += r.reward;
      if (r.terminated || r.truncated) {
        done[e] = true;
        --active;
      }
    }
  }
  return summarise_returns(std::move(returns));
}

EvalResult summarise_returns(std::vector<double> returns) {
  EvalResult result;
  const int m = int(returns.size());
  result.episodes = m;
  for (double r : returns) result.mean += r / m;
  for (double r : returns) result.std += (r - result.mean) * (r - result.mean) / m;
  result.std = std::sqrt(result.std);
  result.returns = std::move(returns);
  return result;
}

}  // namespace polyak::learner
