// Test helpers: replay requests other than inserts, built as the frames a client sends.
#pragma once

#include <cstdint>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {

inline zmq::message_t sample_frame(uint64_t request_id, uint32_t batch_size) {
  capnp::MallocMessageBuilder message;
  auto s = message.initRoot<proto::ReplayRequest>().initSample();
  s.setRequestId(request_id);
  s.setBatchSize(batch_size);
  return bus::to_frame(message);
}

inline zmq::message_t stats_frame() {
  capnp::MallocMessageBuilder message;
  message.initRoot<proto::ReplayRequest>().setStats();
  return bus::to_frame(message);
}

inline zmq::message_t priorities_frame(const std::vector<uint64_t>& keys, const std::vector<double>& priorities) {
  capnp::MallocMessageBuilder message;
  auto u = message.initRoot<proto::ReplayRequest>().initUpdatePriorities();
  auto k = u.initKeys(uint32_t(keys.size()));
  for (size_t i = 0; i < keys.size(); ++i) k.set(uint32_t(i), keys[i]);
  auto p = u.initPriorities(uint32_t(priorities.size()));
  for (size_t i = 0; i < priorities.size(); ++i) p.set(uint32_t(i), priorities[i]);
  return bus::to_frame(message);
}

inline zmq::message_t hello_frame(uint32_t actor, uint64_t incarnation) {
  capnp::MallocMessageBuilder message;
  auto h = message.initRoot<proto::ReplayRequest>().initHello();
  h.setActorId(actor);
  h.setWriterIncarnation(incarnation);
  return bus::to_frame(message);
}

// An insert of one transition (zeros, reward `reward`) for `actor`'s stream.
inline zmq::message_t insert_frame(uint32_t actor, uint64_t sequence, uint64_t incarnation, uint32_t obs_dim,
                                   uint32_t action_dim, float reward = 0) {
  capnp::MallocMessageBuilder message;
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(actor);
  b.setSequence(sequence);
  b.setWriterIncarnation(incarnation);
  b.setCount(1);
  b.setObsDim(obs_dim);
  b.setActionDim(action_dim);
  b.initObservations(obs_dim);
  b.initNextObservations(obs_dim);
  b.initActions(action_dim);
  b.initRewards(1).set(0, reward);
  b.initDiscounts(1).set(0, 0.99f);
  b.initTerminated(1);
  b.initTruncated(1);
  return bus::to_frame(message);
}

}  // namespace polyak::replay
