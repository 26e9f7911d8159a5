// Admission: requests the rate limiter holds back are parked and let through, oldest first
// per side, as the other side moves.
#include "replay/admission.h"

#include <gtest/gtest.h>

#include <capnp/message.h>

#include <memory>
#include <string>
#include <vector>

#include "polyak/proto/replay.capnp.h"

namespace polyak::replay {
namespace {

std::unique_ptr<bus::InboundMessage> insert_message(uint32_t count) {
  capnp::MallocMessageBuilder message;
  message.initRoot<proto::ReplayRequest>().initInsert().setCount(count);
  return std::make_unique<bus::InboundMessage>(bus::to_frame(message));
}

zmq::message_t identity(const std::string& name) { return zmq::message_t(name.data(), name.size()); }

PendingInsert insert(uint64_t sequence, uint32_t count, const std::string& from = "actor") {
  return {identity(from), insert_message(count), /*actor=*/0, sequence, count, now_seconds()};
}
PendingSample sample(uint64_t request_id, uint32_t count, const std::string& from = "learner", double since = now_seconds()) {
  return {identity(from), request_id, count, double(count), since};
}

// A table's size and what drain let through, in order: "i<sequence>" and "s<request id>".
struct Shard {
  int64_t stored = 0;
  std::vector<std::string> order;

