// What chooses actions: the trained actor network, a file of actions, an external
// controller. Used by the actor loop, evaluation and `polyak rollout`.
#pragma once

#include <span>

namespace polyak {

class Policy {
 public:
  virtual ~Policy() = default;
  // Called before the first observation of every episode.
  virtual void begin_episode() {}
  // Writes action_space().size() values for one observation. Throws std::runtime_error
  // with a clear reason when it cannot (external controller died, file ran out, ...).
  virtual void act(std::span<const float> obs, std::span<float> action) = 0;
};

}  // namespace polyak
