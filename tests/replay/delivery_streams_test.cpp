// The shard's delivery streams: per actor, sequence numbers, the owning incarnation, and
// what a batch with a given sequence is (next, duplicate, parked, gap, foreign).
#include "replay/delivery_streams.h"

#include <gtest/gtest.h>

#include "replay/checkpointing/journal.h"
#include "tests/support/files.h"

namespace polyak::replay {
namespace {

using Verdict = DeliveryStreams::Verdict;

constexpr uint32_t kActor = 7;
constexpr uint64_t kWriter = 1001;     // an actor process's incarnation
constexpr uint64_t kSuccessor = 2002;  // the process that replaced it

TEST(DeliveryStreamsTest, ANewStreamExpectsSequenceZero) {
  DeliveryStreams streams;
  EXPECT_EQ(streams.classify(kActor, 0, kWriter).verdict, Verdict::kNext);
  const auto gap = streams.classify(kActor, 1, kWriter);
  EXPECT_EQ(gap.verdict, Verdict::kGap);
  EXPECT_EQ(gap.expected, 0u);                                        // resend from 0
}

TEST(DeliveryStreamsTest, AnAcceptedBatchIsAParkedDuplicateUntilStoredThenAStoredOne) {
  DeliveryStreams streams;
  ASSERT_EQ(streams.classify(kActor, 0, kWriter).verdict, Verdict::kNext);
  streams.accept(kActor);                                             // parked: accepted 1, stored 0
  EXPECT_EQ(streams.classify(kActor, 0, kWriter).verdict, Verdict::kParked);
  EXPECT_EQ(streams.classify(kActor, 1, kWriter).verdict, Verdict::kNext);
  streams.stored(kActor, 0, kWriter, /*count=*/4);                   // stored 1
  EXPECT_EQ(streams.classify(kActor, 0, kWriter).verdict, Verdict::kStoredBefore);
  EXPECT_EQ(streams.find(kActor)->transitions, 4u);
}

TEST(DeliveryStreamsTest, AGapAsksForTheNextAcceptedSequence) {
  DeliveryStreams streams;
  streams.classify(kActor, 0, kWriter);
  streams.accept(kActor);
  streams.classify(kActor, 1, kWriter);
  streams.accept(kActor);                                             // accepted 2
  const auto d = streams.classify(kActor, 5, kWriter);
  EXPECT_EQ(d.verdict, Verdict::kGap);
  EXPECT_EQ(d.expected, 2u);                                          // 2, 3, 4 never arrived
}

TEST(DeliveryStreamsTest, AnotherIncarnationIsRefusedOnceTheStreamHasAnOwner) {
  DeliveryStreams streams;
  streams.classify(kActor, 0, kWriter);                               // kWriter owns the stream
  const auto d = streams.classify(kActor, 0, kSuccessor);
  EXPECT_EQ(d.verdict, Verdict::kForeign);
  EXPECT_EQ(d.owner, kWriter);
  EXPECT_EQ(streams.classify(kActor + 1, 0, kSuccessor).verdict, Verdict::kNext);  // other actors' streams are theirs
}

TEST(DeliveryStreamsTest, AStreamBelongsToTheFirstClientThatSpeaksForIt) {
  DeliveryStreams streams;
  EXPECT_TRUE(streams.claim(kActor, "key-a"));        // unclaimed: now key-a's
  EXPECT_TRUE(streams.claim(kActor, "key-a"));        // key-a again (a restarted actor, same key)
  EXPECT_FALSE(streams.claim(kActor, "key-b"));       // another client: refused
  EXPECT_FALSE(streams.claim(kActor, ""));            // an unauthenticated one too
  EXPECT_TRUE(streams.claim(kActor + 1, "key-b"));    // other actors' streams are free to claim
  EXPECT_TRUE(streams.claim(kActor, "key-a"));        // a refusal changes nothing
}

TEST(DeliveryStreamsTest, AHelloHandsTheStreamOverAndSaysWhereItStands) {
  DeliveryStreams streams;
  streams.classify(kActor, 0, kWriter);
  streams.accept(kActor);
  streams.stored(kActor, 0, kWriter, 3);
  streams.classify(kActor, 1, kWriter);
  streams.accept(kActor);                                             // batch 1 parked
  const auto welcome = streams.hello(kActor, kSuccessor);
  EXPECT_EQ(welcome.next_sequence, 2u);                               // the successor continues at 2
  EXPECT_EQ(welcome.transitions, 3u);                                 // batch 0's three
  EXPECT_EQ(streams.classify(kActor, 2, kWriter).verdict, Verdict::kForeign);  // the predecessor's in flight
  EXPECT_EQ(streams.classify(kActor, 2, kSuccessor).verdict, Verdict::kNext);
}

TEST(DeliveryStreamsTest, APredecessorsParkedBatchStoredAfterTheHelloKeepsTheSuccessor) {
  DeliveryStreams streams;
  streams.classify(kActor, 0, kWriter);
  streams.accept(kActor);                                             // parked
  streams.hello(kActor, kSuccessor);
  streams.stored(kActor, 0, kWriter, 2);                              // the parked batch is stored now
  EXPECT_EQ(streams.find(kActor)->incarnation, kSuccessor);
}

TEST(DeliveryStreamsTest, ASnapshotRestoresStoredPositionsAndForgetsParkedBatches) {
  TempDir dir;
  DeliveryStreams streams;
  streams.classify(kActor, 0, kWriter);
  streams.accept(kActor);
  streams.stored(kActor, 0, kWriter, 5);                              // stored 1
  streams.classify(kActor, 1, kWriter);
  streams.accept(kActor);                                             // accepted 2: parked, not stored
  {
    Journal journal(dir.path().string(), /*sync=*/false);
    journal.snapshot_now(journal.rotate(), [&](SnapshotSink& sink) { streams.save(sink); });
  }
  DeliveryStreams restored;
  Journal::recover(
      dir.path().string(), [&](SnapshotSource& source) { restored.restore(source, streams.size()); },
      [](uint32_t, std::span<const std::byte>) {});
  ASSERT_NE(restored.find(kActor), nullptr);
  EXPECT_EQ(restored.find(kActor)->stored, 1u);
  EXPECT_EQ(restored.find(kActor)->accepted, 1u);                     // batch 1 must come again
  EXPECT_EQ(restored.find(kActor)->incarnation, kWriter);
  EXPECT_EQ(restored.find(kActor)->transitions, 5u);
  EXPECT_EQ(restored.hello(kActor, kSuccessor).next_sequence, 1u);
}

}  // namespace
}  // namespace polyak::replay
