// Any bytes as a shard's reply to an actor's replay writer with three batches in flight:
// applied or dropped (and counted); never crashes. A dropped reply changes nothing, and
// every transition sent stays either in flight or acknowledged.
#include <array>
#include <cstdint>
#include <cstdlib>
#include <cstring>
#include <stdexcept>
#include <string>

#include <spdlog/spdlog.h>

#include "polyak/proto/replay.capnp.h"
#include "replay/writer.h"
#include "tests/fuzz/reply_sink.h"

namespace {

using polyak::replay::ReplayWriter;

constexpr int kSendBatch = 2, kInFlight = 3;

zmq::message_t welcome() {
  capnp::MallocMessageBuilder message;
  message.initRoot<polyak::proto::ReplayReply>().initWelcome().setActorId(1);
  return polyak::bus::to_frame(message);
}

struct Observed {
  int in_flight;
  uint64_t acknowledged, sent, previous, lost, resent;
  bool welcomed;
  bool operator==(const Observed&) const = default;
};
Observed observe(const ReplayWriter& w) {
  return {w.in_flight(), w.acknowledged_transitions(), w.sent_batches(), w.previous_transitions(),
          w.lost_batches(), w.resent_batches(), w.welcomed()};
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static polyak::test::ReplySink sink({"inproc://writer-fuzz-shard"});
  auto& context = sink.context;
  sink.drain();
  polyak::replay::WriterOptions o;
  o.endpoints = {"inproc://writer-fuzz-shard"};
  o.actor_id = 1;
  o.obs_dim = 3;
  o.action_dim = 1;
  o.send_batch = kSendBatch;
  o.max_in_flight = kInFlight;
  o.resend_after_s = 1000;
  ReplayWriter writer(context, o);
  // An odd number of words meets a writer still waiting for its welcome; an even number
  // one with batches 0, 1 and 2 in flight.
  const bool welcomed = (size / 8) % 2 == 0;
  if (welcomed) {
    writer.handle_reply(0, welcome());
    const std::array<float, 3> obs{0.1f, 0.2f, 0.3f};
    const float action = 0.5f;
    for (int i = 0; i < kSendBatch * kInFlight; ++i) writer.add({obs, {&action, 1}, 1.0f, 0.9f, obs, false, false});
    if (writer.in_flight() != kInFlight) std::abort();
  }
  const Observed before = observe(writer);
  const uint64_t rejected = writer.rejected_replies();
  try {
    writer.handle_reply(0, zmq::message_t(data, size));
  } catch (const std::runtime_error& e) {
    // Only a refusal of a batch in flight ends the writer.
    if (!welcomed || std::strstr(e.what(), "rejected insert") == nullptr) std::abort();
    return 0;
  }
  const Observed after = observe(writer);
  if (writer.rejected_replies() > rejected + 1) std::abort();
  if (writer.rejected_replies() == rejected + 1 && !(after == before)) std::abort();
  // Every transition sent is in flight or acknowledged, never both, never lost track of.
  if (after.acknowledged + uint64_t(kSendBatch) * uint64_t(after.in_flight) != (welcomed ? kSendBatch * kInFlight : 0)) {
    std::abort();
  }
  if (after.in_flight > kInFlight) std::abort();
  return 0;
}
