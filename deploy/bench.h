// `polyak bench`: how fast this machine runs a configuration's parts, and what that means
// for the run's wall time. The learner's update on random batches (pinned to one core, as
// the learner runs) and one actor's environment steps with the policy's forward pass, each
// for a few seconds; tests/bench/ has the detailed benchmarks.
#pragma once

#include <cstdint>
#include <string>

#include "common/config.h"

namespace polyak::deploy {

struct BenchResult {
  double updates_per_s = 0;     // learner updates (the config's algorithm, sizes and batch)
  double env_steps_per_s = 0;   // one environment stepped by the deterministic policy
  int64_t run_updates = 0;      // updates the whole run makes (replay.samples_per_insert)
  double learner_s = 0;         // run_updates at updates_per_s
  double actors_s = 0;          // run.total_env_steps over topology.actors at env_steps_per_s
};

// Runs each measurement for `seconds` (> 0), the update on `cpu` (-1: wherever it runs).
BenchResult bench_config(const RunConfig& config, double seconds, int cpu);

// The report `polyak bench` prints.
std::string format_bench(const RunConfig& config, const BenchResult& result);

}  // namespace polyak::deploy
