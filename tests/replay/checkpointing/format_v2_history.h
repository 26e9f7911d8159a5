// A fixed history of requests to a durable shard, replayed through ShardServer::serve_one,
// which leaves a data directory in journal/snapshot format version 2. The fixtures in
// tests/data/replay/format_v2/ were written by this history with the code before replay/
// was split (commit c167ef4); format_v2_test.cpp checks that today's code writes the same
// bytes and recovers those files. Compiles against both versions of ShardServer: the
// caller gives the options (their selector field changed type).
#pragma once

#include <atomic>
#include <cstdint>
#include <string>
#include <vector>
#include <zmq.hpp>

#include <capnp/message.h>

#include "common/bus.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/shard_server.h"
#include "tests/replay/request_frames.h"

namespace polyak::replay::format_v2 {

constexpr int kObsDim = 3;
constexpr int kActionDim = 1;
constexpr int64_t kCapacity = 16;
constexpr uint32_t kActor = 2;
constexpr uint64_t kIncarnation = 77;
constexpr int kPerBatch = 3;

// Options but for the selector (prioritized) and the data directory.
template <class Options>
Options options(Options o, const std::string& dir, const std::string& endpoint) {
  o.endpoint = endpoint;
  o.capacity = kCapacity;
  o.obs_dim = kObsDim;
  o.action_dim = kActionDim;
  o.min_size = 1;
  o.samples_per_insert = 1.0;
  o.error_buffer = 1e6;
  o.max_insert_batch = 8;
  o.max_sample_batch = 8;
  o.data_dir = dir;
  o.sync = false;
  o.seed = 3;
  return o;
}

inline zmq::message_t insert(uint64_t sequence) {
  capnp::MallocMessageBuilder message;
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  const int n = kPerBatch, first = int(sequence) * kPerBatch;
  b.setActorId(kActor);
  b.setSequence(sequence);
  b.setCount(uint32_t(n));
  b.setObsDim(kObsDim);
  b.setActionDim(kActionDim);
  b.setWriterIncarnation(kIncarnation);
  auto obs = wire::floats(b.initObservations(uint32_t(n * kObsDim)));
  auto next = wire::floats(b.initNextObservations(uint32_t(n * kObsDim)));
  auto act = wire::floats(b.initActions(uint32_t(n * kActionDim)));
  auto rew = wire::floats(b.initRewards(uint32_t(n)));
  auto disc = wire::floats(b.initDiscounts(uint32_t(n)));
  auto term = b.initTerminated(uint32_t(n));
  auto trunc = b.initTruncated(uint32_t(n));
  for (int i = 0; i < n; ++i) {
    const int id = first + i;
    for (int j = 0; j < kObsDim; ++j) {
      obs[size_t(i * kObsDim + j)] = float(id) + 0.1f * float(j);
      next[size_t(i * kObsDim + j)] = float(id + 1) + 0.1f * float(j);
    }
    act[size_t(i)] = float(id % 11 - 5) / 5.0f;
    rew[size_t(i)] = float(id);
    disc[size_t(i)] = id % 4 == 3 ? 0.0f : 0.9f;
    term.set(uint32_t(i), id % 4 == 3);
    trunc.set(uint32_t(i), id % 5 == 4);
  }
  return bus::to_frame(message);
}

inline zmq::message_t hello() { return hello_frame(kActor, kIncarnation); }

inline zmq::message_t priorities(const std::vector<uint64_t>& keys, const std::vector<double>& values) {
  return priorities_frame(keys, values);
}

inline zmq::message_t sample(uint64_t request_id, uint32_t count) { return sample_frame(request_id, count); }

inline zmq::message_t peer() { return zmq::message_t(std::string("peer")); }

// Part 1 (a journal, no snapshot): hello; batches 0-3 (keys 0-11); priorities of keys 1, 4,
// 9; a sample of 4; batches 4-5 (keys 12-17: the ring of 16 wraps, evicting keys 0 and 1).
template <class Options>
void write_journal(zmq::context_t& context, const Options& o) {
  ShardServer server(context, o);
  server.serve_one(peer(), hello());
  for (uint64_t s = 0; s < 4; ++s) server.serve_one(peer(), insert(s));
  server.serve_one(peer(), priorities({1, 4, 9}, {2.5, 0.25, 6.0}));
  server.serve_one(peer(), sample(1, 4));
  for (uint64_t s = 4; s < 6; ++s) server.serve_one(peer(), insert(s));
}

// Part 2, on part 1's directory: a restart and a stop (the final snapshot), then another
// restart that journals batches 6-7 (keys 18-23) and priorities of keys 17 and 20.
template <class Options>
void write_snapshot_and_journal(zmq::context_t& context, const Options& o) {
  {
    ShardServer server(context, o);
    const std::atomic<bool> stop{true};
    server.run(stop);  // serves nothing; snapshots at the end
  }
  // Another endpoint: ZeroMQ releases an inproc name when its reaper has closed the
  // socket, which may be after the server above is gone (the bytes do not depend on it).
  Options again = o;
  again.endpoint += "-again";
  ShardServer server(context, again);
  for (uint64_t s = 6; s < 8; ++s) server.serve_one(peer(), insert(s));
  server.serve_one(peer(), priorities({17, 20}, {3.0, 0.5}));
}

}  // namespace polyak::replay::format_v2
