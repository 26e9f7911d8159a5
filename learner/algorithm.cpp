#include "learner/algorithm.h"

#include <stdexcept>

#include "learner/td3.h"

namespace polyak::learner {

// A new update rule is one more line here (and its name among run.algo's allowed values in
// common/config.cpp).
std::unique_ptr<Algorithm> make_algorithm(const RunConfig& config, const EnvSpec& env) {
  const int obs_dim = env.observation.size(), action_dim = env.action.size();
  if (config.run.algo == "td3" || config.run.algo == "ddpg") {
    return std::make_unique<Td3>(td3_options(config, obs_dim, action_dim));
  }
  throw std::invalid_argument("run.algo '" + config.run.algo + "' has no update rule; known: td3, ddpg");
}

}  // namespace polyak::learner
