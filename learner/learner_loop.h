// The learner process: sample -> update -> publish -> evaluate -> checkpoint.
//
// It binds two sockets: a PUB that broadcasts PolicyWeights (every learner.publish_every
// updates, and again every second so late-joining actors get the current weights), and a
// PULL that collects EpisodeReports. It samples from every shard through a
// BatchPipeline (a ReplaySampler on a thread of its own). Training ends when the shards
// hold run.total_env_steps transitions; then it runs a final evaluation, writes the
// checkpoint and broadcasts Shutdown.
#pragma once

#include <atomic>
#include <string>
#include <vector>

#include "common/bus.h"
#include "common/config.h"
#include "learner/td3.h"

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
  uint64_t rejected_reports = 0;  // episode reports refused (malformed or implausible)
};

// A finished episode as an actor reported it (proto::EpisodeReport), checked.
struct ReportedEpisode {
  uint32_t actor = 0;
  uint64_t env_steps = 0;       // the actor's steps so far, this episode included
  double episode_return = 0;
  uint32_t length = 0;
  uint64_t policy_version = 0;
  bool terminated = false;
  double blocked_s = 0;         // the actor's time waiting for replay so far
};

// What a report of this run can claim: actor ids are 0 .. actors - 1 (the evaluator runs
// inside the learner and reports nothing), an episode lasts 1 to max_episode_steps steps
// (the environment's time limit) and no actor takes more than total_env_steps.
struct EpisodeLimits {
  uint32_t actors = 0;
  uint32_t max_episode_steps = 0;
  uint64_t total_env_steps = 0;
};

// Decodes one EpisodeReport frame. Throws bus::BadMessage naming the problem for a
// malformed message, an actor id out of range, a NaN or infinite return, a length of 0 or
// beyond the time limit, env steps beyond the run's total or below the episode's length, or
// a blocked time that is negative or not finite.
ReportedEpisode read_episode_report(bus::InboundMessage& message, const EpisodeLimits& limits);

// Runs a whole training session, writing eval.csv, metrics.csv, episodes.csv,
// checkpoint/ and (with learner.tensorboard) the same values as TensorBoard events in tb/
// into `run_dir`. `start_unix_s` is when the run started (wall_s = 0). With
// `cpu` >= 0 the update loop's thread is pinned to that CPU once the sockets exist, so
// ZeroMQ's I/O thread and the replay I/O thread stay free to run on the other CPUs.
// Returns early (after checkpointing) when `stop` is set.
LearnerResult run_learner(const RunConfig& config, const LearnerEndpoints& endpoints,
                          const std::string& run_dir, double start_unix_s, int cpu,
                          const std::atomic<bool>& stop);

// The update rule's options from a run's configuration (TD3, or DDPG's settings of it).
Td3Options algorithm_options(const RunConfig& config, int obs_dim, int action_dim);

// Seconds since the Unix epoch (wall clock).
double unix_seconds();

}  // namespace polyak::learner
