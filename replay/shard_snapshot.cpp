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
constexpr uint32_t kSnapshotVersion = 3;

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

// Version 3 adds, right after the header, the table's frame layout and frames inserted
// (all 0 for float observations); version 2 snapshots have none and are still read.
struct FrameHeader {
  int32_t frame_bytes = 0;
  int32_t stack = 1;
  int64_t frame_capacity = 0;
  uint64_t frames = 0;
};
static_assert(sizeof(FrameHeader) == 24);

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
  sink.write_value(FrameHeader{shape.frames.frame_bytes, shape.frames.stack, shape.frames.frame_capacity,
                               shape.position.frames});
  streams.save(sink);
  table.save(sink);
}

void read_shard_snapshot(SnapshotSource& source, Table& table, RateLimiter& limiter, DeliveryStreams& streams,
                         const std::string& data_dir) {
  const auto h = source.read_value<SnapshotHeader>();
  if (h.magic != kSnapshotMagic || (h.version != 2 && h.version != kSnapshotVersion)) {
    throw std::runtime_error("replay snapshot in " + data_dir + " has an unknown format (magic/version)");
  }
  const auto f = h.version == 2 ? FrameHeader{} : source.read_value<FrameHeader>();
  const Table::SnapshotShape shape{h.prioritized != 0,
                                   h.capacity,
                                   h.obs_dim,
                                   h.action_dim,
                                   {h.size, h.next, h.inserts, f.frames},
                                   h.max_priority,
                                   {f.frame_bytes, f.stack, f.frame_capacity}};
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
