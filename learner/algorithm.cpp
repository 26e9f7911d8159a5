#include "learner/algorithm.h"

#include <stdexcept>
#include <string>

#include "common/policy_head.h"
#include "learner/d4pg.h"
#include "learner/dqn.h"
#include "learner/sac.h"
#include "learner/td3.h"

namespace polyak::learner {

NetworkLayers network_layers(const RunConfig& config, nn::ImageShape observation) {
  const auto& l = config.learner;
  return {observation, nn::parse_layers(l.actor_layers), nn::parse_layers(l.critic_observation_layers),
          nn::parse_layers(l.critic_action_layers), nn::parse_layers(l.critic_layers)};
}

// A new update rule is one more case here (and one more value of Algo, with its name, in
// common/config_enums.h).
std::unique_ptr<Algorithm> make_algorithm(const RunConfig& config, const EnvSpec& env) {
  const int obs_dim = env.observation.size(), action_dim = env.action.size();
  const nn::ImageShape shape = observation_shape(env.observation);
  switch (config.run.algo) {
    case Algo::kTd3:
    case Algo::kDdpg:
      return std::make_unique<Td3>(td3_options(config, obs_dim, action_dim, shape));
    case Algo::kD4pg:
      return std::make_unique<D4pg>(d4pg_options(config, obs_dim, action_dim, shape));
    case Algo::kSac:
      return std::make_unique<Sac>(sac_options(config, obs_dim, action_dim, shape));
    case Algo::kDqn:
      return std::make_unique<Dqn>(dqn_options(config, obs_dim, action_dim, shape));
  }
  throw std::invalid_argument("run.algo " + std::to_string(int(config.run.algo)) + " has no update rule");
}

void check_networks(const RunConfig& config, const EnvSpec& env) {
  RunConfig small = config;
  small.learner.batch_size = 1;
  (void)make_algorithm(small, env);
}

}  // namespace polyak::learner
