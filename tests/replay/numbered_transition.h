// Test helper: transition number `id` of a 3-dimensional observation and a 1-dimensional
// action, every field derived from id (reward = id identifies it), so that whatever comes
// back from replay can be checked against what went in.
#pragma once

#include <vector>

#include "replay/table.h"

namespace polyak::replay {

struct NumberedTransition {
  static constexpr int kObsDim = 3;
  static constexpr int kActionDim = 1;

  explicit NumberedTransition(int id)
      : obs{float(id), float(id) + 0.25f, float(id) + 0.5f},
        next_obs{float(id) + 1, float(id) + 1.25f, float(id) + 1.5f},
        action(float(id % 9 - 4) / 4.0f),
        reward(float(id)),
        terminated(id % 4 == 3),
        discount(terminated ? 0.0f : 0.98f),
        truncated(id % 7 == 6) {}
  TransitionView view() const { return {obs, {&action, 1}, reward, discount, next_obs, terminated, truncated}; }

  std::vector<float> obs, next_obs;
  float action, reward;
  bool terminated;
  float discount;
  bool truncated;
};

}  // namespace polyak::replay
