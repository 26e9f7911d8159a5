#include "replay/stats_query.h"

#include <capnp/dynamic.h>
#include <capnp/schema.h>
#include <kj/string.h>

#include <sstream>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/clock.h"
#include "common/security.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

std::string query_stats(const std::string& endpoint, int timeout_ms, const RunConfig* config) {
  bus::check_endpoint(endpoint);
  zmq::context_t context(1);
  const auto security = config ? bus::Security::from_config(context, *config, bus::Role::kClient)
                               : std::make_unique<bus::Security>();
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  bus::configure_socket(socket);
  bus::connect(socket, endpoint, security.get());
  capnp::MallocMessageBuilder request;
  request.initRoot<proto::ReplayRequest>().setStats();
  auto frame = bus::to_frame(request);
  (void)socket.send(frame, zmq::send_flags::dontwait);

  const double deadline = now_seconds() + timeout_ms * 1e-3;
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  while (now_seconds() < deadline) {
    bus::poll(&item, 1, int((deadline - now_seconds()) * 1e3) + 1);
    zmq::message_t reply_frame;
    if (!socket.recv(reply_frame, zmq::recv_flags::dontwait)) continue;
    bus::InboundMessage reply(std::move(reply_frame));
    return bus::decode([&] {
      auto r = reply.root<proto::ReplayReply>();
      if (r.isError()) throw std::runtime_error(endpoint + " refused the stats request: " + r.getError().getReason().cStr());
      if (!r.isStats()) throw bus::BadMessage(endpoint + " answered the stats request with something else");
      // Every field by reflection, so new counters show up without touching this.
      capnp::DynamicStruct::Reader stats = r.getStats();
      std::ostringstream out;
      for (auto field : stats.getSchema().getFields()) {
        out << field.getProto().getName().cStr() << ": " << kj::str(stats.get(field)).cStr() << "\n";
      }
      return out.str();
    });
  }
  throw std::runtime_error("no answer from replay shard " + endpoint + " within " + std::to_string(timeout_ms) +
                           " ms (is it running, and is this its --bind endpoint? a shard with CURVE answers only with --config of its run)");
}

}  // namespace polyak::replay
