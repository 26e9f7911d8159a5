// The replay sampler's reply decoder against hostile replies from a scripted shard: each is
// dropped naming the problem, the sampler's counters stay as they were, a dropped answer
// to a waiting request is asked again, and a valid reply afterwards still makes a batch.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <limits>
#include <optional>
#include <stdexcept>
#include <string>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/sampler.h"
#include "tests/replay/scripted_shard.h"
#include "tests/support/hostile_frames.h"

namespace polyak::replay {
namespace {

using ::testing::HasSubstr;
using test::frame_of;

constexpr int kObsDim = 3, kActionDim = 1, kBatch = 4;

// A valid answer to sample request `id`: kBatch transitions (observation i is i / 10),
// from a shard of 10 items (20 inserted), changed by `spoil`.
std::string sample_reply(uint64_t id, const std::function<void(proto::SampleReply::Builder)>& spoil = {}) {
  return reply_frame([&](auto r) {
    auto s = r.initSample();
    s.setRequestId(id);
    s.setShardInserts(20);
    s.setShardSize(10);
    s.setShardMass(10);
    s.setMinWeight(1);
    s.setIncarnation(5);
    auto b = s.initBatch();
    b.setCount(kBatch);
    b.setObsDim(kObsDim);
    b.setActionDim(kActionDim);
    auto obs = b.initObservations(kBatch * kObsDim), next = b.initNextObservations(kBatch * kObsDim);
    for (unsigned i = 0; i < obs.size(); ++i) {
      obs.set(i, float(i) / 10);
      next.set(i, float(i) / 10 + 1);
    }
    auto actions = b.initActions(kBatch * kActionDim);
    auto rewards = b.initRewards(kBatch), discounts = b.initDiscounts(kBatch);
    auto keys = s.initKeys(kBatch);
    auto probabilities = s.initProbabilities(kBatch);
    for (unsigned i = 0; i < kBatch; ++i) {
      actions.set(i, 0.5f);
      rewards.set(i, -float(i));
      discounts.set(i, 0.98f);
      keys.set(i, 10 + i);
      probabilities.set(i, 0.1);
    }
    b.initTerminated(kBatch);
    b.initTruncated(kBatch);
    if (spoil) spoil(s);
  });
}
std::string stats_reply(uint64_t inserts, uint64_t size, double mass, double sample_credit = 0) {
  return reply_frame([&](auto r) {
    auto s = r.initStats();
    s.setInserts(inserts);
    s.setSize(size);
    s.setCapacity(100);
    s.setMass(mass);
    s.setIncarnation(5);
    s.setSampleCredit(sample_credit);
  });
}
std::string error_reply(const std::string& kind, uint64_t request_id) {
  return reply_frame([&](auto r) {
    auto e = r.initError();
    e.setRequestKind(kind);
    e.setRequestId(request_id);
    e.setReason("batchSize 4 not allowed");
  });
}

struct Hostile {
  std::string name;
  std::string bytes;
  std::string problem;  // what the drop must name
  bool asks_again;      // it answered the waiting request, which is then asked again
};

// Replies to a sampler whose oldest batch waits for request `id` (kBatch draws).
std::vector<Hostile> hostile_replies(uint64_t id) {
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  auto spoiled = [&](std::function<void(proto::SampleReply::Builder)> spoil) { return sample_reply(id, spoil); };
  return {
      {"garbage bytes", test::garbage(), "invalid Cap'n Proto framing", false},
      {"a 5-byte frame", "12345", "5 bytes is not a whole number of 8-byte words", false},
      {"an empty frame", "", "empty frame", false},
      {"a truncated sample", test::truncated(sample_reply(id), 9), "invalid Cap'n Proto framing", false},
      {"a pointer cycle", test::pointer_cycle(1 | (uint64_t(1000) << 16)), "request id 65536001, never sent", false},
      {"observations claiming 2^29 values", test::claim_huge_list(sample_reply(id), 4, kBatch * kObsDim),
       "malformed Cap'n Proto message", true},
      {"fewer transitions than asked", spoiled([](auto s) { s.getBatch().setCount(3); }), "3 transitions; 4 were asked", true},
      {"other observation dims", spoiled([](auto s) { s.getBatch().setObsDim(2); }), "obsDim 2 does not match", true},
      {"keys missing", spoiled([](auto s) { s.initKeys(0); }), "0 keys and 4 probabilities for 4 transitions", true},
      {"NaN in observations", spoiled([=](auto s) { wire::floats(s.getBatch().getObservations())[1] = nan; }),
       "observations[1] is not finite", true},
      {"Inf in rewards", spoiled([=](auto s) { wire::floats(s.getBatch().getRewards())[2] = inf; }),
       "rewards[2] is not finite", true},
      {"an action outside [-1, 1]", spoiled([](auto s) { wire::floats(s.getBatch().getActions())[0] = 1.5f; }),
       "actions[0] = 1.5", true},
      {"a probability of 0", spoiled([](auto s) { s.getProbabilities().set(3, 0.0); }), "probability 3 is 0.000000", true},
      {"a NaN probability", spoiled([](auto s) { s.getProbabilities().set(0, double(NAN)); }), "probability 0 is nan", true},
      {"draws from an empty shard", spoiled([](auto s) { s.setShardSize(0); s.setShardMass(0); }),
       "drew 4 transitions from a shard of size 0", true},
      {"a NaN mass", spoiled([](auto s) { s.setShardMass(double(NAN)); }), "mass nan is not finite", true},
      {"no least weight", spoiled([](auto s) { s.setMinWeight(0); }), "minWeight 0.000000 outside (0, shardMass", true},
      {"a least weight above the mass", spoiled([](auto s) { s.setMinWeight(11); }), "minWeight 11.000000 outside", true},
      {"a NaN least weight", spoiled([](auto s) { s.setMinWeight(double(NAN)); }), "minWeight nan outside", true},
      {"a drawn item less likely than the least", spoiled([](auto s) { s.setMinWeight(2); }),
       "probability 0 is below minWeight / shardMass", true},
      {"a NaN sample credit", spoiled([](auto s) { s.setSampleCredit(double(NAN)); }), "sampleCredit NaN", true},
      {"more stored than inserted", spoiled([](auto s) { s.setShardSize(21); }), "size 21 above its inserts 20", true},
      {"an answer to a request never sent", sample_reply(99), "request id 99, never sent", false},
      {"stats with a NaN mass", stats_reply(20, 10, NAN), "stats: mass nan is not finite", false},
      {"stats with an infinite mass", stats_reply(20, 10, INFINITY), "stats: mass inf is not finite", false},
      {"stats with more stored than inserted", stats_reply(20, 30, 30), "stats: size 30 above its inserts 20", false},
      {"stats with a NaN sample credit", stats_reply(20, 10, 10, NAN), "stats: sampleCredit NaN", false},
      {"stats claiming 2^64 - 1 inserts", stats_reply(~uint64_t(0), 10, 10), "stats: inserts 18446744073709551615 above 2^53",
       false},
      {"stats with more stored than room", stats_reply(200, 120, 120), "stats: size 120 above its capacity", false},
      {"a priority acknowledgement of more keys than a batch",
       reply_frame([](auto r) { r.initPriorityAck().setStale(kBatch + 1); }),
       "priority acknowledgement of 5 keys; an update carries at most 4", false},
      {"an error about a request never sent", error_reply("sample", 99),
       "error reply about no request waiting (sample request, id 99)", false},
      {"an error about another kind of request", error_reply("unknown", 0), "error reply about no request waiting (unknown", false},
      {"an insert acknowledgement (another union member)", reply_frame([](auto r) { r.initInsertAck().setSequence(1); }),
       "unexpected reply kind 0", false},
      {"an unknown union member", test::with_discriminant(sample_reply(id), 12), "unexpected reply kind 12", false},
  };
}

uint64_t request_id_of(const std::string& bytes) {
  bus::InboundMessage request(frame_of(bytes));
  return request.root<proto::ReplayRequest>().getSample().getRequestId();
}

class SamplerRepliesTest : public ::testing::Test {
 protected:
  // One shard, batches of kBatch, two in flight: requests 0 and 1.
  void SetUp() override {
    SamplerOptions o;
    o.endpoints = {endpoint_};
    o.batch_size = kBatch;
    o.obs_dim = kObsDim;
    o.action_dim = kActionDim;
    o.prefetch = 2;
    sampler_.emplace(context_, o);
    for (uint64_t id : {0, 1}) {
      const auto request = shard_.receive();
      ASSERT_TRUE(request);
      ASSERT_EQ(request_id_of(*request), id);
    }
  }

