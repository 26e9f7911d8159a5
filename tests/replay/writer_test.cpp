// The replay writer's reply decoder against hostile replies from a scripted shard: each is
// dropped naming the problem and counted, the writer's batches stay as they were, and a
// valid reply afterwards is still taken.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <array>
#include <chrono>
#include <functional>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/writer.h"
#include "tests/replay/scripted_shard.h"
#include "tests/support/hostile_frames.h"

namespace polyak::replay {
namespace {

using ::testing::HasSubstr;
using test::frame_of;

constexpr uint32_t kActor = 1;

std::string welcome(uint32_t actor, uint64_t next_sequence, uint64_t transitions) {
  return reply_frame([&](auto r) {
    auto w = r.initWelcome();
    w.setActorId(actor);
    w.setNextSequence(next_sequence);
    w.setTransitions(transitions);
  });
}
std::string ack(uint32_t actor, uint64_t sequence) {
  return reply_frame([&](auto r) {
    auto a = r.initInsertAck();
    a.setActorId(actor);
    a.setSequence(sequence);
    a.setShardInserts(2 * (sequence + 1));
  });
}
std::string resend(uint32_t actor, uint64_t from) {
  return reply_frame([&](auto r) {
    auto s = r.initResend();
    s.setActorId(actor);
    s.setFromSequence(from);
  });
}
std::string error(const std::string& kind, uint32_t actor, uint64_t sequence, const std::string& reason) {
  return reply_frame([&](auto r) {
    auto e = r.initError();
    e.setRequestKind(kind);
    e.setActorId(actor);
    e.setSequence(sequence);
    e.setReason(reason);
  });
}

struct Hostile {
  std::string name;
  std::string bytes;
};

// Replies to a writer of actor 1 with batches 0, 1 and 2 in flight. (Its replies carry no
// arrays or floats: wrong shapes and NaN are the sampler's concern.)
std::vector<Hostile> hostile_replies() {
  return {
      {"garbage bytes", test::garbage()},
      {"a 5-byte frame", "12345"},
      {"an empty frame", ""},
      {"a truncated acknowledgement", test::truncated(ack(kActor, 1), 3)},
      {"a pointer cycle", test::pointer_cycle(0)},
      {"a reason claiming 2^29 bytes", test::claim_huge_list(error("insert", kActor, 1, std::string(37, 'x')), 2, 38)},
      {"an acknowledgement for another actor", ack(2, 1)},
      {"an acknowledgement of a batch never sent", ack(kActor, 3)},
      {"a resend request for another actor", resend(0, 1)},
      {"a resend from a batch never sent", resend(kActor, 4)},
      {"a welcome for another actor", welcome(2, 0, 0)},
      {"a welcome claiming transitions but no batch", welcome(kActor, 0, 5)},
      {"an error about no batch in flight", error("insert", kActor, 7, "whatever")},
      {"an error about another kind of request", error("unknown", 0, 0, "malformed Cap'n Proto message")},
      {"a sample reply (another union member)", reply_frame([](auto r) { r.initSample().setRequestId(1); })},
      {"an unknown union member", test::with_discriminant(ack(kActor, 1), 9)},
  };
}

// What each hostile reply must be dropped for, in the order above.
const std::vector<std::string> kProblems = {
    "invalid Cap'n Proto framing",
    "5 bytes is not a whole number of 8-byte words",
    "empty frame",
    "invalid Cap'n Proto framing",
    "acknowledgement for actor 0; this writer is actor 1",
    "malformed Cap'n Proto message",
    "acknowledgement for actor 2; this writer is actor 1",
    "acknowledgement of batch 3, never sent (next is 3)",
    "resend request for actor 0",
    "resend request from batch 4, never sent (next is 3)",
    "welcome for actor 2",
    "welcome with 5 transitions stored but no batch",
    "error reply about no batch in flight (insert request, sequence 7): whatever",
    "error reply about no batch in flight (unknown request, sequence 0)",
    "unexpected reply kind 1",
    "unexpected reply kind 9",
};

class WriterRepliesTest : public ::testing::Test {
 protected:
  // A writer of actor 1 to the scripted shard, two transitions per batch.
  WriterOptions options(double resend_after_s) const {
    WriterOptions o;
    o.endpoints = {endpoint_};
    o.actor_id = kActor;
    o.obs_dim = 3;
    o.action_dim = 1;
    o.send_batch = 2;
    o.resend_after_s = resend_after_s;
    return o;
  }
  // A welcomed writer of actor 1 with batches 0, 1 and 2 (two transitions each) in flight.
  void SetUp() override {
    WriterOptions o = options(/*resend_after_s=*/60);
    o.max_in_flight = 3;
    writer_.emplace(context_, o);
    ASSERT_TRUE(shard_.receive());  // the hello
    shard_.reply(welcome(kActor, 0, 0));
    wait_for([&] { return writer_->welcomed(); });
    const std::array<float, 3> obs{0.1f, 0.2f, 0.3f};
    const float action = 0.5f;
    for (int i = 0; i < 6; ++i) writer_->add({obs, {&action, 1}, -1.0f, 0.98f, obs, false, false});
    for (int i = 0; i < 3; ++i) ASSERT_TRUE(shard_.receive());  // the inserts
    ASSERT_EQ(writer_->in_flight(), 3);
  }
  // Lets the writer collect replies until `done` (or 2 s).
  void wait_for(const std::function<bool()>& done) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(2);
    while (!done() && std::chrono::steady_clock::now() < deadline) writer_->wait(10);
  }

