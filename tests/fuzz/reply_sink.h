// Fuzz harness helper: the server side of the endpoints a client under test connects to.
// Bound, so that each client connects at once (a connection to an unbound inproc endpoint
// stays pending, and its resources with it), and drained between inputs. It also silences
// the log: the client warns about every reply it drops, millions of them here.
#pragma once

#include <spdlog/spdlog.h>

#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"

namespace polyak::test {

class ReplySink {
 public:
  explicit ReplySink(const std::vector<std::string>& endpoints) {
    spdlog::set_level(spdlog::level::off);
    for (const auto& endpoint : endpoints) bus::bind(sockets_.emplace_back(context, zmq::socket_type::router), endpoint);
  }
  void drain() {
    for (auto& s : sockets_) {
      for (zmq::message_t m; s.recv(m, zmq::recv_flags::dontwait);) {
      }
    }
  }
  zmq::context_t context{1};

 private:
  std::vector<zmq::socket_t> sockets_;
};

}  // namespace polyak::test
