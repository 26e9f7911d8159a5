#include "learner/algorithm.h"

#include <optional>
#include <stdexcept>
#include <string>

#include "common/policy_head.h"
#include "learner/d4pg.h"
#include "learner/dqn.h"
#include "learner/shared_encoder.h"
#include "learner/sac.h"
#include "learner/td3.h"

namespace polyak::learner {

const Eigen::MatrixXf& Algorithm::observation_grad() const {
  throw std::logic_error("this algorithm keeps no observation gradient (made without observation_grad)");
}

NetworkLayers network_layers(const RunConfig& config, nn::ImageShape observation) {
  const auto& l = config.learner;
  return {observation, nn::parse_layers(l.actor_layers), nn::parse_layers(l.critic_observation_layers),
          nn::parse_layers(l.critic_action_layers), nn::parse_layers(l.critic_layers), !l.encoder_layers.empty()};
}

namespace {

// The update rule of run.algo for observations of `shape` (the environment's, or a shared
// encoder's output).
std::unique_ptr<Algorithm> make_rule(const RunConfig& config, nn::ImageShape shape, int action_dim) {
  const int obs_dim = shape.size();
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

}  // namespace

// A new update rule is one more case in make_rule (and one more value of Algo, with its
// name, in common/config_enums.h).
std::unique_ptr<Algorithm> make_algorithm(const RunConfig& config, const EnvSpec& env) {
  const int action_dim = env.action.size();
  const nn::ImageShape shape = observation_shape(env.observation);
  if (config.learner.encoder_layers.empty()) return make_rule(config, shape, action_dim);
  const auto layers = nn::parse_layers(config.learner.encoder_layers);
  std::unique_ptr<nn::Model> encoder;
  try {
    encoder = nn::make_chain(shape, layers, config.learner.batch_size);
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("learner.encoder_layers: ") + e.what());
  }
  Rng rng(derive_seed(config.run.seed, SeedStream::kLearner, 2));
  encoder->init(rng, std::nullopt);
  auto rule = make_rule(config, nn::output_shape(shape, layers), action_dim);
  auto policy = make_policy_model(policy_head(config), shape, policy_model_spec(config), action_dim, 1);
  return std::make_unique<SharedEncoder>(std::move(encoder), std::move(rule), std::move(policy), config.learner.critic_lr,
                                         action_dim, config.learner.batch_size);
}

void check_networks(const RunConfig& config, const EnvSpec& env) {
  RunConfig small = config;
  small.learner.batch_size = 1;
  (void)make_algorithm(small, env);
}

}  // namespace polyak::learner
