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

// The range one step's reward lies in, where Gymnasium documents or its code implies one.
struct RewardRange {
  double low = 0;
  double high = 0;
};

struct EnvSpec {
  std::string id;                          // Gymnasium's id, e.g. "Pendulum-v1"
  Space observation;
  Space action;
  int max_episode_steps = 0;               // the time limit of Gymnasium's registration
  std::optional<double> reward_threshold;  // Gymnasium's registration ("solved"), if it has one
  std::optional<RewardRange> step_reward;  // one step's reward, if known (see spec.cpp's sources)
};

// The largest |reward| of one step that an environment without a known range is assumed to
// give: generous (no Gymnasium task here gives more than a few hundred in a step) and finite,
// so that a bound derived from it still refuses the absurd (3e38, a corrupted float).
inline constexpr double kDefaultMaxAbsStepReward = 1000.0;

// max(|low|, |high|) of spec.step_reward, or kDefaultMaxAbsStepReward without one.
double max_abs_step_reward(const EnvSpec& spec);

// Every environment Polyak has, in a stable order (the order `env_ids()` lists them).
std::span<const EnvSpec> env_specs();

// The spec of `id`. Throws std::invalid_argument naming the unknown id and the known ones.
const EnvSpec& env_spec(std::string_view id);

// The ids of env_specs(), in order.
std::vector<std::string> env_ids();

}  // namespace polyak
