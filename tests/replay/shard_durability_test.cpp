// A shard's durable side on its own, without a server: what its journal records bring back
// at the next start (redone through the shard's own steps, or restored directly), what a
// snapshot brings back, and what it refuses.
#include "replay/shard_durability.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdint>
#include <memory>
#include <stdexcept>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/atomic_file.h"
#include "common/bus.h"
#include "common/wire.h"
#include "replay/delivery_streams.h"
#include "replay/rate_limiter.h"
#include "replay/table.h"
#include "tests/replay/numbered_transition.h"
#include "tests/replay/request_frames.h"
#include "tests/support/files.h"

namespace polyak::replay {
namespace {

using ::testing::ElementsAre;
using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

constexpr int kObsDim = NumberedTransition::kObsDim;
constexpr int kActionDim = NumberedTransition::kActionDim;
constexpr int64_t kCapacity = 16;
constexpr uint32_t kActor = 2;
constexpr uint64_t kIncarnation = 5;

// Batch `sequence` of kActor: transitions 10 * sequence, 10 * sequence + 1.
zmq::message_t insert_frame(uint64_t sequence) {
  constexpr int n = 2;
  capnp::MallocMessageBuilder message;
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(kActor);
  b.setSequence(sequence);
  b.setWriterIncarnation(kIncarnation);
  b.setCount(n);
  b.setObsDim(kObsDim);
  b.setActionDim(kActionDim);
  auto obs = wire::floats(b.initObservations(n * kObsDim));
  auto next = wire::floats(b.initNextObservations(n * kObsDim));
  auto act = wire::floats(b.initActions(n));
  auto rew = wire::floats(b.initRewards(n));
  auto disc = wire::floats(b.initDiscounts(n));
  auto term = b.initTerminated(n);
  b.initTruncated(n);
  for (int i = 0; i < n; ++i) {
    const NumberedTransition t(int(sequence) * 10 + i);
    std::ranges::copy(t.obs, obs.begin() + i * kObsDim);
    std::ranges::copy(t.next_obs, next.begin() + i * kObsDim);
    act[size_t(i)] = t.action;
    rew[size_t(i)] = t.reward;
    disc[size_t(i)] = t.discount;
    term.set(uint32_t(i), t.terminated);
  }
  return bus::to_frame(message);
}

std::span<const std::byte> bytes(const zmq::message_t& frame) {
  return {static_cast<const std::byte*>(frame.data()), frame.size()};
}

// What a shard's durable side works on, and what its Redo did, for one process lifetime.
struct Process {
  explicit Process(const std::string& dir)
      : table(kCapacity, kObsDim, kActionDim, make_selector(SelectorKind::kPrioritized, kCapacity, 0.6)),
        limiter(1.0, 1, 1e6),
        durability(DurabilityOptions{dir, false, 3600, SelectorKind::kPrioritized, 0}, table, limiter, streams,
                   ShardDurability::Redo{[this](proto::TransitionBatch::Reader b) { store(b); },
                                         [this](proto::PriorityUpdate::Reader u) { prioritize(u); }}) {}

  // What the server does with an insert it stores (ShardServer::store, shortened).
  void store(proto::TransitionBatch::Reader batch) {
    const auto rew = wire::floats(batch.getRewards());
    for (uint32_t i = 0; i < batch.getCount(); ++i) table.insert(NumberedTransition(int(rew[i])).view());
    limiter.record_insert(batch.getCount());
    streams.stored(batch.getActorId(), batch.getSequence(), batch.getWriterIncarnation(), batch.getCount());
    redone_inserts.push_back(batch.getSequence());
  }
  void prioritize(proto::PriorityUpdate::Reader update) {
    for (uint32_t i = 0; i < update.getKeys().size(); ++i) {
      table.selector().set_priority(table.slot_of(update.getKeys()[i]), update.getPriorities()[i]);
    }
    ++redone_updates;
  }
  // A live insert: stored, then journaled (as ShardServer::drain_pending does).
  void insert(uint64_t sequence) {
    const zmq::message_t frame = insert_frame(sequence);
    bus::InboundMessage message(zmq::message_t(frame.data(), frame.size()));
    store(message.root<proto::ReplayRequest>().getInsert());
    durability.record_insert(bytes(frame));
  }

