#include "replay/value_bounds.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace polyak::replay {
namespace {

void check_bound(const char* key, double value) {
  if (!std::isfinite(value) || value < 0) {
    throw std::invalid_argument(std::string(key) + " = " + std::to_string(value) +
                                " is not allowed; allowed: 0 (derived from the environment) or a finite bound > 0");
  }
}

// 1 + gamma + ... + gamma^(n-1): the most an n-step return weighs one step's largest reward.
double n_step_weight(int n_step, double gamma) {
  double sum = 0, power = 1;
  for (int k = 0; k < n_step; ++k, power *= gamma) sum += power;
  return sum;
}

}  // namespace

ValueBounds derive_value_bounds(const EnvSpec& env, double max_abs_reward, double max_abs_obs, int n_step,
                                double gamma) {
  check_bound("replay.max_abs_reward", max_abs_reward);
  check_bound("replay.max_abs_obs", max_abs_obs);
  if (n_step < 1) throw std::invalid_argument("replay.n_step = " + std::to_string(n_step) + "; allowed: 1 or more");
  if (!(gamma >= 0 && gamma <= 1)) {
    throw std::invalid_argument("learner.gamma = " + std::to_string(gamma) + "; allowed: 0 to 1");
  }
  ValueBounds b;
  b.max_abs_reward = max_abs_reward > 0
                         ? float(max_abs_reward)
                         : float(kBoundMargin * max_abs_step_reward(env) * n_step_weight(n_step, gamma));
  const auto& space = env.observation;
  b.max_abs_obs.resize(space.low.size());
  for (size_t j = 0; j < space.low.size(); ++j) {
    const double widest = std::max(std::abs(double(space.low[j])), std::abs(double(space.high[j])));
    b.max_abs_obs[j] = max_abs_obs > 0 ? float(max_abs_obs)
                       : std::isfinite(widest) ? float(kBoundMargin * widest)
                                               : float(kUnboundedObsBound);
  }
  return b;
}

}  // namespace polyak::replay
