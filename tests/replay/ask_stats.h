// Test helper: a stats request to a running shard, as `polyak replay-stats` sends it.
#pragma once

#include <gtest/gtest.h>

#include <string>
#include <zmq.hpp>

#include "common/bus.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

// Asks the shard at `endpoint` for its stats and hands the reply to read(ReplayStats::Reader);
// a test failure if none comes within timeout_ms.
template <class Read>
void ask_stats(zmq::context_t& context, const std::string& endpoint, int timeout_ms, Read&& read) {
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  bus::configure_socket(socket);
  bus::connect(socket, endpoint);
  capnp::MallocMessageBuilder request;
  request.initRoot<proto::ReplayRequest>().setStats();
  auto frame = bus::to_frame(request);
  (void)socket.send(frame, zmq::send_flags::none);
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  if (bus::poll(&item, 1, timeout_ms) == 0) {
    ADD_FAILURE() << "no stats reply from " << endpoint;
    return;
  }
  zmq::message_t reply;
  (void)socket.recv(reply, zmq::recv_flags::dontwait);
  bus::InboundMessage message(std::move(reply));
  read(message.root<proto::ReplayReply>().getStats());
}

}  // namespace polyak::replay
