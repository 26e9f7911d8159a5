// Any bytes as a request to a replay shard (prioritized, durable): the shard answers with an
// error or serves it, never crashes, and its table stays consistent.
#include <cstdint>
#include <cstdlib>
#include <filesystem>
#include <memory>
#include <stdexcept>

#include "replay/shard_server.h"

namespace {

polyak::replay::ShardServer& shard() {
  static zmq::context_t context(1);
  static const std::string dir = [] {
    char name[] = "/tmp/polyak-fuzz-shard-XXXXXX";
    if (!mkdtemp(name)) std::abort();
    return std::string(name);
  }();
  static polyak::replay::ShardServer server(context, [] {
    polyak::replay::ShardOptions o;
    o.endpoint = "inproc://fuzz-shard";
    o.capacity = 64;
    o.obs_dim = 3;
    o.action_dim = 1;
    o.min_size = 1;
    o.error_buffer = 1e12;
    o.selector = polyak::SelectorKind::kPrioritized;
    o.max_insert_batch = 16;
    o.max_sample_batch = 16;
    o.data_dir = dir;
    o.sync = false;
    return o;
  }());
  return server;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  auto& server = shard();
  server.serve_one(zmq::message_t("fuzzer", 6), zmq::message_t(data, size));
  const auto& t = server.table();
  if (t.size() < 0 || t.size() > t.capacity() || t.inserts() < t.size()) std::abort();
  return 0;
}