  void drain(Admission& admission) {
    admission.drain([&] { return stored; },
                    [&](PendingInsert& p) {
                      admission.limiter().record_insert(p.count);
                      stored += p.count;
                      order.push_back("i" + std::to_string(p.sequence));
                    },
                    [&](PendingSample& p) {
                      admission.limiter().record_sample(p.cost);
                      order.push_back("s" + std::to_string(p.request_id));
                    });
  }
};

TEST(AdmissionTest, LetsParkedInsertsThroughInArrivalOrder) {
  // spi 1, min_size 4, buffer 4: max_diff 8, so two inserts of 4 pass and the third waits.
  Admission admission(RateLimiter(1.0, 4, 4.0), /*max_pending_inserts=*/16);
  Shard shard;
  for (uint64_t s = 0; s < 3; ++s) admission.park_insert(insert(s, 4));
  shard.drain(admission);
  EXPECT_EQ(shard.order, (std::vector<std::string>{"i0", "i1"}));
  EXPECT_EQ(admission.pending_inserts(), 1u);                      // i2: diff would be 12 > 8
}

TEST(AdmissionTest, ASampleParkedBelowMinSizeRunsOnceAnInsertIsStoredThenFreesTheNextInsert) {
  Admission admission(RateLimiter(1.0, 4, 4.0), 16);
  Shard shard;
  admission.park_sample(sample(/*request_id=*/10, 4));             // waits: nothing stored
  shard.drain(admission);
  EXPECT_TRUE(shard.order.empty());
  for (uint64_t s = 0; s < 3; ++s) admission.park_insert(insert(s, 4));
  shard.drain(admission);
  // i0, i1 (diff 8), then the sample (diff 4), which makes room for i2 (diff 8).
  EXPECT_EQ(shard.order, (std::vector<std::string>{"i0", "i1", "s10", "i2"}));
  EXPECT_EQ(admission.pending_inserts(), 0u);
  EXPECT_EQ(admission.pending_samples(), 0u);
}

TEST(AdmissionTest, SamplesWaitingOnTheRatioLeaveInTheirOrder) {
  Admission admission(RateLimiter(1.0, 4, 4.0), 16);                // min_diff 0
  Shard shard;
  admission.park_insert(insert(0, 4));                              // diff 4
  admission.park_sample(sample(1, 4));                              // diff 0
  admission.park_sample(sample(2, 1));                              // would make -1: waits
  admission.park_sample(sample(3, 1));
  shard.drain(admission);
  EXPECT_EQ(shard.order, (std::vector<std::string>{"i0", "s1"}));
  admission.park_insert(insert(1, 1));                              // diff 1: one sample of 1 fits
  shard.drain(admission);
  EXPECT_EQ(shard.order, (std::vector<std::string>{"i0", "s1", "i1", "s2"}));
  EXPECT_EQ(admission.pending_samples(), 1u);                       // s3 still waits
}

TEST(AdmissionTest, IsFullAtMaxPendingInsertsAndCountsTheirBytes) {
  Admission admission(RateLimiter(1.0, 1, 0.0), /*max_pending_inserts=*/2);  // max_diff 1: inserts of 4 wait
  Shard shard;
  admission.park_insert(insert(0, 4));
  EXPECT_FALSE(admission.full());
  admission.park_insert(insert(1, 4));
  EXPECT_TRUE(admission.full());
  EXPECT_GT(admission.pending_bytes(), 0u);
  shard.drain(admission);
  EXPECT_EQ(admission.pending_inserts(), 2u);                       // neither can go: (0 + 4) * 1 > 1
}

TEST(AdmissionTest, ARedirectedInsertIsAcknowledgedToTheNewSocket) {
  Admission admission(RateLimiter(1.0, 1, 0.0, RateLimit::kLearner), 4);  // inserts never wait
  admission.park_insert(insert(/*sequence=*/0, 4, "old-socket"));
  admission.redirect(/*actor=*/0, /*sequence=*/0, identity("new-socket"));  // resent from a new socket
  std::string acknowledged_to;
  admission.drain([] { return int64_t(0); },
                  [&](PendingInsert& p) { acknowledged_to = std::string(p.identity.data<char>(), p.identity.size()); },
                  [](PendingSample&) {});
  EXPECT_EQ(acknowledged_to, "new-socket");
}

// min_size 8 holds every sample back: these tests are about what may wait, not what goes.
RateLimiter holding_samples() { return RateLimiter(1.0, 8, 100.0); }

TEST(AdmissionTest, RefusesASampleOverItsPeersBoundWhileOtherPeersMayPark) {
  Admission admission(holding_samples(), 16, SampleBounds{/*per_peer=*/2, /*total=*/10, /*timeout_s=*/30});
  EXPECT_EQ(admission.sample_refusal(identity("flood")), Admission::SampleRefusal::kNone);
  admission.park_sample(sample(0, 4, "flood"));
  admission.park_sample(sample(1, 4, "flood"));
  EXPECT_EQ(admission.sample_refusal(identity("flood")), Admission::SampleRefusal::kPeer);    // 2 of 2 parked
  EXPECT_EQ(admission.sample_refusal(identity("learner")), Admission::SampleRefusal::kNone);  // another peer's own bound
  admission.park_sample(sample(2, 4, "learner"));
  EXPECT_EQ(admission.sample_peers(), 2u);
}

TEST(AdmissionTest, RefusesASampleOverTheTotalBoundFromAnyPeer) {
  Admission admission(holding_samples(), 16, SampleBounds{/*per_peer=*/2, /*total=*/3, /*timeout_s=*/30});
  admission.park_sample(sample(0, 4, "a"));
  admission.park_sample(sample(1, 4, "b"));
  admission.park_sample(sample(2, 4, "c"));
  EXPECT_EQ(admission.sample_refusal(identity("d")), Admission::SampleRefusal::kTotal);  // 3 of 3 parked
  EXPECT_EQ(admission.sample_refusal(identity("a")), Admission::SampleRefusal::kTotal);
}

TEST(AdmissionTest, APeersBoundFreesAsItsSamplesAreAnswered) {
  Admission admission(RateLimiter(1.0, 1, 100.0, RateLimit::kLearner), 16, SampleBounds{1, 10, 30});
  Shard shard;
  shard.stored = 4;                                                  // min_size 1 reached: samples go
  admission.park_sample(sample(0, 4, "learner"));
  EXPECT_EQ(admission.sample_refusal(identity("learner")), Admission::SampleRefusal::kPeer);
  shard.drain(admission);                                            // s0 answered
  EXPECT_EQ(shard.order, (std::vector<std::string>{"s0"}));
  EXPECT_EQ(admission.sample_refusal(identity("learner")), Admission::SampleRefusal::kNone);
  EXPECT_EQ(admission.sample_peers(), 0u);                           // no peer kept with none parked
}

TEST(AdmissionTest, DropsSamplesParkedPastTheTimeoutOldestFirst) {
  Admission admission(holding_samples(), 16, SampleBounds{4, 10, /*timeout_s=*/5});
  admission.park_sample(sample(0, 4, "gone", /*since=*/100.0));
  admission.park_sample(sample(1, 4, "gone", /*since=*/101.0));
  admission.park_sample(sample(2, 4, "learner", /*since=*/104.0));
  std::vector<uint64_t> expired;
  auto collect = [&](PendingSample& p) { expired.push_back(p.request_id); };
  EXPECT_EQ(admission.expire_samples(/*now=*/105.0, collect), 0u);   // none older than 5 s
  EXPECT_EQ(admission.expire_samples(/*now=*/106.5, collect), 2u);   // 6.5 and 5.5 s old
  EXPECT_EQ(expired, (std::vector<uint64_t>{0, 1}));
  EXPECT_EQ(admission.pending_samples(), 1u);                        // the learner's, 2.5 s old
  EXPECT_EQ(admission.sample_peers(), 1u);                           // "gone" forgotten
  EXPECT_EQ(admission.sample_refusal(identity("gone")), Admission::SampleRefusal::kNone);
}

TEST(AdmissionTest, ForgetsPeersThatCameAndWentOnceManyHave) {
  // total 2: the map of peers is swept of those with none parked once it holds 4.
  Admission admission(RateLimiter(1.0, 1, 100.0, RateLimit::kOff), 16, SampleBounds{1, 2, 30});
  Shard shard;
  shard.stored = 4;
  for (int peer = 0; peer < 100; ++peer) {           // 100 identities, one request each, answered
    admission.park_sample(sample(uint64_t(peer), 4, "peer-" + std::to_string(peer)));
    shard.drain(admission);
  }
  EXPECT_EQ(shard.order.size(), 100u);
  EXPECT_EQ(admission.sample_peers(), 0u);
  EXPECT_LE(admission.parked_sample_bytes(), 4u * 64);  // at most 2 * total peers remembered
}

}  // namespace
}  // namespace polyak::replay
