// Test helpers for the replay clients' reply decoders: a stand-in shard the test answers by
// hand, and replies built in a line.
#pragma once

#include <functional>
#include <optional>
#include <string>
#include <zmq.hpp>

#include "common/bus.h"
#include "polyak/proto/replay.capnp.h"
#include "tests/support/hostile_frames.h"

namespace polyak::replay {

// A ROUTER bound at `endpoint`: receive() returns each request's bytes and remembers who
// sent it; reply() answers that peer with any bytes.
class ScriptedShard {
 public:
  ScriptedShard(zmq::context_t& context, const std::string& endpoint) : socket_(context, zmq::socket_type::router) {
    bus::configure_socket(socket_);
    bus::bind(socket_, endpoint);
  }
  // The next request, or nullopt after `timeout_ms`.
  std::optional<std::string> receive(int timeout_ms = 2000) {
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    if (bus::poll(&item, 1, timeout_ms) == 0) return std::nullopt;
    zmq::message_t frame;
    (void)socket_.recv(peer_);
    (void)socket_.recv(frame);
    return test::bytes_of(frame);
  }
  void reply(const std::string& bytes) {
    zmq::message_t id(peer_.data(), peer_.size());
    (void)socket_.send(id, zmq::send_flags::sndmore);
    (void)socket_.send(test::frame_of(bytes), zmq::send_flags::none);
  }

 private:
  zmq::socket_t socket_;
  zmq::message_t peer_;
};

inline std::string reply_frame(const std::function<void(proto::ReplayReply::Builder)>& build) {
  capnp::MallocMessageBuilder message;
  build(message.initRoot<proto::ReplayReply>());
  return test::bytes_of(bus::to_frame(message));
}

}  // namespace polyak::replay
