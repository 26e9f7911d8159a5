#include "replay/delivery_streams.h"

#include <algorithm>
#include <stdexcept>

#include "replay/checkpointing/snapshot.h"

namespace polyak::replay {
namespace {

// A stream in a snapshot (format version 2 of the shard's snapshot).
struct StreamRecord {
  uint32_t actor = 0;
  uint32_t pad = 0;
  uint64_t stored = 0;
  uint64_t incarnation = 0;
  uint64_t transitions = 0;
};
static_assert(sizeof(StreamRecord) == 32);

}  // namespace

DeliveryStreams::Decision DeliveryStreams::classify(uint32_t actor, uint64_t sequence, uint64_t incarnation) {
  Stream& stream = streams_[actor];
  if (stream.incarnation != 0 && incarnation != stream.incarnation) {
    // A predecessor's batch still in flight after its successor said hello (or a second
    // process using the same actor id): refused, so the streams cannot interleave.
    return {Verdict::kForeign, 0, stream.incarnation};
  }
  stream.incarnation = incarnation;
  if (sequence < stream.stored) return {Verdict::kStoredBefore};
  if (sequence < stream.accepted) return {Verdict::kParked};
  if (sequence > stream.accepted) return {Verdict::kGap, stream.accepted};
  return {Verdict::kNext};
}

void DeliveryStreams::stored(uint32_t actor, uint64_t sequence, uint64_t incarnation, uint32_t count) {
  Stream& stream = streams_[actor];
  if (stream.incarnation == 0) stream.incarnation = incarnation;
  stream.stored = sequence + 1;
  stream.transitions += count;
  stream.accepted = std::max(stream.accepted, stream.stored);
}

DeliveryStreams::Welcome DeliveryStreams::hello(uint32_t actor, uint64_t incarnation) {
  const auto [it, added] = streams_.try_emplace(actor);
  Stream& stream = it->second;
  const bool changed = added || stream.incarnation != incarnation;
  stream.incarnation = incarnation;
  return {stream.accepted, stream.transitions, changed};
}

bool DeliveryStreams::claim(uint32_t actor, std::string_view client) {
  const auto it = owners_.find(actor);
  if (it == owners_.end()) {
    owners_.emplace(actor, std::string(client));
    return true;
  }
  return it->second == client;
}

const DeliveryStreams::Stream* DeliveryStreams::find(uint32_t actor) const {
  const auto it = streams_.find(actor);
  return it == streams_.end() ? nullptr : &it->second;
}

void DeliveryStreams::save(SnapshotSink& sink) const {
  for (const auto& [actor, stream] : streams_) {
    sink.write_value(StreamRecord{actor, 0, stream.stored, stream.incarnation, stream.transitions});
  }
}

void DeliveryStreams::restore(SnapshotSource& source, uint64_t count) {
  if (count > (uint64_t(1) << 24)) throw std::runtime_error("replay snapshot lists too many actor streams");
  for (uint64_t i = 0; i < count; ++i) {
    const auto r = source.read_value<StreamRecord>();
    streams_[r.actor] = {r.stored, r.stored, r.incarnation, r.transitions};
  }
}

}  // namespace polyak::replay
