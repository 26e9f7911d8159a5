// The weights protocol, learner -> actors: proto::Broadcast on an XPUB/SUB pair, latest
// wins. The learner's side is PolicyPublisher; the actor's side is WeightsSubscriber, which
// decodes and checks the newest weights on a thread of its own (read_broadcast,
// load_weights). Both sides read and write the same schema (proto/control.capnp,
// proto/weights.capnp) through common/nn/tensor_io.h.
#pragma once

#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <limits>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/log_limiter.h"
#include "common/nn/model.h"
#include "common/security.h"

namespace polyak {

// Publishes the policy on an XPUB socket, which also tells who subscribes: a new
// subscriber (an actor that started, restarted or reconnected) gets the newest weights at
// once rather than at the next publication, and every second the current weights go out
// again for anyone who missed them. Sends never block: a slow subscriber loses old
// weights (high-water mark 4) rather than queueing them.
class PolicyPublisher {
 public:
  // Binds `endpoint` (tcp://host:* picks a port). Throws zmq::error_t if it cannot.
  PolicyPublisher(zmq::context_t& context, const std::string& endpoint, bus::Security& security);
  PolicyPublisher(const PolicyPublisher&) = delete;
  PolicyPublisher& operator=(const PolicyPublisher&) = delete;

  const std::string& endpoint() const { return endpoint_; }

  // Sends `policy` as version `version`: its parameters and state as "actor.<name>" tensors
  // (common/nn/tensor_io.h: "actor.<layer>.weight", ".bias", ".running_mean", ...).
  void publish(const nn::Model& policy, uint64_t version, uint64_t updates, uint64_t env_steps);
  // Sends the same again if a subscriber arrived or a second has passed since the last send.
  void republish_if_due(const nn::Model& policy, uint64_t version, uint64_t updates, uint64_t env_steps);
  // Tells every actor to stop.
  void shutdown(const std::string& reason);

 private:
  bool new_subscriber();  // reads every pending subscription; never blocks
  void send(capnp::MessageBuilder& message);

  zmq::socket_t socket_;
  std::string endpoint_;
  double last_send_s_ = 0;
};

// What a broadcast from the learner asks of an actor.
enum class BroadcastKind { kWeights, kHeartbeat, kShutdown };

// The kind of one broadcast frame. Throws bus::BadMessage for a malformed message or a
// union member this actor does not know.
BroadcastKind read_broadcast(bus::InboundMessage& message);

// Loads a weights broadcast into `net` (the actor network) and returns its version, unless
// it carries `loaded_version`, the version `net` holds (if any): then returns nullopt.
// Throws bus::BadMessage naming the problem, with `net` unchanged, for a malformed message,
// a broadcast that is not weights, or layers that do not make exactly this network: a
// tensor missing, extra, of the wrong shape or holding NaN/Inf.
std::optional<uint64_t> load_weights(bus::InboundMessage& message, nn::Model& net,
                                     std::optional<uint64_t> loaded_version);

// Receives the learner's broadcasts on a thread of its own. The newest weights are decoded
// and checked there (load_weights), into a network of its own, while the actor steps its
// environments; the actor swaps them in between two steps with take() (pointer swaps under
// a mutex, nothing copied or allocated), so that no environment waits for a decode (84 us
// for a 400-300 actor, two BipedalWalker steps: tests/bench/actor_bench BM_LoadWeights).
// Weights that arrive before the last ones were taken replace them. Notes a shutdown order.
// Malformed broadcasts and unusable weights are ignored with at most one warning a second.
class WeightsSubscriber {
 public:
  // `net`: the actor's network (its architecture; cloned twice for the decode and the hand-over).
  WeightsSubscriber(zmq::context_t& context, const std::string& endpoint, const bus::Security& security,
                    const nn::Model& net);
  ~WeightsSubscriber();
  WeightsSubscriber(const WeightsSubscriber&) = delete;
  WeightsSubscriber& operator=(const WeightsSubscriber&) = delete;

  // Swaps weights that arrived since the last call into `net` (the network given to the
  // constructor, or one of its sizes) and returns their version; nullopt if there were none.
  std::optional<uint64_t> take(nn::Model& net);
  bool shutdown_ordered() const { return shutdown_.load(); }
  // Waits up to `timeout_ms` for new weights or a shutdown order.
  void wait(int timeout_ms);

 private:
  void run();  // the thread
  // Logs "ignored <what>: <problem>", at most once a second (the thread's).
  void warn_ignored(const char* what, const char* problem);

  zmq::socket_t socket_;
  std::unique_ptr<nn::Model> incoming_;  // the thread's: decoded into
  LogLimiter warnings_;              // the thread's: warn_ignored's
  std::mutex mutex_;
  std::condition_variable news_;
  std::unique_ptr<nn::Model> standby_;   // decoded, waiting for take() (guarded by mutex_)
  uint64_t standby_version_ = 0;     // guarded by mutex_
  bool ready_ = false;               // guarded by mutex_
  std::atomic<bool> shutdown_{false};
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

}  // namespace polyak
