// The magnitudes a stored transition may have, checked by the shard before it takes an
// insert (common/wire.h check_bounds). NaN and Inf are refused by check_batch already; these
// bounds refuse the finite but absurd (a reward of 3e38 from a buggy or hostile writer), which
// would otherwise overflow the learner's losses and silently turn training into NaN.
#pragma once

#include <limits>
#include <vector>

#include "actor/envs/spec.h"

namespace polyak::replay {

struct ValueBounds {
  float max_abs_reward = std::numeric_limits<float>::infinity();  // |reward| (an n-step return)
  std::vector<float> max_abs_obs;  // |observation| per column (and next observation); empty: unchecked
};

// How far beyond the environment's own bounds a derived bound lies: the observation bounds
// of LunarLander and BipedalWalker are Gymnasium's nominal ranges, not hard limits, and the
// reward ranges of spec.cpp are documented per step, not proven, so the check refuses only
// what is far out.
inline constexpr double kBoundMargin = 10.0;
// The derived bound of an observation column the space leaves unbounded (+-inf).
inline constexpr double kUnboundedObsBound = 1e6;

// The bounds of a run on `env`. `max_abs_reward` and `max_abs_obs` are the config's
// replay.max_abs_reward and replay.max_abs_obs: > 0 is used as given (the same bound for
// every observation column); 0 derives it: kBoundMargin x the largest |reward| of one step
// (max_abs_step_reward) x the n-step return's largest weight sum 1 + gamma + ... +
// gamma^(n-1), and per column kBoundMargin x max(|low|, |high|) of the observation space
// (kUnboundedObsBound where that is infinite). Throws std::invalid_argument for a negative
// or non-finite bound, n_step < 1 or gamma outside [0, 1].
ValueBounds derive_value_bounds(const EnvSpec& env, double max_abs_reward, double max_abs_obs, int n_step,
                                double gamma);

}  // namespace polyak::replay