  zmq::context_t context_{1};
  std::string endpoint_ = "inproc://writer-replies-test";
  ScriptedShard shard_{context_, endpoint_};
  std::optional<ReplayWriter> writer_;
};

TEST_F(WriterRepliesTest, DropsEveryHostileReplyNamingTheProblemAndKeepsItsBatches) {
  const auto hostile = hostile_replies();
  ASSERT_EQ(hostile.size(), kProblems.size());
  uint64_t rejected = 0;
  for (size_t i = 0; i < hostile.size(); ++i) {
    SCOPED_TRACE(hostile[i].name);
    const ReplyOutcome outcome = writer_->handle_reply(0, frame_of(hostile[i].bytes));
    EXPECT_FALSE(outcome.was_taken());
    EXPECT_THAT(outcome.reason, HasSubstr(kProblems[i]));
    EXPECT_EQ(writer_->rejected_replies(), ++rejected);  // one more dropped each time
    EXPECT_EQ(writer_->in_flight(), 3);                   // batches 0, 1, 2 still kept
    EXPECT_EQ(writer_->acknowledged_transitions(), 0u);
    EXPECT_EQ(writer_->sent_batches(), 3u);
    EXPECT_EQ(writer_->resent_batches(), 0u);
    EXPECT_EQ(writer_->lost_batches(), 0u);
    EXPECT_EQ(writer_->previous_transitions(), 0u);
  }
  // A valid acknowledgement is still taken.
  EXPECT_TRUE(writer_->handle_reply(0, frame_of(ack(kActor, 1))).was_taken());
  EXPECT_EQ(writer_->in_flight(), 2);                     // batches 0 and 2
  EXPECT_EQ(writer_->acknowledged_transitions(), 2u);     // batch 1's two
}

TEST_F(WriterRepliesTest, KeepsWaitingOnItsShardThroughHostileReplies) {
  // The same replies through the socket, as wait() receives them: none escapes it.
  const auto hostile = hostile_replies();
  for (const Hostile& h : hostile) shard_.reply(h.bytes);
  wait_for([&] { return writer_->rejected_replies() == hostile.size(); });
  EXPECT_EQ(writer_->rejected_replies(), hostile.size());
  EXPECT_EQ(writer_->in_flight(), 3);
  shard_.reply(ack(kActor, 0));
  wait_for([&] { return writer_->in_flight() == 2; });
  EXPECT_EQ(writer_->acknowledged_transitions(), 2u);
}

TEST_F(WriterRepliesTest, EndsOnlyWhenTheShardRefusesABatchInFlight) {
  try {
    writer_->handle_reply(0, frame_of(error("insert", kActor, 2, "insert rejected: obsDim 2 does not match")));
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("rejected insert 2: insert rejected: obsDim 2 does not match"));
  }
}

TEST_F(WriterRepliesTest, DroppedRepliesDoNotCountAsHearingFromTheShard) {
  // Garbage arriving all the time must not hide a shard that stopped acknowledging: the
  // batches in flight are resent after resend_after_s all the same.
  writer_.reset();
  writer_.emplace(context_, options(/*resend_after_s=*/0.2));
  ASSERT_TRUE(shard_.receive());
  shard_.reply(welcome(kActor, 0, 0));
  wait_for([&] { return writer_->welcomed(); });
  const std::array<float, 3> obs{0.1f, 0.2f, 0.3f};
  const float action = 0.5f;
  for (int i = 0; i < 2; ++i) writer_->add({obs, {&action, 1}, -1.0f, 0.98f, obs, false, false});
  ASSERT_TRUE(shard_.receive());
  const auto until = std::chrono::steady_clock::now() + std::chrono::milliseconds(500);
  while (std::chrono::steady_clock::now() < until) {
    shard_.reply(test::garbage());
    writer_->wait(20);
  }
  EXPECT_GE(writer_->resent_batches(), 1u);
  EXPECT_TRUE(shard_.receive(100));  // the resent batch
}

}  // namespace
}  // namespace polyak::replay