  Table table;
  RateLimiter limiter;
  DeliveryStreams streams;
  std::vector<uint64_t> redone_inserts;  // sequences given to store, live ones included
  int redone_updates = 0;
  ShardDurability durability;  // last: it restores into the members above
};

TEST(ShardDurabilityTest, WritesTheTablesShapeAndTheSelectorToSettings) {
  TempDir dir;
  Process first(dir.path().string());
  EXPECT_EQ(read_file((dir.path() / "SETTINGS").string()),
            "capacity 16\nobs_dim 3\naction_dim 1\nselector prioritized\n");
}

TEST(ShardDurabilityTest, RedoesJournaledInsertsAndPriorityUpdatesAtTheNextStart) {
  TempDir dir;
  {
    Process first(dir.path().string());
    first.insert(0);
    first.insert(1);
    first.durability.record_priorities(bytes(priorities_frame({1}, {4.0})));
    first.durability.commit();
  }
  Process second(dir.path().string());
  EXPECT_THAT(second.redone_inserts, ElementsAre(0u, 1u));  // in journal order
  EXPECT_EQ(second.redone_updates, 1);
  EXPECT_EQ(second.table.size(), 4);
  EXPECT_EQ(second.table.selector().priority(second.table.slot_of(1)), 4.0);
  EXPECT_TRUE(second.streams.stored_before(kActor, 1));
}

TEST(ShardDurabilityTest, RestoresTheLimitersSamplesFromTheLastSamplesRecord) {
  TempDir dir;
  {
    Process first(dir.path().string());
    first.insert(0);
    first.limiter.record_sample(1.5);
    first.durability.commit();
    first.limiter.record_sample(2.0);
    first.durability.commit();
  }
  Process second(dir.path().string());
  EXPECT_EQ(second.limiter.samples(), 3.5);
  EXPECT_EQ(second.limiter.inserts(), 2);  // the redone insert's
}

TEST(ShardDurabilityTest, JournalsTheSamplesOnlyWhenTheLimiterSampledSinceTheLastCommit) {
  TempDir dir;
  Process first(dir.path().string());
  first.durability.commit();
  EXPECT_EQ(first.durability.journal().counters().records, 0u);  // nothing sampled yet
  first.limiter.record_sample(1.0);
  first.durability.commit();
  EXPECT_EQ(first.durability.journal().counters().records, 1u);  // the samples record
  first.durability.commit();
  EXPECT_EQ(first.durability.journal().counters().records, 1u);  // unchanged: none added
}

TEST(ShardDurabilityTest, CommitsAHelloAtOnceAndRestoresItsStream) {
  TempDir dir;
  {
    Process first(dir.path().string());
    first.durability.record_hello(bytes(hello_frame(kActor, kIncarnation)));
    EXPECT_EQ(first.durability.journal().commits(), 1u);  // before any commit() call
  }
  Process second(dir.path().string());
  ASSERT_NE(second.streams.find(kActor), nullptr);
  EXPECT_EQ(second.streams.find(kActor)->incarnation, kIncarnation);
}

TEST(ShardDurabilityTest, AFinalSnapshotIsRestoredWithoutRedoingAnything) {
  TempDir dir;
  {
    Process first(dir.path().string());
    first.insert(0);
    first.limiter.record_sample(1.0);
    first.durability.commit();
    first.durability.final_snapshot();
    EXPECT_EQ(first.durability.snapshots(), 1u);
  }
  Process second(dir.path().string());
  EXPECT_TRUE(second.redone_inserts.empty());
  EXPECT_EQ(second.table.size(), 2);
  EXPECT_EQ(second.table.at(1).reward, 1.0f);
  EXPECT_EQ(second.limiter.samples(), 1.0);
  EXPECT_TRUE(second.streams.stored_before(kActor, 0));
}

TEST(ShardDurabilityTest, RefusesARecordHoldingAnotherRequestThanItsType) {
  TempDir dir;
  {
    Process first(dir.path().string());
    first.durability.record_insert(bytes(hello_frame(kActor, kIncarnation)));
    first.durability.commit();
  }
  EXPECT_THAT([&] { Process second(dir.path().string()); },
              ThrowsMessage<std::runtime_error>(HasSubstr("journal record of type 1 holds another request")));
}

}  // namespace
}  // namespace polyak::replay
