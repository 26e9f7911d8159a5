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
#include <condition_variable>
#include <cstdint>
#include <mutex>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/config.h"
#include "common/nn/mlp.h"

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

// What a broadcast from the learner asks of an actor.
enum class BroadcastKind { kWeights, kHeartbeat, kShutdown };

// The kind of one broadcast frame. Throws bus::BadMessage for a malformed message or a
// union member this actor does not know.
BroadcastKind read_broadcast(bus::InboundMessage& message);

// Loads a weights broadcast into `net` (the actor network), unless it carries the version
// already loaded (`have_weights` and summary.policy_version). Returns whether it loaded.
// Throws bus::BadMessage naming the problem, with `net`, `summary` and `have_weights`
// unchanged, for a malformed message, a broadcast that is not weights, or layers that do not
// make exactly this network: a tensor missing, extra, of the wrong shape or holding NaN/Inf.
bool load_weights(bus::InboundMessage& message, nn::Mlp& net, ActorSummary& summary, bool& have_weights);

// Receives the learner's broadcasts on a thread of its own. The newest weights are decoded
// and checked there (load_weights), into a network of its own, while the actor steps its
// environments; the actor swaps them in between two steps with take() (pointer swaps under
// a mutex, nothing copied or allocated), so that no environment waits for a decode (84 us
// for a 400-300 actor, two BipedalWalker steps: tests/bench/actor_bench BM_LoadWeights).
// Weights that arrive before the last ones were taken replace them. Notes a shutdown order.
class WeightsSubscriber {
 public:
  // `net`: the actor's network (its sizes; copied twice for the decode and the hand-over).
  WeightsSubscriber(zmq::context_t& context, const std::string& endpoint, const bus::Security& security,
                    const nn::Mlp& net);
  ~WeightsSubscriber();
  WeightsSubscriber(const WeightsSubscriber&) = delete;
  WeightsSubscriber& operator=(const WeightsSubscriber&) = delete;

  // Swaps weights that arrived since the last call into `net` (the network given to the
  // constructor, or one of its sizes) and notes their version in `summary`; returns whether
  // there were any.
  bool take(nn::Mlp& net, ActorSummary& summary, bool& have_weights);
  bool shutdown_ordered() const { return shutdown_.load(); }
  // Waits up to `timeout_ms` for new weights or a shutdown order.
  void wait(int timeout_ms);

 private:
  void run();  // the thread

  zmq::socket_t socket_;
  nn::Mlp incoming_;                 // the thread's: decoded into
  std::mutex mutex_;
  std::condition_variable news_;
  nn::Mlp standby_;                  // decoded, waiting for take() (guarded by mutex_)
  uint64_t standby_version_ = 0;     // guarded by mutex_
  bool ready_ = false;               // guarded by mutex_
  std::atomic<bool> shutdown_{false};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// This actor's share of `total` when split over `actors` (the first ones take the rest).
int64_t actor_share(int64_t total, int actors, int actor_id);

ActorSummary run_actor(const RunConfig& config, int actor_id, const ActorEndpoints& endpoints,
                       const std::atomic<bool>& stop);

}  // namespace polyak
