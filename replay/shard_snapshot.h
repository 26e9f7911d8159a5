// What a shard's snapshot holds, and in which order: the content of snapshot-<N>.bin
// (replay/checkpointing/snapshot.h adds the trailer and writes it from a forked child).
//
// Format version 3, little-endian (version 2, without the frame layout, is still read):
//   header   magic "PLYAKPS1", version, the table's shape and position, the rate
//            limiter's counters, the selector's max priority, the number of streams,
//            then (version 3) the frame layout and the frames inserted
//   streams  DeliveryStreams::save: one record per actor stream
//   table    Table::save: the stored transitions, then (prioritized) their priorities
// Each component writes and reads its own section; this file owns the header that binds
// them.
#pragma once

#include <string>

namespace polyak::replay {

class DeliveryStreams;
class RateLimiter;
class SnapshotSink;
class SnapshotSource;
class Table;

// Runs in the snapshot child: allocates nothing; throws what the sink throws.
void write_shard_snapshot(SnapshotSink& sink, const Table& table, const RateLimiter& limiter,
                          const DeliveryStreams& streams);
// Restores all three from a snapshot. Throws std::runtime_error naming `data_dir` for an
// unknown format or a snapshot of another shape than `table`, and what the components
// throw for corrupt sections.
void read_shard_snapshot(SnapshotSource& source, Table& table, RateLimiter& limiter, DeliveryStreams& streams,
                         const std::string& data_dir);

}  // namespace polyak::replay
