// Learner checkpoints: an algorithm's whole state (learner/algorithm.h: networks, target
// networks, optimiser moments, the random stream, the update count) and the run's counters,
// in one Cap'n Proto file, written atomically.
//
// Layout: DIR/state.bin (a proto::Checkpoint message) and DIR/MANIFEST (written last:
// file name, size and CRC-32C). The directory is first written as DIR.tmp, every file
// fsynced (common/atomic_file.h), then renamed over DIR; a directory without MANIFEST is no
// checkpoint.
//
// A run keeps its last K: RUN/checkpoints/<updates, 12 digits>/, and RUN/checkpoint, a
// relative symlink to the newest, replaced atomically (rename) once the new one is
// complete. Resuming takes the newest checkpoint that verifies (a torn or corrupt newest
// one falls back to the one before).
//
// RUN/best is the checkpoint of the best evaluation so far (the learner keeps it; `polyak
// eval RUN --checkpoint best` takes it): the same two files, hard links to those of
// RUN/checkpoints/<updates> (checkpoint files are never changed in place, so a link is a
// copy that costs nothing and survives the rotation of the last K), and EVAL, one line
// "return_mean env_steps updates". It is replaced as a checkpoint is: made as RUN/best.tmp,
// then renamed over it.
#pragma once

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "common/network_policy.h"
#include "learner/algorithm.h"

namespace polyak::learner {

struct CheckpointInfo {
  std::string env_id;
  std::string algo;
  uint64_t env_steps = 0;
  uint64_t policy_version = 0;
  int action_bins = 0;  // the policy head's bins (dqn; common/policy_head.h), 0 for the others
};

// Writes `algorithm`'s complete state. Throws std::runtime_error (FileError on I/O
// failure, naming the file and the system's reason).
void save_checkpoint(const std::string& dir, const Algorithm& algorithm, const CheckpointInfo& info);

// Writes a checkpoint of the run in `run_dir` (layout above), points RUN/checkpoint at it
// and removes all but the newest `keep`.
void save_run_checkpoint(const std::string& run_dir, const Algorithm& algorithm, const CheckpointInfo& info, int keep);

// The newest checkpoint of `run_dir` whose MANIFEST matches its state ("" if none). With
// `skipped`, each newer one passed over is appended to it as the reason it was refused
// (naming its directory), so that a fall-back to an older checkpoint can be reported.
std::string newest_checkpoint(const std::string& run_dir, std::vector<std::string>* skipped = nullptr);

// Makes RUN/checkpoints/<updates> the run's best checkpoint, with the evaluation that made
// it so. Returns false, changing nothing, when that checkpoint is gone (rotated out) or
// does not verify; throws FileError on I/O failure.
bool save_best_checkpoint(const std::string& run_dir, uint64_t updates, double return_mean, uint64_t env_steps);

struct BestCheckpoint {
  std::string dir;  // RUN/best
  double return_mean = 0;
  uint64_t env_steps = 0, updates = 0;
};
// RUN/best if it verifies and its EVAL line reads; nullopt when there is none. Throws
// std::runtime_error naming the file when RUN/best exists but is corrupt.
std::optional<BestCheckpoint> best_checkpoint(const std::string& run_dir);

// Restores a state written by save_checkpoint into `algorithm` (same architecture).
// Throws std::runtime_error naming what is missing, corrupt or mismatched.
CheckpointInfo load_checkpoint(const std::string& dir, Algorithm& algorithm);

// The deterministic policy of a checkpoint, for rollouts and evaluation, with the head of
// its algorithm (SAC: tanh of the mean).
std::unique_ptr<NetworkPolicy> load_policy(const std::string& dir);

}  // namespace polyak::learner
