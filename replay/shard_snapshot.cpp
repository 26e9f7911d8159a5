#include "replay/shard_snapshot.h"

#include <cstdint>
#include <stdexcept>

#include "replay/checkpointing/snapshot.h"
#include "replay/delivery_streams.h"
#include "replay/rate_limiter.h"
#include "replay/table.h"

namespace polyak::replay {
namespace {

constexpr uint64_t kSnapshotMagic = 0x3153504B41594C50ull;  // "PLYAKPS1"
constexpr uint32_t kSnapshotVersion = 2;

// Fixed part of a snapshot; the streams and the table's section follow.
struct SnapshotHeader {
  uint64_t magic = kSnapshotMagic;
  uint32_t version = kSnapshotVersion;
  uint32_t prioritized = 0;
  int64_t capacity = 0;
  int32_t obs_dim = 0;
  int32_t action_dim = 0;
  int64_t size = 0, next = 0, inserts = 0;
  int64_t limiter_inserts = 0;
  double limiter_samples = 0;
  double max_priority = 1;
  uint64_t streams = 0;
};
static_assert(sizeof(SnapshotHeader) == 88);

}  // namespace

void write_shard_snapshot(SnapshotSink& sink, const Table& table, const RateLimiter& limiter,
                          const DeliveryStreams& streams) {
  const Table::SnapshotShape shape = table.snapshot_shape();
  SnapshotHeader h;
  h.prioritized = shape.prioritized ? 1 : 0;
  h.capacity = shape.capacity;
  h.obs_dim = shape.obs_dim;
  h.action_dim = shape.action_dim;
  h.size = shape.position.size;
  h.next = shape.position.next;
  h.inserts = shape.position.inserts;
  h.limiter_inserts = limiter.inserts();
  h.limiter_samples = limiter.samples();
  h.max_priority = shape.max_priority;
  h.streams = streams.size();
  sink.write_value(h);
  streams.save(sink);
  table.save(sink);
}

void read_shard_snapshot(SnapshotSource& source, Table& table, RateLimiter& limiter, DeliveryStreams& streams,
                         const std::string& data_dir) {
  const auto h = source.read_value<SnapshotHeader>();
  if (h.magic != kSnapshotMagic || h.version != kSnapshotVersion) {
    throw std::runtime_error("replay snapshot in " + data_dir + " has an unknown format (magic/version)");
  }
  const Table::SnapshotShape shape{h.prioritized != 0, h.capacity, h.obs_dim, h.action_dim,
                                   {h.size, h.next, h.inserts}, h.max_priority};
  try {
    table.check_shape(shape);
  } catch (const std::runtime_error& e) {
    throw std::runtime_error("replay snapshot in " + data_dir + " " + e.what() +
                             ": use the same replay settings or another data directory");
  }
  streams.restore(source, h.streams);
  table.restore(source, shape);
  limiter.restore(h.limiter_inserts, h.limiter_samples);
}

}  // namespace polyak::replay
