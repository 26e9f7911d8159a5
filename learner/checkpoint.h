// Learner checkpoints: every network, target network, optimiser state, the counters and
// the RNG state, in one Cap'n Proto file, written atomically.
//
// Layout: DIR/state.bin (a proto::Checkpoint message) and DIR/MANIFEST (written last:
// file name, size and FNV-1a 64 hash). The directory is first written as DIR.tmp, every
// file fsynced, then renamed over DIR; a directory without MANIFEST is no checkpoint.
#pragma once

#include <cstdint>
#include <memory>
#include <string>

#include "actor/network_policy.h"
#include "learner/td3.h"

namespace polyak::learner {

struct CheckpointInfo {
  std::string env_id;
  std::string algo;
  uint64_t env_steps = 0;
  uint64_t policy_version = 0;
};

// Writes `algorithm`'s complete state. Throws std::runtime_error on I/O failure.
void save_checkpoint(const std::string& dir, Td3& algorithm, const CheckpointInfo& info);

// Restores a state written by save_checkpoint into `algorithm` (same architecture).
// Throws std::runtime_error naming what is missing, corrupt or mismatched.
CheckpointInfo load_checkpoint(const std::string& dir, Td3& algorithm);

// The deterministic policy of a checkpoint, for rollouts and evaluation.
std::unique_ptr<NetworkPolicy> load_policy(const std::string& dir);

}  // namespace polyak::learner
