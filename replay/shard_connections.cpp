#include "replay/shard_connections.h"

#include <stdexcept>

namespace polyak::replay {

ShardConnections::ShardConnections(zmq::context_t& context, const std::vector<std::string>& endpoints,
                                   const bus::Security* security, const char* client) {
  if (endpoints.empty()) throw std::invalid_argument(std::string(client) + " needs at least one shard endpoint");
  sockets_.reserve(endpoints.size());
  for (const auto& endpoint : endpoints) {
    auto& s = sockets_.emplace_back(context, zmq::socket_type::dealer);
    bus::configure_socket(s, 1000, 1000);
    bus::connect(s, endpoint, security);
  }
  for (auto& s : sockets_) poll_items_.push_back({s.handle(), 0, ZMQ_POLLIN, 0});
}

void ShardConnections::poll(int timeout_ms) { bus::poll(poll_items_.data(), poll_items_.size(), timeout_ms); }

}  // namespace polyak::replay
