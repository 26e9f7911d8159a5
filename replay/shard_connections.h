// The clients' side of the fan-out to the shards: one DEALER socket per shard endpoint,
// connected (as a CURVE client when `security` says so), and one poll over all of them.
// ReplayWriter and ReplaySampler each own one; shard i is endpoints[i].
//
// Blocking: only poll() blocks (up to its timeout). send() and receive() never block: a
// full queue (the shard is away or slow; the high-water mark is 1000 messages) makes
// send() return false with the frame unsent, and receive() returns false when nothing
// waits. Failure: a malformed endpoint throws std::invalid_argument at construction;
// ZeroMQ errors throw zmq::error_t. Not thread-safe: the owning client's thread uses it.
// Neither copied nor moved (the poll items point at the sockets).
#pragma once

#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"

namespace polyak::replay {

// What a client made of one reply frame from a shard (ReplayWriter::handle_reply,
// ReplaySampler::handle_reply): taken, or dropped with the reason.
struct ReplyOutcome {
  enum class Status { kTaken, kDropped };
  Status status = Status::kTaken;
  std::string reason;  // why it was dropped; empty when taken

  static ReplyOutcome taken() { return {}; }
  static ReplyOutcome dropped(std::string why) { return {Status::kDropped, std::move(why)}; }
  bool was_taken() const { return status == Status::kTaken; }
};

class ShardConnections {
 public:
  // Throws std::invalid_argument for no endpoints (naming `client`, e.g. "replay writer").
  ShardConnections(zmq::context_t& context, const std::vector<std::string>& endpoints,
                   const bus::Security* security, const char* client);
  ShardConnections(const ShardConnections&) = delete;
  ShardConnections& operator=(const ShardConnections&) = delete;

  int size() const { return int(sockets_.size()); }
  // Queues `frame` for shard `shard` without blocking; false (frame unsent) when its queue is full.
  bool send(int shard, zmq::message_t& frame) {
    return bool(sockets_[size_t(shard)].send(frame, zmq::send_flags::dontwait));
  }
  // The next frame from shard `shard`, if one has arrived; never blocks.
  bool receive(int shard, zmq::message_t& frame) {
    return bool(sockets_[size_t(shard)].recv(frame, zmq::recv_flags::dontwait));
  }
  // Waits up to `timeout_ms` until some shard has a frame waiting (or a signal interrupts).
  void poll(int timeout_ms);

 private:
  std::vector<zmq::socket_t> sockets_;
  std::vector<zmq::pollitem_t> poll_items_;
};

}  // namespace polyak::replay
