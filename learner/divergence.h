// A learner that has diverged stops before it spreads the damage. A non-finite loss or Q
// (from a transition replay should have refused, a learning rate too large, an overflow)
// makes every later update NaN: the weights it would publish make the actors act NaN, the
// checkpoint it would write poisons every resume, and metrics.csv fills with NaN while the
// run ends "successfully". So the learner checks the scalars of each update (three
// comparisons) and every parameter before it publishes, evaluates or checkpoints them, and
// stops with Diverged naming the quantity and the update.
//
// Diverged ends the learner process with exit code 1, which `polyak train` does not restart
// (deploy/supervisor.h): replay refuses non-finite and absurd transitions at the door
// (replay/value_bounds.h), so what is left is deterministic (the same config and the same
// checkpoint diverge again) and a restart would only repeat it.
#pragma once

#include <cstdint>
#include <stdexcept>
#include <string>
#include <string_view>

#include "common/nn/model.h"
#include "learner/algorithm.h"

namespace polyak::learner {

class Diverged : public std::runtime_error {
 public:
  using std::runtime_error::runtime_error;
};

// Throws Diverged if the critic loss, Q or (when the actor was updated) the actor loss of
// update number `update` is NaN or infinite.
void check_update(const UpdateStats& stats, uint64_t update);

// Throws Diverged naming the network and the first non-finite parameter of `policy`;
// `before` says what was about to happen ("publishing").
void check_policy(const nn::Model& policy, uint64_t update, std::string_view before);

// Throws Diverged naming the first network or optimiser moment of `algorithm`'s whole state
// (what a checkpoint stores) that holds a non-finite value.
void check_state(const Algorithm& algorithm, std::string_view before);

}  // namespace polyak::learner
