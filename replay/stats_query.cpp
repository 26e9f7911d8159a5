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
#include "replay/shard_connections.h"

namespace polyak::replay {

std::string query_stats(const std::string& endpoint, int timeout_ms, const RunConfig* config) {
  bus::check_endpoint(endpoint);
  zmq::context_t context(1);
  const auto security = config ? bus::Security::from_config(context, *config, bus::Role::kClient)
                               : std::make_unique<bus::Security>();
  ShardConnections shard(context, {endpoint}, security.get(), "replay-stats");
  capnp::MallocMessageBuilder request;
  request.initRoot<proto::ReplayRequest>().setStats();
  auto frame = bus::to_frame(request);
  (void)shard.send(0, frame);

  const double deadline = now_seconds() + timeout_ms * 1e-3;
  while (now_seconds() < deadline) {
    shard.poll(int((deadline - now_seconds()) * 1e3) + 1);
    zmq::message_t reply_frame;
    if (!shard.receive(0, reply_frame)) continue;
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
                           " ms (is it running, and is this its --bind endpoint? a shard with CURVE or a run secret "
                           "answers only with --config of its run)");
}

}  // namespace polyak::replay
