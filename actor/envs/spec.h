// What an environment is, without the environment: its Gymnasium id, spaces, time limit
// and reward threshold. The registry of specs is plain data in a library of its own
// (polyak_env_specs) that links no physics engine: replay shards, the learner, the config
// and the CLI read dimensions, bounds and limits here, and only the processes that step
// environments link the environments themselves (actor/envs/registry.h).
#pragma once

#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "common/space.h"

namespace polyak {

struct EnvSpec {
  std::string id;                          // Gymnasium's id, e.g. "Pendulum-v1"
  Space observation;
  Space action;
  int max_episode_steps = 0;               // the time limit of Gymnasium's registration
  std::optional<double> reward_threshold;  // Gymnasium's registration ("solved"), if it has one
};

// Every environment Polyak has, in a stable order (the order `env_ids()` lists them).
std::span<const EnvSpec> env_specs();

// The spec of `id`. Throws std::invalid_argument naming the unknown id and the known ones.
const EnvSpec& env_spec(std::string_view id);

// The ids of env_specs(), in order.
std::vector<std::string> env_ids();

}  // namespace polyak
