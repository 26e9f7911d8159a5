// The actor process: steps its environment with the local copy of the policy plus
// exploration noise, streams transitions to the replay shards, reports finished episodes,
// and swaps in new weights as soon as the learner publishes them.
//
// Each actor takes its share of run.total_env_steps (and of actor.random_steps, during
// which it acts uniformly at random), then flushes what it holds and waits for the
// learner's Shutdown. Truncation is not termination: a transition that ends by time limit
// keeps discount gamma (bootstrap from s'); only a terminal state gets discount 0.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>

#include "common/config.h"

namespace polyak {

struct ActorEndpoints {
  std::vector<std::string> replay;  // one per shard (connect)
  std::string weights;              // the learner's PUB (connect)
  std::string episodes;             // the learner's PULL (connect)
  std::string ack_ledger;           // if set: CSV of acknowledged insert batches
};

struct ActorSummary {
  uint64_t env_steps = 0;
  uint64_t episodes = 0;
  uint64_t weight_updates = 0;   // weights messages applied
  uint64_t policy_version = 0;   // last applied version
  double blocked_s = 0;          // time spent waiting on replay acknowledgements
  uint64_t transitions = 0;      // transitions sent to replay
  uint64_t acknowledged = 0;     // of those, acknowledged (all, after a clean finish)
  uint64_t resent_batches = 0;   // insert batches sent again (a shard restarted)
};

// This actor's share of `total` when split over `actors` (the first ones take the rest).
int64_t actor_share(int64_t total, int actors, int actor_id);

ActorSummary run_actor(const RunConfig& config, int actor_id, const ActorEndpoints& endpoints,
                       const std::atomic<bool>& stop);

}  // namespace polyak
