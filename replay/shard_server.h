// A replay shard: one Table, one RateLimiter, served over a ZeroMQ ROUTER socket.
//
// One thread (the caller of run()) owns everything: it receives requests, answers them,
// and parks inserts and samples the rate limiter holds back in FIFO queues, retrying them
// whenever the other side moves. Every request gets exactly one reply. Malformed requests
// (garbage bytes, wrong dimensions, NaN/Inf, oversize batches) get an ErrorReply naming
// the problem and are counted; nothing is stored from them and the shard keeps serving.
// Duplicate inserts (an actor's sequence number at or below one already seen) are
// acknowledged without being stored again.
#pragma once

#include <atomic>
#include <cstdint>
#include <deque>
#include <string>
#include <unordered_map>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/rng.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/rate_limiter.h"
#include "replay/table.h"

namespace polyak::replay {

struct ShardOptions {
  int index = 0;                  // shard number within the run
  std::string endpoint;           // where to bind (tcp://127.0.0.1:* picks a port)
  int64_t capacity = 100000;
  int obs_dim = 0;
  int action_dim = 0;
  int64_t min_size = 1;
  double samples_per_insert = 1.0;
  double error_buffer = 1.0;
  uint32_t max_insert_batch = 4096;  // transitions per insert message accepted
  uint32_t max_sample_batch = 65536; // transitions per sample request accepted
  uint64_t seed = 0;
};

struct ShardCounters {
  uint64_t insert_batches = 0;
  uint64_t sample_batches = 0;
  uint64_t samples = 0;
  uint64_t rejected = 0;
  uint64_t duplicates = 0;
  double insert_blocked_s = 0;
  double sample_blocked_s = 0;
};

class ShardServer {
 public:
  // Binds at once (throws std::runtime_error if it cannot).
  ShardServer(zmq::context_t& context, const ShardOptions& options);
  ShardServer(const ShardServer&) = delete;
  ShardServer& operator=(const ShardServer&) = delete;

  const std::string& endpoint() const { return endpoint_; }

  // Serves until `stop` becomes true (checked at least every 50 ms).
  void run(const std::atomic<bool>& stop);

  const Table& table() const { return table_; }
  const ShardCounters& counters() const { return counters_; }

 private:
  struct PendingInsert {
    zmq::message_t identity;
    std::unique_ptr<bus::InboundMessage> message;
    double since;
  };
  struct PendingSample {
    zmq::message_t identity;
    uint64_t request_id;
    uint32_t count;
    double since;
  };

  void handle(zmq::message_t identity, zmq::message_t frame);
  // Tries the parked inserts and samples, oldest first, until neither can proceed.
  void drain_pending();
  void store(const zmq::message_t& identity, bus::InboundMessage& message);
  void answer_sample(const zmq::message_t& identity, uint64_t request_id, uint32_t count);
  void answer_stats(const zmq::message_t& identity);
  void reply_error(const zmq::message_t& identity, const std::string& kind, const std::string& reason,
                   uint32_t actor = 0, uint64_t sequence = 0, uint64_t request_id = 0);
  void send(const zmq::message_t& identity, capnp::MessageBuilder& reply);

  ShardOptions options_;
  zmq::socket_t socket_;
  std::string endpoint_;
  Table table_;
  RateLimiter limiter_;
  Rng rng_;
  std::deque<PendingInsert> pending_inserts_;
  std::deque<PendingSample> pending_samples_;
  std::unordered_map<uint32_t, uint64_t> last_sequence_;  // per actor: highest seen + 1
  std::vector<int64_t> slots_;                            // sample scratch
  bus::MessageScratch reply_scratch_;
  ShardCounters counters_;
  double started_;
};

}  // namespace polyak::replay
