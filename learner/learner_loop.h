// The learner process: sample -> update -> publish -> evaluate -> checkpoint.
//
// It binds two sockets: a PUB that broadcasts PolicyWeights (every learner.publish_every
// updates, and again every second so late-joining actors get the current weights), and a
// PULL that collects EpisodeReports. It samples from every shard through a
// ReplaySampler. Training ends when the shards hold run.total_env_steps transitions;
// then it runs a final evaluation, writes the checkpoint and broadcasts Shutdown.
#pragma once

#include <atomic>
#include <string>
#include <vector>

#include "common/config.h"

namespace polyak::learner {

struct LearnerEndpoints {
  std::vector<std::string> replay;  // one per shard (connect)
  std::string weights;              // bind (PUB)
  std::string episodes;             // bind (PULL)
};

struct LearnerResult {
  double return_mean = 0;
  double return_std = 0;
  int episodes = 0;
  uint64_t env_steps = 0;
  uint64_t updates = 0;
  double wall_s = 0;
};

// Runs a whole training session, writing eval.csv, metrics.csv, episodes.csv and
// checkpoint/ into `run_dir`. `start_unix_s` is when the run started (wall_s = 0). With
// `cpu` >= 0 the update loop's thread is pinned to that CPU once the sockets exist, so
// ZeroMQ's I/O thread stays free to run on the other CPUs.
// Returns early (after checkpointing) when `stop` is set.
LearnerResult run_learner(const RunConfig& config, const LearnerEndpoints& endpoints,
                          const std::string& run_dir, double start_unix_s, int cpu,
                          const std::atomic<bool>& stop);

// Seconds since the Unix epoch (wall clock).
double unix_seconds();

}  // namespace polyak::learner
