// The actors' side of replay: buffers transitions into insert messages and spreads them
// over the shards round robin, keeping at most `max_in_flight` unacknowledged messages
// per shard. When the next shard's window is full the writer is `blocked()`: the caller
// waits in wait() (which collects acknowledgements) before adding more. This is how the
// shards' rate limiters slow actors down.
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "replay/table.h"

namespace polyak::replay {

struct WriterOptions {
  std::vector<std::string> endpoints;  // one per shard
  uint32_t actor_id = 0;
  int obs_dim = 0;
  int action_dim = 0;
  int send_batch = 16;
  int max_in_flight = 4;
};

class ReplayWriter {
 public:
  ReplayWriter(zmq::context_t& context, const WriterOptions& options);
  ReplayWriter(const ReplayWriter&) = delete;
  ReplayWriter& operator=(const ReplayWriter&) = delete;

  // Appends a transition; requires !blocked(). Sends when a batch is full and the next
  // shard has room, otherwise the full batch waits until wait() finds room.
  void add(const TransitionView& t);
  // True while a full batch waits for a shard's acknowledgements.
  bool blocked() const { return buffered_ == options_.send_batch; }
  // Collects acknowledgements for up to `timeout_ms` (0: only what has arrived) and sends
  // a waiting batch if there is room now. Throws std::runtime_error if a shard rejected
  // a batch (a bug: the actor produced invalid data).
  void wait(int timeout_ms);

  // Sends whatever is buffered (a partial batch at the end of an actor's budget) and waits
  // until every message is acknowledged, or `stop` is set.
  void flush(const std::atomic<bool>& stop);
  int in_flight() const;

  uint64_t sent_batches() const { return sequence_; }
  uint64_t shard_inserts(int shard) const { return shard_inserts_[shard]; }
  double blocked_seconds() const { return blocked_s_; }

 private:
  bool try_send(bool partial = false);
  void receive(int shard);

  WriterOptions options_;
  std::vector<zmq::socket_t> sockets_;
  std::vector<zmq::pollitem_t> poll_items_;
  std::vector<int> in_flight_;
  std::vector<uint64_t> shard_inserts_;
  int next_shard_ = 0;
  uint64_t sequence_ = 0;
  double blocked_s_ = 0;
  // The batch being filled, transition-major.
  int buffered_ = 0;
  std::vector<float> obs_, actions_, rewards_, discounts_, next_obs_;
  std::vector<uint8_t> terminated_, truncated_;
  bus::MessageScratch scratch_;
};

}  // namespace polyak::replay