  zmq::context_t context_{1};
  std::string endpoint_ = "inproc://sampler-replies-test";
  ScriptedShard shard_{context_, endpoint_};
  std::optional<ReplaySampler> sampler_;
  Batch batch_{kObsDim, kActionDim, kBatch};
};

TEST_F(SamplerRepliesTest, DropsEveryHostileReplyNamingTheProblemAndAsksAgain) {
  uint64_t waiting = 0;  // the id the oldest batch waits for
  uint64_t rejected = 0, reissued = 0;
  for (size_t i = 0;; ++i) {
    const auto hostile = hostile_replies(waiting);
    if (i == hostile.size()) break;
    const Hostile& h = hostile[i];
    SCOPED_TRACE(h.name);
    const ReplyOutcome outcome = sampler_->handle_reply(0, frame_of(h.bytes));
    EXPECT_FALSE(outcome.was_taken());
    EXPECT_THAT(outcome.reason, HasSubstr(h.problem));
    EXPECT_EQ(sampler_->rejected_replies(), ++rejected);  // one more dropped each time
    EXPECT_EQ(sampler_->env_steps(), 0u);                 // no counter taken from it
    EXPECT_EQ(sampler_->replay_size(), 0u);
    EXPECT_EQ(sampler_->stale_priority_updates(), 0u);
    EXPECT_FALSE(sampler_->next(batch_, 0));              // no batch made of it
    if (h.asks_again) ++reissued;
    EXPECT_EQ(sampler_->reissued_requests(), reissued);
    const auto request = shard_.receive(h.asks_again ? 2000 : 20);
    EXPECT_EQ(request.has_value(), h.asks_again);         // the request asked again, with a new id
    if (request) waiting = request_id_of(*request);
  }
  // A valid answer to the request still makes the batch.
  shard_.reply(sample_reply(waiting));
  ASSERT_TRUE(sampler_->next(batch_, 2000));
  EXPECT_EQ(batch_.obs(1, 2), 0.7f);                      // observation component 1 of transition 2
  EXPECT_EQ(batch_.rewards(3), -3.0f);
  EXPECT_EQ(batch_.keys[0], 10u);
  EXPECT_DOUBLE_EQ(batch_.probabilities[0], 0.1);        // one shard: its share is 1
  EXPECT_EQ(sampler_->env_steps(), 20u);
  EXPECT_EQ(sampler_->replay_size(), 10u);
  EXPECT_EQ(sampler_->rejected_replies(), rejected);
}

TEST_F(SamplerRepliesTest, TheBatchCarriesTheLeastLikelyStoredItemsChanceAndWeightsFollowIt) {
  // Prioritized: mass 10, the least weight 0.5, every drawn item's chance 0.1 (weight 1).
  shard_.reply(sample_reply(0, [](auto s) { s.setMinWeight(0.5); }));
  ASSERT_TRUE(sampler_->next(batch_, 2000));
  EXPECT_DOUBLE_EQ(batch_.min_probability, 0.05);          // 0.5 / 10, one shard: share 1
  set_importance_weights(batch_, 1.0);
  // (P_min / P(i))^beta = 0.5: no drawn item is the least likely one, so none weighs 1 (the
  // batch's own largest weight would have made them all 1).
  for (int c = 0; c < kBatch; ++c) EXPECT_FLOAT_EQ(batch_.weights[c], 0.5f) << "column " << c;
  set_importance_weights(batch_, 0.5);
  for (int c = 0; c < kBatch; ++c) EXPECT_FLOAT_EQ(batch_.weights[c], float(std::sqrt(0.5))) << "column " << c;
}

TEST_F(SamplerRepliesTest, KeepsSamplingThroughHostileRepliesOnItsSocket) {
  // Those that answer no waiting request, through the socket as next() receives them.
  uint64_t sent = 0;
  for (const Hostile& h : hostile_replies(0)) {
    if (h.asks_again) continue;
    shard_.reply(h.bytes);
    ++sent;
  }
  shard_.reply(sample_reply(0));
  ASSERT_TRUE(sampler_->next(batch_, 2000));
  EXPECT_EQ(batch_.rewards(3), -3.0f);
  EXPECT_EQ(sampler_->rejected_replies(), sent);
  EXPECT_EQ(sampler_->reissued_requests(), 0u);
}

TEST_F(SamplerRepliesTest, EndsWhenTheShardRefusesAWaitingRequest) {
  try {
    sampler_->handle_reply(0, frame_of(error_reply("sample", 1)));
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("refused a sample request: batchSize 4 not allowed"));
  }
}

TEST_F(SamplerRepliesTest, AsksAgainForARequestTheShardCouldNotKeep) {
  // Request 0 expired on the shard (or a flood filled its bound): a retryable error.
  shard_.reply(reply_frame([](auto r) {
    auto e = r.initError();
    e.setRequestKind("sample");
    e.setRequestId(0);
    e.setRetryable(true);
    e.setReason("sample request 0 waited 30.1 s on the rate limiter (limit 30.0 s); dropped, ask again");
  }));
  EXPECT_FALSE(sampler_->next(batch_, 200));               // taken, not thrown; asked again after kRetryAfterS
  const auto again = shard_.receive();
  ASSERT_TRUE(again) << "the request the shard dropped was never asked again: the learner would wait forever";
  EXPECT_EQ(request_id_of(*again), 2u);                    // with a new id
  EXPECT_EQ(sampler_->retried_requests(), 1u);
  EXPECT_EQ(sampler_->rejected_replies(), 0u);             // not a bad reply
  EXPECT_TRUE(sampler_->handle_reply(0, frame_of(sample_reply(0))).was_taken());  // late answer to 0: ignored
  EXPECT_FALSE(sampler_->next(batch_, 0));
  shard_.reply(sample_reply(2));
  EXPECT_TRUE(sampler_->next(batch_, 2000));
}

TEST_F(SamplerRepliesTest, DropsALateAnswerToARequestAskedAgainWithoutCountingIt) {
  shard_.reply(sample_reply(0, [](auto s) { s.getBatch().setCount(3); }));  // dropped: request 0 asked again as 2
  EXPECT_FALSE(sampler_->next(batch_, 200));
  const auto again = shard_.receive();
  ASSERT_TRUE(again);
  EXPECT_EQ(request_id_of(*again), 2u);
  EXPECT_TRUE(sampler_->handle_reply(0, frame_of(sample_reply(0))).was_taken());  // late: ignored
  EXPECT_EQ(sampler_->rejected_replies(), 1u);
  EXPECT_FALSE(sampler_->next(batch_, 0));
  EXPECT_TRUE(sampler_->handle_reply(0, frame_of(sample_reply(2))).was_taken());
  EXPECT_TRUE(sampler_->next(batch_, 0));
}

}  // namespace
}  // namespace polyak::replay
