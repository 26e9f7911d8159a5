// The replay shard server, served on its own thread and spoken to over real sockets: a
// raw DEALER for the protocol itself (including hostile messages), and ReplayWriter /
// ReplaySampler for the clients the roles use.
#include "replay/shard_server.h"
#include "tests/replay/request_frames.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>
#include <unistd.h>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/sampler.h"
#include "replay/writer.h"
#include "tests/replay/flush_within.h"

namespace polyak::replay {
namespace {

using ::testing::HasSubstr;

constexpr int kObsDim = 3;
constexpr int kActionDim = 1;
constexpr int kReplyMs = 2000;   // an answer that must come
constexpr int kSilenceMs = 100;  // how long an answer that must not come is awaited

// ---- transitions -----------------------------------------------------------------------

// Transition number `id`: every field derived from it, so a sampled one can be checked.
float obs_of(int id, int j) { return float(id) + 0.1f * float(j); }
float next_obs_of(int id, int j) { return float(id + 1) + 0.1f * float(j); }
float action_of(int id) { return float(id % 11 - 5) / 5.0f; }  // in [-1, 1]
bool terminated_of(int id) { return id % 4 == 3; }
bool truncated_of(int id) { return id % 5 == 4; }
float discount_of(int id) { return terminated_of(id) ? 0.0f : 0.9f; }

void write_batch(proto::TransitionBatch::Builder b, uint32_t actor, uint64_t sequence, int first_id, int n) {
  b.setActorId(actor);
  b.setSequence(sequence);
  b.setCount(uint32_t(n));
  b.setObsDim(kObsDim);
  b.setActionDim(kActionDim);
  auto obs = wire::floats(b.initObservations(uint32_t(n * kObsDim)));
  auto next = wire::floats(b.initNextObservations(uint32_t(n * kObsDim)));
  auto act = wire::floats(b.initActions(uint32_t(n * kActionDim)));
  auto rew = wire::floats(b.initRewards(uint32_t(n)));
  auto disc = wire::floats(b.initDiscounts(uint32_t(n)));
  auto term = b.initTerminated(uint32_t(n));
  auto trunc = b.initTruncated(uint32_t(n));
  for (int i = 0; i < n; ++i) {
    const int id = first_id + i;
    for (int j = 0; j < kObsDim; ++j) {
      obs[size_t(i * kObsDim + j)] = obs_of(id, j);
      next[size_t(i * kObsDim + j)] = next_obs_of(id, j);
    }
    act[size_t(i)] = action_of(id);
    rew[size_t(i)] = float(id);
    disc[size_t(i)] = discount_of(id);
    term.set(uint32_t(i), terminated_of(id));
    trunc.set(uint32_t(i), truncated_of(id));
  }
}

// An insert of transitions first_id .. first_id + n - 1; `spoil` may break it afterwards.
zmq::message_t insert_frame(uint32_t actor, uint64_t sequence, int first_id, int n,
                            const std::function<void(proto::TransitionBatch::Builder)>& spoil = {}) {
  capnp::MallocMessageBuilder message;
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  write_batch(b, actor, sequence, first_id, n);
  if (spoil) spoil(b);
  return bus::to_frame(message);
}

// ---- replies, copied out of their messages ----------------------------------------------

struct Reply {
  proto::ReplayReply::Which which = proto::ReplayReply::INSERT_ACK;
  // insertAck (actor also for resend and error)
  uint32_t actor = 0;
  uint64_t sequence = 0;
  uint64_t shard_inserts = 0;
  bool duplicate = false;
  // resend
  uint64_t from_sequence = 0;
  // priorityAck
  uint32_t updated = 0, stale = 0;
  // sample
  uint64_t request_id = 0;
  uint64_t shard_size = 0;
  uint32_t count = 0, obs_dim = 0, action_dim = 0;
  std::vector<float> obs, actions, rewards, discounts, next_obs;
  std::vector<bool> terminated, truncated;
  std::vector<uint64_t> keys;
  std::vector<double> probabilities;
  double shard_mass = 0;
  // error
  std::string reason, kind;
  bool retryable = false;
  // stats
  uint64_t size = 0, capacity = 0, inserts = 0, samples = 0, insert_batches = 0, sample_batches = 0,
           rejected = 0, duplicates = 0, memory_bytes = 0, priority_updates = 0, stale_updates = 0,
           resend_requests = 0, recovered_items = 0, rejected_values = 0, resent_while_parked = 0,
           refused_samples = 0, expired_samples = 0, journal_bytes = 0, commits = 0, unanswered_refusals = 0;
  uint32_t sample_peers = 0;
  uint32_t shard_index = 0, pending_inserts = 0, pending_samples = 0;
  std::string selector;
  double mass = 0;
  bool durable = false;
};

Reply copy_reply(bus::InboundMessage& message) {
  return bus::decode([&] {
    auto r = message.root<proto::ReplayReply>();
    Reply out;
    out.which = r.which();
    switch (r.which()) {
      case proto::ReplayReply::INSERT_ACK:
        out.actor = r.getInsertAck().getActorId();
        out.sequence = r.getInsertAck().getSequence();
        out.shard_inserts = r.getInsertAck().getShardInserts();
        out.duplicate = r.getInsertAck().getDuplicate();
        break;
      case proto::ReplayReply::RESEND:
        out.actor = r.getResend().getActorId();
        out.from_sequence = r.getResend().getFromSequence();
        break;
      case proto::ReplayReply::WELCOME:
        out.actor = r.getWelcome().getActorId();
        out.from_sequence = r.getWelcome().getNextSequence();  // where the stream continues
        break;
      case proto::ReplayReply::PRIORITY_ACK:
        out.updated = r.getPriorityAck().getUpdated();
        out.stale = r.getPriorityAck().getStale();
        break;
      case proto::ReplayReply::SAMPLE: {
        auto s = r.getSample();
        auto b = s.getBatch();
        out.request_id = s.getRequestId();
        out.shard_inserts = s.getShardInserts();
        out.shard_size = s.getShardSize();
        out.count = b.getCount();
        out.obs_dim = b.getObsDim();
        out.action_dim = b.getActionDim();
        auto copy = [](capnp::List<float>::Reader l) {
          auto v = wire::floats(l);
          return std::vector<float>(v.begin(), v.end());
        };
        out.obs = copy(b.getObservations());
        out.actions = copy(b.getActions());
        out.rewards = copy(b.getRewards());
        out.discounts = copy(b.getDiscounts());
        out.next_obs = copy(b.getNextObservations());
        for (bool t : b.getTerminated()) out.terminated.push_back(t);
        for (bool t : b.getTruncated()) out.truncated.push_back(t);
        for (uint64_t k : s.getKeys()) out.keys.push_back(k);
        for (double p : s.getProbabilities()) out.probabilities.push_back(p);
        out.shard_mass = s.getShardMass();
        break;
      }
      case proto::ReplayReply::ERROR:
        out.reason = r.getError().getReason().cStr();
        out.kind = r.getError().getRequestKind().cStr();
        out.actor = r.getError().getActorId();
        out.sequence = r.getError().getSequence();
        out.request_id = r.getError().getRequestId();
        out.retryable = r.getError().getRetryable();
        break;
      case proto::ReplayReply::STATS: {
        auto s = r.getStats();
        out.shard_index = s.getShardIndex();
        out.size = s.getSize();
        out.capacity = s.getCapacity();
        out.inserts = s.getInserts();
        out.samples = s.getSamples();
        out.insert_batches = s.getInsertBatches();
        out.sample_batches = s.getSampleBatches();
        out.rejected = s.getRejected();
        out.rejected_values = s.getRejectedValues();
        out.duplicates = s.getDuplicates();
        out.pending_inserts = s.getPendingInserts();
        out.pending_samples = s.getPendingSamples();
        out.memory_bytes = s.getMemoryBytes();
        out.priority_updates = s.getPriorityUpdates();
        out.stale_updates = s.getStaleUpdates();
        out.resend_requests = s.getResendRequests();
        out.recovered_items = s.getRecoveredItems();
        out.selector = s.getSelector().cStr();
        out.mass = s.getMass();
        out.durable = s.getDurable();
        out.resent_while_parked = s.getResentWhileParked();
        out.refused_samples = s.getRefusedSamples();
        out.expired_samples = s.getExpiredSamples();
        out.sample_peers = s.getSamplePeers();
        out.journal_bytes = s.getJournalBytes();
        out.commits = s.getCommits();
        out.unanswered_refusals = s.getUnansweredRefusals();
        break;
      }
    }
    return out;
  });
}

// A raw DEALER client. Every receive has a timeout.
class Client {
 public:
  Client(zmq::context_t& context, const std::string& endpoint) : socket_(context, zmq::socket_type::dealer) {
    bus::configure_socket(socket_);
    bus::connect(socket_, endpoint);
  }

  void send(zmq::message_t frame) { ASSERT_TRUE(socket_.send(frame, zmq::send_flags::none)); }
  void send_parts(std::vector<std::string> parts) {
    for (size_t i = 0; i < parts.size(); ++i) {
      zmq::message_t part(parts[i].data(), parts[i].size());
      ASSERT_TRUE(socket_.send(part, i + 1 < parts.size() ? zmq::send_flags::sndmore : zmq::send_flags::none));
    }
  }

  // The next reply, or nothing after `timeout_ms`.
  std::optional<Reply> next(int timeout_ms = kReplyMs) {
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    if (bus::poll(&item, 1, timeout_ms) == 0) return std::nullopt;
    zmq::message_t frame;
    if (!socket_.recv(frame, zmq::recv_flags::dontwait)) return std::nullopt;
    bus::InboundMessage message(std::move(frame));
    return copy_reply(message);
  }

  // Sends a stats request and returns the stats reply (the next reply must be it).
  Reply stats() {
    send(stats_frame());
    auto r = next();
    if (!r || r->which != proto::ReplayReply::STATS) {
      ADD_FAILURE() << "no stats reply";
      return Reply{};
    }
    return *r;
  }

 private:
  zmq::socket_t socket_;
};

// Every sampled transition is one that was inserted (ids in [first, last]), field by field.
void expect_sampled_from(const Reply& r, int first, int last) {
  ASSERT_EQ(r.rewards.size(), r.count);
  ASSERT_EQ(r.obs.size(), size_t(r.count) * kObsDim);
  ASSERT_EQ(r.next_obs.size(), size_t(r.count) * kObsDim);
  ASSERT_EQ(r.actions.size(), size_t(r.count) * kActionDim);
  ASSERT_EQ(r.terminated.size(), r.count);
  ASSERT_EQ(r.truncated.size(), r.count);
  for (uint32_t i = 0; i < r.count; ++i) {
    const float reward = r.rewards[i];
    const int id = int(reward);
    ASSERT_EQ(float(id), reward) << "transition " << i << " was never inserted";
    ASSERT_GE(id, first) << "transition " << i << " was never inserted";
    ASSERT_LE(id, last) << "transition " << i << " was never inserted";
    for (int j = 0; j < kObsDim; ++j) {
      EXPECT_EQ(r.obs[i * kObsDim + j], obs_of(id, j));
      EXPECT_EQ(r.next_obs[i * kObsDim + j], next_obs_of(id, j));
    }
    EXPECT_EQ(r.actions[i], action_of(id));
    EXPECT_EQ(r.discounts[i], discount_of(id));
    EXPECT_EQ(r.terminated[i], terminated_of(id));
    EXPECT_EQ(r.truncated[i], truncated_of(id));
  }
}

ShardOptions small_shard() {
  ShardOptions o;
  o.index = 2;
  o.endpoint = "tcp://127.0.0.1:*";
  o.capacity = 100;
  o.obs_dim = kObsDim;
  o.action_dim = kActionDim;
  o.min_size = 1;
  o.samples_per_insert = 1.0;
  o.error_buffer = 1000.0;  // wide: these tests are not about rate limiting
  o.max_insert_batch = 16;
  o.max_sample_batch = 64;
  o.seed = 5;
  return o;
}

// spi 1, inserts and samples of 4, min_size 4, buffer 4 = (4 * 1 + 4) / 2 (the smallest
// deadlock-free one): offset 4, min_diff 0, max_diff 8.
ShardOptions rate_limited_shard() {
  ShardOptions o = small_shard();
  o.min_size = 4;
  o.samples_per_insert = 1.0;
  o.error_buffer = 4.0;
  return o;
}

// Runs a ShardServer on its own thread until the test ends.
class ShardServerTest : public ::testing::Test {
 protected:
  void start(const ShardOptions& options) {
    server_ = std::make_unique<ShardServer>(context_, options);
    thread_ = std::thread([this] { server_->run(stop_); });
  }
  // Stops the server; its counters() may be read afterwards.
  void stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  void TearDown() override { stop(); }
  const std::string& endpoint() const { return server_->endpoint(); }

  zmq::context_t context_{1};
  std::atomic<bool> stop_{false};
  std::unique_ptr<ShardServer> server_;
  std::thread thread_;
};

// ---- options ----------------------------------------------------------------------------

TEST(ShardOptionsTest, DefaultsCannotDeadlock) {
  const ShardOptions o;
  EXPECT_EQ(RateLimiter::check(o.samples_per_insert, o.min_size, o.error_buffer, o.rate_limit,
                               {int64_t(o.max_insert_batch), double(o.max_sample_batch)}),
            std::nullopt);
}

TEST_F(ShardServerTest, ADefaultShardStoresAnInsertOfItsLargestBatchAtOnce) {
  ShardOptions o;                                   // defaults but for where and what
  o.endpoint = "tcp://127.0.0.1:*";
  o.obs_dim = kObsDim;
  o.action_dim = kActionDim;
  start(o);
  Client client(context_, endpoint());
  const int n = int(o.max_insert_batch);
  client.send(insert_frame(/*actor=*/0, /*sequence=*/0, /*first_id=*/0, n));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::INSERT_ACK);  // not parked on the rate limiter
  EXPECT_EQ(r->shard_inserts, uint64_t(n));             // 4096 stored
}

// ---- the protocol ----------------------------------------------------------------------

TEST_F(ShardServerTest, BindsTheAddressItWasGivenWithTheChosenPort) {
  start(small_shard());
  EXPECT_THAT(endpoint(), ::testing::StartsWith("tcp://127.0.0.1:"));
  EXPECT_THAT(endpoint(), ::testing::Not(HasSubstr("*")));
}

TEST_F(ShardServerTest, AcknowledgesAnInsertWithTheShardsInsertCount) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(/*actor=*/1, /*sequence=*/0, /*first_id=*/0, /*n=*/4));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_EQ(r->actor, 1u);
  EXPECT_EQ(r->sequence, 0u);
  EXPECT_EQ(r->shard_inserts, 4u);  // 4 stored

  client.send(insert_frame(1, 1, 4, 3));
  r = client.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->sequence, 1u);
  EXPECT_EQ(r->shard_inserts, 7u);  // 4 + 3
}

TEST_F(ShardServerTest, ServesOverInprocToo) {
  ShardOptions o = small_shard();
  o.endpoint = "inproc://shard-server-test";
  start(o);
  EXPECT_EQ(endpoint(), "inproc://shard-server-test");
  Client client(context_, endpoint());
  client.send(insert_frame(0, 0, 0, 2));
  auto r = client.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
}

TEST_F(ShardServerTest, HoldsASampleUntilMinSizeThenAnswersWithInsertedTransitions) {
  ShardOptions o = small_shard();
  o.min_size = 8;
  start(o);
  Client actor(context_, endpoint()), learner(context_, endpoint()), monitor(context_, endpoint());
  actor.send(insert_frame(0, 0, 0, 4));
  ASSERT_TRUE(actor.next());                        // stored: 4 of min_size 8

  learner.send(sample_frame(/*request_id=*/31, /*batch_size=*/6));
  EXPECT_FALSE(learner.next(kSilenceMs));           // held: below min size
  EXPECT_EQ(monitor.stats().pending_samples, 1u);   // stats are answered while it waits

  actor.send(insert_frame(0, 1, 4, 4));             // stored: 8
  ASSERT_TRUE(actor.next());
  auto r = learner.next();
  ASSERT_TRUE(r) << "the sample was not released by reaching min size";
  ASSERT_EQ(r->which, proto::ReplayReply::SAMPLE);
  EXPECT_EQ(r->request_id, 31u);                    // echoed
  EXPECT_EQ(r->count, 6u);
  EXPECT_EQ(r->obs_dim, uint32_t(kObsDim));
  EXPECT_EQ(r->action_dim, uint32_t(kActionDim));
  EXPECT_EQ(r->shard_inserts, 8u);
  EXPECT_EQ(r->shard_size, 8u);
  expect_sampled_from(*r, 0, 7);
}

TEST_F(ShardServerTest, SamplesOnlyWhatIsStoredAfterEviction) {
  ShardOptions o = small_shard();
  o.capacity = 8;
  start(o);
  Client client(context_, endpoint());
  for (int batch = 0; batch < 5; ++batch) {         // ids 0 .. 19; 12 .. 19 remain
    client.send(insert_frame(0, uint64_t(batch), batch * 4, 4));
    ASSERT_TRUE(client.next());
  }
  client.send(sample_frame(1, 64));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::SAMPLE);
  EXPECT_EQ(r->shard_size, 8u);
  expect_sampled_from(*r, 12, 19);
}

TEST_F(ShardServerTest, StatsReplyCountsEverything) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(0, 0, 0, 5));
  ASSERT_TRUE(client.next());
  client.send(insert_frame(0, 1, 5, 5));
  ASSERT_TRUE(client.next());
  client.send(sample_frame(1, 3));
  ASSERT_TRUE(client.next());
  client.send(sample_frame(2, 4));
  ASSERT_TRUE(client.next());

  const Reply s = client.stats();
  EXPECT_EQ(s.shard_index, 2u);
  EXPECT_EQ(s.size, 10u);            // 5 + 5
  EXPECT_EQ(s.capacity, 100u);
  EXPECT_EQ(s.inserts, 10u);
  EXPECT_EQ(s.insert_batches, 2u);
  EXPECT_EQ(s.samples, 7u);          // 3 + 4
  EXPECT_EQ(s.sample_batches, 2u);
  EXPECT_EQ(s.rejected, 0u);
  EXPECT_EQ(s.duplicates, 0u);
  EXPECT_EQ(s.pending_inserts, 0u);
  EXPECT_EQ(s.pending_samples, 0u);
  EXPECT_EQ(s.selector, "uniform");
  EXPECT_EQ(s.mass, 10.0);           // uniform: the size
  EXPECT_EQ(s.priority_updates, 0u);
  EXPECT_EQ(s.resend_requests, 0u);
  EXPECT_FALSE(s.durable);           // no data_dir
  // The table: per slot 2 * obs + action + reward + discount floats, 2 flag bytes, key and
  // origin words (the uniform selector keeps nothing per slot); plus the sample reply
  // scratch, max_sample_batch * (2 * obs + action + 4 + 16) floats + 4 KiB, in whole
  // 8-byte words plus one; plus the one actor's delivery stream (two pointers, a key and 32
  // bytes) and the learner remembered among the peers that parked samples (64).
  const uint64_t table_bytes = 100u * ((2 * kObsDim + kActionDim + 2) * 4 + 2 + 2 * 8);
  const uint64_t scratch_bytes = (64u * (2 * kObsDim + kActionDim + 4 + 16) * 4 + 4096) / 8 * 8 + 8;
  EXPECT_EQ(s.memory_bytes, table_bytes + scratch_bytes + 56 + 64);  // 5400 + 11016 + 120
}

// ---- delivery: sequences, duplicates, gaps ---------------------------------------------

TEST_F(ShardServerTest, AcknowledgesADuplicateOfAStoredBatchAsDuplicateWithoutStoringIt) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(/*actor=*/3, /*sequence=*/0, 0, 4));
  auto first = client.next();
  ASSERT_TRUE(first);
  EXPECT_FALSE(first->duplicate);                   // stored now
  client.send(insert_frame(3, 1, 4, 4));
  ASSERT_TRUE(client.next());

  client.send(insert_frame(3, 1, 4, 4));            // resent after a lost acknowledgement
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_EQ(r->actor, 3u);
  EXPECT_EQ(r->sequence, 1u);                       // acknowledged ...
  EXPECT_TRUE(r->duplicate);                        // ... as a duplicate ...
  EXPECT_EQ(r->shard_inserts, 8u);                  // ... and not stored again
  client.send(insert_frame(3, 0, 0, 4));            // an older one too
  auto older = client.next();
  ASSERT_TRUE(older);
  EXPECT_EQ(older->sequence, 0u);
  EXPECT_TRUE(older->duplicate);

  const Reply s = client.stats();
  EXPECT_EQ(s.size, 8u);                            // unchanged by the duplicates
  EXPECT_EQ(s.inserts, 8u);
  EXPECT_EQ(s.duplicates, 2u);
  EXPECT_EQ(s.insert_batches, 2u);
}

TEST_F(ShardServerTest, SwallowsADuplicateOfAParkedBatchAndAcknowledgesItOnceStored) {
  start(rate_limited_shard());                      // max_diff 8: a third batch of 4 waits
  Client actor(context_, endpoint()), reconnected(context_, endpoint()), learner(context_, endpoint());
  actor.send(insert_frame(0, 0, 0, 4));             // inserts 4
  ASSERT_TRUE(actor.next());
  actor.send(insert_frame(0, 1, 4, 4));             // inserts 8, diff 8
  ASSERT_TRUE(actor.next());
  actor.send(insert_frame(0, 2, 8, 4));             // diff would be 12: parked
  EXPECT_FALSE(actor.next(kSilenceMs));

  reconnected.send(insert_frame(0, 2, 8, 4));       // the same batch from a new socket
  EXPECT_FALSE(reconnected.next(kSilenceMs));       // no second reply while parked
  const Reply held = learner.stats();
  EXPECT_EQ(held.pending_inserts, 1u);              // one parked copy, not two
  EXPECT_EQ(held.duplicates, 0u);                   // nothing stored was sent twice ...
  EXPECT_EQ(held.resent_while_parked, 1u);          // ... it was resent while parked
  EXPECT_EQ(held.size, 8u);

  learner.send(sample_frame(1, 4));                 // samples 4: diff 4, the parked batch goes
  ASSERT_TRUE(learner.next());
  auto ack = reconnected.next();                    // to the newest sender identity ...
  ASSERT_TRUE(ack) << "the parked batch was not acknowledged once stored";
  ASSERT_EQ(ack->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_EQ(ack->sequence, 2u);
  EXPECT_FALSE(ack->duplicate);                     // this is the copy that was stored
  EXPECT_EQ(ack->shard_inserts, 12u);               // 8 + 4, stored once
  EXPECT_FALSE(actor.next(kSilenceMs));             // ... and only there, once
  EXPECT_FALSE(reconnected.next(kSilenceMs));
  const Reply after = learner.stats();
  EXPECT_EQ(after.size, 12u);
  EXPECT_EQ(after.insert_batches, 3u);
  EXPECT_EQ(after.pending_inserts, 0u);
}

TEST_F(ShardServerTest, WelcomesARestartedActorWhereItsStreamStandsAndRefusesItsPredecessor) {
  start(small_shard());
  Client client(context_, endpoint());
  auto from = [](uint64_t incarnation) {
    return [incarnation](proto::TransitionBatch::Builder b) { b.setWriterIncarnation(incarnation); };
  };
  client.send(hello_frame(/*actor=*/4, /*incarnation=*/5));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::WELCOME);
  EXPECT_EQ(r->from_sequence, 0u);                  // a new stream starts at 0
  client.send(insert_frame(4, 0, 0, 4, from(5)));
  ASSERT_EQ(client.next()->which, proto::ReplayReply::INSERT_ACK);
  client.send(insert_frame(4, 1, 4, 4, from(5)));
  ASSERT_EQ(client.next()->which, proto::ReplayReply::INSERT_ACK);

  client.send(hello_frame(4, /*incarnation=*/9));   // actor 4 restarted
  r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::WELCOME);
  EXPECT_EQ(r->from_sequence, 2u);                  // continue after 0 and 1
  client.send(insert_frame(4, 2, 8, 4, from(5)));   // the predecessor's, still in flight
  r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_THAT(r->reason, HasSubstr("incarnation 5"));
  EXPECT_THAT(r->reason, HasSubstr("now belongs to incarnation 9"));
  client.send(insert_frame(4, 2, 12, 4, from(9)));  // the successor's
  r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_FALSE(r->duplicate);
  const Reply s = client.stats();
  EXPECT_EQ(s.size, 12u);                           // 0-7 and 12-15; not 8-11
  EXPECT_EQ(s.rejected, 1u);
}

TEST_F(ShardServerTest, RefusesAHelloOrInsertFromAnActorIdBeyondTheRunsActorsNamingTheRange) {
  ShardOptions o = small_shard();
  o.max_actors = 4;                                 // topology.actors = 4: ids 0 to 3
  start(o);
  Client client(context_, endpoint());
  client.send(hello_frame(/*actor=*/4, 7));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_EQ(r->kind, "hello");
  EXPECT_THAT(r->reason, HasSubstr("actorId 4 not allowed; allowed: 0 to 3"));
  client.send(insert_frame(/*actor=*/1000000, 0, 0, 4));
  r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_THAT(r->reason, HasSubstr("actorId 1000000 not allowed; allowed: 0 to 3"));
  client.send(hello_frame(/*actor=*/3, 7));         // the last allowed id
  ASSERT_EQ(client.next()->which, proto::ReplayReply::WELCOME);
  const Reply s = client.stats();
  EXPECT_EQ(s.rejected, 2u);
  EXPECT_EQ(s.size, 0u);
}

TEST_F(ShardServerTest, JournalsAHelloOnlyWhenItChangesTheStream) {
  const std::string dir = ::testing::TempDir() + "polyak-hello-journal-" + std::to_string(::getpid());
  std::filesystem::remove_all(dir);
  ShardOptions o = small_shard();
  o.data_dir = dir;
  o.sync = false;
  start(o);
  Client client(context_, endpoint());
  client.send(hello_frame(0, /*incarnation=*/7));
  ASSERT_EQ(client.next()->which, proto::ReplayReply::WELCOME);
  const Reply first = client.stats();
  for (int i = 0; i < 50; ++i) {                    // the same hello again and again
    client.send(hello_frame(0, 7));
    ASSERT_EQ(client.next()->which, proto::ReplayReply::WELCOME);
  }
  const Reply repeated = client.stats();
  EXPECT_EQ(repeated.journal_bytes, first.journal_bytes);  // no record ...
  EXPECT_EQ(repeated.commits, first.commits);              // ... and no commit for them
  client.send(hello_frame(0, /*incarnation=*/8));   // a restarted actor: journaled
  ASSERT_EQ(client.next()->which, proto::ReplayReply::WELCOME);
  EXPECT_GT(client.stats().journal_bytes, first.journal_bytes);
  stop();
  std::filesystem::remove_all(dir);
}

// spi 1, min_size 4 and nothing inserted: every sample waits.
ShardOptions holding_samples_shard(SampleBounds bounds) {
  ShardOptions o = rate_limited_shard();
  o.sample_bounds = bounds;
  return o;
}

TEST_F(ShardServerTest, RefusesSamplesOverAPeersBoundAsRetryableNamingTheLimit) {
  start(holding_samples_shard({/*per_peer=*/2, /*total=*/100, /*timeout_s=*/30}));
  Client flood(context_, endpoint()), learner(context_, endpoint());
  for (uint64_t id = 0; id < 5; ++id) flood.send(sample_frame(id, 4));
  for (uint64_t id = 2; id < 5; ++id) {             // 0 and 1 parked, the others refused
    auto r = flood.next();
    ASSERT_TRUE(r);
    ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
    EXPECT_EQ(r->request_id, id);
    EXPECT_TRUE(r->retryable);
    EXPECT_THAT(r->reason, HasSubstr("(limit per client 2)"));
  }
  learner.send(sample_frame(9, 4));                 // another client still parks
  EXPECT_FALSE(learner.next(kSilenceMs));
  const Reply s = learner.stats();
  EXPECT_EQ(s.pending_samples, 3u);                 // 2 of the flood's, 1 of the learner's
  EXPECT_EQ(s.sample_peers, 2u);
  EXPECT_EQ(s.refused_samples, 3u);
  EXPECT_EQ(s.rejected, 3u);
}

TEST_F(ShardServerTest, RefusesSamplesOverTheTotalBoundAsRetryableNamingTheLimit) {
  start(holding_samples_shard({/*per_peer=*/2, /*total=*/3, /*timeout_s=*/30}));
  Client a(context_, endpoint()), b(context_, endpoint());
  a.send(sample_frame(0, 4));
  a.send(sample_frame(1, 4));
  b.send(sample_frame(2, 4));
  EXPECT_FALSE(b.next(kSilenceMs));                 // 3 parked: the total
  b.send(sample_frame(3, 4));
  auto r = b.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_TRUE(r->retryable);
  EXPECT_THAT(r->reason, HasSubstr("3 sample requests wait on the rate limiter (limit 3)"));
  EXPECT_EQ(b.stats().pending_samples, 3u);
}

TEST_F(ShardServerTest, AnswersASampleParkedPastTheTimeoutWithARetryableError) {
  start(holding_samples_shard({/*per_peer=*/2, /*total=*/100, /*timeout_s=*/0.2}));
  Client learner(context_, endpoint());
  learner.send(sample_frame(7, 4));                 // waits: nothing stored
  auto r = learner.next();                          // within kReplyMs: the timeout is 0.2 s
  ASSERT_TRUE(r) << "a parked sample was kept past its timeout";
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_EQ(r->kind, "sample");
  EXPECT_EQ(r->request_id, 7u);
  EXPECT_TRUE(r->retryable);
  EXPECT_THAT(r->reason, HasSubstr("on the rate limiter (limit 0.2 s); dropped, ask again"));
  const Reply s = learner.stats();
  EXPECT_EQ(s.expired_samples, 1u);
  EXPECT_EQ(s.pending_samples, 0u);
  EXPECT_EQ(s.sample_peers, 0u);
}

TEST_F(ShardServerTest, AnswersABatchAheadOfItsStreamWithResendFromTheExpectedSequence) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(/*actor=*/2, /*sequence=*/0, 0, 4));
  ASSERT_TRUE(client.next());                       // actor 2 expects 1 next

  client.send(insert_frame(2, /*sequence=*/3, 4, 4));  // 1 and 2 never arrived
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::RESEND);
  EXPECT_EQ(r->actor, 2u);
  EXPECT_EQ(r->from_sequence, 1u);                  // the one it expects
  client.send(insert_frame(/*actor=*/7, /*sequence=*/5, 8, 4));  // a new actor must start at 0
  r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::RESEND);
  EXPECT_EQ(r->actor, 7u);
  EXPECT_EQ(r->from_sequence, 0u);

  Reply s = client.stats();
  EXPECT_EQ(s.size, 4u);                            // neither was stored
  EXPECT_EQ(s.insert_batches, 1u);
  EXPECT_EQ(s.resend_requests, 2u);
  EXPECT_EQ(s.duplicates, 0u);
  EXPECT_EQ(s.rejected, 0u);                        // a gap is not an error

  client.send(insert_frame(2, 1, 4, 4));            // the resend, in order, is stored
  r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_EQ(r->sequence, 1u);
  EXPECT_EQ(r->shard_inserts, 8u);                  // 4 + 4
}

TEST_F(ShardServerTest, SequenceNumbersArePerActor) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(/*actor=*/0, /*sequence=*/0, 0, 2));
  ASSERT_TRUE(client.next());
  client.send(insert_frame(/*actor=*/0, /*sequence=*/1, 2, 2));
  ASSERT_TRUE(client.next());
  client.send(insert_frame(/*actor=*/1, /*sequence=*/0, 4, 2));  // another actor's first:
  auto r = client.next();                                        // its own stream, from 0
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_FALSE(r->duplicate);
  const Reply s = client.stats();
  EXPECT_EQ(s.size, 6u);                            // 2 + 2 + 2
  EXPECT_EQ(s.duplicates, 0u);
  EXPECT_EQ(s.resend_requests, 0u);
}

// ---- sample replies and priorities ------------------------------------------------------

TEST_F(ShardServerTest, SampleRepliesNameEachItemByKeyWithItsProbabilityAndTheShardsMass) {
  ShardOptions o = small_shard();
  o.capacity = 8;
  start(o);
  Client client(context_, endpoint());
  for (int batch = 0; batch < 5; ++batch) {         // ids = keys 0 .. 19; 12 .. 19 remain
    client.send(insert_frame(0, uint64_t(batch), batch * 4, 4));
    ASSERT_TRUE(client.next());
  }
  client.send(sample_frame(1, 64));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::SAMPLE);
  ASSERT_EQ(r->keys.size(), 64u);
  ASSERT_EQ(r->probabilities.size(), 64u);
  EXPECT_EQ(r->shard_mass, 8.0);                    // uniform: the size
  for (size_t i = 0; i < 64; ++i) {
    EXPECT_EQ(r->keys[i], uint64_t(r->rewards[i]));  // key = insert index = id here
    EXPECT_DOUBLE_EQ(r->probabilities[i], 1.0 / 8);  // uniform: 1 / size
  }
  stop();                                           // the table may be read now
  for (size_t i = 0; i < 64; ++i) {
    const int64_t slot = server_->table().slot_of(r->keys[i]);
    ASSERT_GE(slot, 0) << "key " << r->keys[i] << " names no stored item";
    EXPECT_EQ(server_->table().reward(slot), r->rewards[i]);
    EXPECT_EQ(server_->table().origin(slot), pack_origin(0, r->keys[i] / 4));  // batch of 4
  }
}

// Prioritized, alpha 1: an item's weight is its priority (new ones: max priority, at first 1).
ShardOptions prioritized_shard() {
  ShardOptions o = small_shard();
  o.selector = SelectorKind::kPrioritized;
  o.priority_exponent = 1.0;
  return o;
}

TEST_F(ShardServerTest, PrioritizedShardAppliesPriorityUpdates) {
  start(prioritized_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(0, 0, 0, 4));            // keys 0 .. 3, weight 1 each
  ASSERT_TRUE(client.next());
  EXPECT_EQ(client.stats().mass, 4.0);              // 1 + 1 + 1 + 1

  client.send(priorities_frame({0, 1}, {2.0, 3.0}));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::PRIORITY_ACK);
  EXPECT_EQ(r->updated, 2u);
  EXPECT_EQ(r->stale, 0u);
  const Reply s = client.stats();
  EXPECT_EQ(s.selector, "prioritized");
  EXPECT_EQ(s.mass, 7.0);                           // 2 + 3 + 1 + 1
  EXPECT_EQ(s.priority_updates, 2u);
  EXPECT_EQ(s.stale_updates, 0u);

  client.send(sample_frame(1, 16));
  auto sample = client.next();
  ASSERT_TRUE(sample);
  ASSERT_EQ(sample->which, proto::ReplayReply::SAMPLE);
  EXPECT_EQ(sample->shard_mass, 7.0);
  const double weight[] = {2.0, 3.0, 1.0, 1.0};     // by key
  for (size_t i = 0; i < 16; ++i) {
    EXPECT_DOUBLE_EQ(sample->probabilities[i], weight[sample->keys[i]] / 7.0);  // weight / mass
  }
}

TEST_F(ShardServerTest, CountsPriorityUpdatesForEvictedItemsAsStale) {
  ShardOptions o = prioritized_shard();
  o.capacity = 4;
  start(o);
  Client client(context_, endpoint());
  client.send(insert_frame(0, 0, 0, 4));
  ASSERT_TRUE(client.next());
  client.send(insert_frame(0, 1, 4, 4));            // keys 4 .. 7 evict 0 .. 3
  ASSERT_TRUE(client.next());

  client.send(priorities_frame({1, 5, 2}, {9.0, 2.0, 9.0}));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::PRIORITY_ACK);
  EXPECT_EQ(r->updated, 1u);                        // key 5
  EXPECT_EQ(r->stale, 2u);                          // keys 1 and 2: evicted
  const Reply s = client.stats();
  EXPECT_EQ(s.priority_updates, 1u);
  EXPECT_EQ(s.stale_updates, 2u);
  EXPECT_EQ(s.mass, 5.0);                           // 1 + 2 + 1 + 1: the stale 9s went nowhere
}

TEST_F(ShardServerTest, SamplingFollowsUpdatedPriorities) {
  start(prioritized_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(0, 0, 0, 10));           // keys 0 .. 9, weight 1 each
  ASSERT_TRUE(client.next());
  client.send(priorities_frame({3}, {1e6}));        // key 3: 1e6 of a mass 1e6 + 9
  ASSERT_TRUE(client.next());

  client.send(sample_frame(1, 64));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::SAMPLE);
  EXPECT_EQ(r->shard_mass, 1e6 + 9);
  int hits = 0;
  for (size_t i = 0; i < 64; ++i) {
    if (r->keys[i] != 3) continue;
    ++hits;
    EXPECT_EQ(r->rewards[i], 3.0f);                 // the item with key 3 is transition 3
    EXPECT_DOUBLE_EQ(r->probabilities[i], 1e6 / (1e6 + 9));
  }
  EXPECT_GE(hits, 63);                              // expected misses: 64 * 9e-6
}

TEST_F(ShardServerTest, RejectsBadPriorityUpdatesNamingTheProblemAndAppliesNothing) {
  start(prioritized_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(0, 0, 0, 4));
  ASSERT_TRUE(client.next());
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  struct Bad {
    std::string name;
    std::vector<uint64_t> keys;
    std::vector<double> priorities;
    std::string problem;
  };
  const std::vector<Bad> bad = {
      // The valid first entry must not be applied either.
      {"NaN", {0, 1}, {5.0, nan}, "priority 1 is nan; priorities must be finite and >= 0"},
      {"infinite", {0, 1}, {5.0, inf}, "priority 1 is inf"},
      {"negative", {0, 1}, {5.0, -1.0}, "priority 1 is -1.0"},
      {"mismatched sizes", {0, 1}, {5.0}, "2 keys but 1 priorities; they must match"},
      {"too many", std::vector<uint64_t>(65, 0), std::vector<double>(65, 5.0),
       "65 priorities in one update; allowed: up to 64"},
  };
  uint64_t rejected = 0;
  for (const Bad& b : bad) {
    SCOPED_TRACE(b.name);
    client.send(priorities_frame(b.keys, b.priorities));
    auto r = client.next();
    ASSERT_TRUE(r);
    ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
    EXPECT_EQ(r->kind, "priorities");
    EXPECT_THAT(r->reason, HasSubstr("nothing applied"));
    EXPECT_THAT(r->reason, HasSubstr(b.problem));
    const Reply s = client.stats();
    EXPECT_EQ(s.rejected, ++rejected);
    EXPECT_EQ(s.priority_updates, 0u);
    EXPECT_EQ(s.mass, 4.0);                         // still 1 + 1 + 1 + 1
  }
}

TEST_F(ShardServerTest, UniformShardRejectsPriorityUpdates) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(0, 0, 0, 4));
  ASSERT_TRUE(client.next());
  client.send(priorities_frame({0}, {2.0}));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_EQ(r->kind, "priorities");
  EXPECT_THAT(r->reason, HasSubstr("selector is uniform"));
  const Reply s = client.stats();
  EXPECT_EQ(s.rejected, 1u);
  EXPECT_EQ(s.priority_updates, 0u);
}

// ---- hostile messages ------------------------------------------------------------------

struct Hostile {
  std::string name;
  std::function<void(Client&)> send;
  std::string kind;     // requestKind of the ErrorReply
  std::string problem;  // what its reason must name
};

std::vector<Hostile> hostile_messages() {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  auto raw = [](std::string bytes) {
    return [bytes](Client& c) { c.send(zmq::message_t(bytes.data(), bytes.size())); };
  };
  auto insert = [](std::function<void(proto::TransitionBatch::Builder)> spoil) {
    return [spoil](Client& c) { c.send(insert_frame(/*actor=*/9, /*sequence=*/0, 100, 4, spoil)); };
  };
  return {
      {"garbage bytes", raw("this is certainly not a Cap'n Proto message, just text!!"), "unknown",
       "invalid Cap'n Proto framing"},
      {"a 5-byte frame", raw("12345"), "unknown", "5 bytes is not a whole number of 8-byte words"},
      {"an empty frame", raw(""), "unknown", "empty frame"},
      {"a multi-part message", [](Client& c) { c.send_parts({"part one", "part two!"}); }, "unknown",
       "multi-part message"},
      {"a wrong obsDim", insert([](auto b) { b.setObsDim(4); }), "insert", "obsDim 4 does not match this table's 3"},
      {"NaN in rewards", insert([=](auto b) { wire::floats(b.getRewards())[1] = nan; }), "insert",
       "rewards[1] is not finite"},
      {"a list length mismatch", insert([](auto b) { b.initActions(3); }), "insert",
       "actions has 3 values, expected 4"},
      {"an oversize insert", [](Client& c) { c.send(insert_frame(9, 0, 100, 17)); }, "insert",
       "count 17 exceeds the limit of 16"},
      {"an action outside [-1, 1]", insert([](auto b) { wire::floats(b.getActions())[0] = 2.0f; }), "insert",
       "actions[0] = 2.0"},
      {"a sample of 0 without a limiter cost", [](Client& c) { c.send(sample_frame(77, 0)); }, "sample",
       "batchSize 0 without a limiterCost asks for nothing; allowed: batchSize 1 to 64"},
      {"a sample above the maximum", [](Client& c) { c.send(sample_frame(78, 65)); }, "sample",
       "batchSize 65 not allowed; allowed: 1 to 64"},
  };
}

TEST_F(ShardServerTest, AnswersEveryHostileMessageWithAnErrorNamingTheProblem) {
  start(small_shard());
  Client client(context_, endpoint());
  uint64_t rejected = 0;
  for (const Hostile& h : hostile_messages()) {
    SCOPED_TRACE(h.name);
    Client sender(context_, endpoint());  // a peer's first refusals are always answered
    h.send(sender);
    auto r = sender.next();
    ASSERT_TRUE(r) << "no reply";
    ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
    EXPECT_EQ(r->kind, h.kind);
    EXPECT_THAT(r->reason, HasSubstr(h.problem));
    EXPECT_EQ(client.stats().rejected, ++rejected);  // one more rejected each time
  }
  EXPECT_EQ(client.stats().unanswered_refusals, 0u);
  // Still serving, and nothing was stored from any of them.
  EXPECT_EQ(client.stats().size, 0u);
  client.send(insert_frame(0, 0, 0, 4));
  auto ack = client.next();
  ASSERT_TRUE(ack);
  EXPECT_EQ(ack->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_EQ(ack->shard_inserts, 4u);
  client.send(sample_frame(5, 32));
  auto sample = client.next();
  ASSERT_TRUE(sample);
  ASSERT_EQ(sample->which, proto::ReplayReply::SAMPLE);
  EXPECT_EQ(sample->count, 32u);
  expect_sampled_from(*sample, 0, 3);  // none of the hostile inserts' ids (100 ..)
}

TEST_F(ShardServerTest, APeerThatKeepsSendingRefusedRequestsGetsAFewAnsweredThenOneASecond) {
  ShardOptions o = small_shard();
  o.max_actors = 4;
  start(o);
  Client flooder(context_, endpoint());
  constexpr int kSent = 40;
  for (int i = 0; i < kSent; ++i) flooder.send(insert_frame(/*actor=*/9999, uint64_t(i), 0, 4));  // no such actor
  int answered = 0;
  while (auto r = flooder.next(300)) {
    ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
    EXPECT_THAT(r->reason, HasSubstr("actorId 9999 not allowed"));
    ++answered;
  }
  // The bucket's 8, and at most one more for the second or so the sends and replies took.
  EXPECT_GE(answered, 8);
  EXPECT_LE(answered, 10);
  Client other(context_, endpoint());
  Reply s = other.stats();
  EXPECT_EQ(s.rejected, uint64_t(kSent));  // every one counted
  EXPECT_EQ(s.unanswered_refusals, uint64_t(kSent - answered));
  // Another peer's refusal is answered: the budget is per peer.
  other.send(insert_frame(9999, 0, 0, 4));
  auto r = other.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->which, proto::ReplayReply::ERROR);
  // A second later the flooder has one reply again; its valid requests were answered all along.
  std::this_thread::sleep_for(std::chrono::milliseconds(1100));
  flooder.send(insert_frame(9999, 100, 0, 4));
  r = flooder.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_EQ(flooder.stats().unanswered_refusals, uint64_t(kSent - answered));
  flooder.send(insert_frame(0, 0, 0, 4));
  r = flooder.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
}

TEST_F(ShardServerTest, RetryableRefusalsAreAlwaysAnswered) {
  // A shard that parks every sample request (nothing inserted: the limiter waits), 2 per peer:
  // the third and later requests are refused as retryable, and each is answered, however many.
  start(holding_samples_shard({/*per_peer=*/2, /*total=*/100, /*timeout_s=*/30}));
  Client client(context_, endpoint());
  constexpr int kSent = 30;
  for (int i = 0; i < kSent; ++i) client.send(sample_frame(uint64_t(i), 4));
  int refused = 0;
  while (auto r = client.next(300)) {
    ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
    EXPECT_TRUE(r->retryable);
    ++refused;
  }
  EXPECT_EQ(refused, kSent - 2);
  EXPECT_EQ(client.stats().unanswered_refusals, 0u);
}

// Bounds of a Pendulum-like shard: |reward| <= 100, |observation column j| <= 10 (j + 1).
ShardOptions bounded_shard() {
  ShardOptions o = small_shard();
  o.bounds.max_abs_reward = 100.0f;
  o.bounds.max_abs_obs = {10.0f, 20.0f, 30.0f};
  return o;
}

TEST_F(ShardServerTest, RefusesAnInsertWithARewardBeyondTheBoundNamingTheValueAndTheBound) {
  start(bounded_shard());
  Client client(context_, endpoint());
  // Transitions 0 .. 3 (rewards 0 .. 3, observations within 10): within every bound but one.
  client.send(insert_frame(/*actor=*/77, 0, 0, 4, [](auto b) { wire::floats(b.getRewards())[2] = 3e38f; }));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_EQ(r->kind, "insert");
  EXPECT_THAT(r->reason, HasSubstr("rewards[2] = 3e+38 is beyond the bound |reward| <= 100 (replay.max_abs_reward"));
  const Reply s = client.stats();
  EXPECT_EQ(s.size, 0u);             // nothing of the batch stored
  EXPECT_EQ(s.inserts, 0u);          // nor counted as inserted (env steps)
  EXPECT_EQ(s.rejected, 1u);         // the refusal
  EXPECT_EQ(s.rejected_values, 1u);  // ... for its values
}

TEST_F(ShardServerTest, RefusesAnObservationBeyondItsColumnsBoundNamingTheColumn) {
  start(bounded_shard());
  Client client(context_, endpoint());
  // Column 1's bound is 20: 25 is beyond it (it would be within column 2's 30).
  client.send(insert_frame(77, 0, 0, 4, [](auto b) { wire::floats(b.getNextObservations())[3 * 3 + 1] = -25.0f; }));
  auto r = client.next();
  ASSERT_TRUE(r);
  ASSERT_EQ(r->which, proto::ReplayReply::ERROR);
  EXPECT_THAT(r->reason, HasSubstr("nextObservations[10] (transition 3, column 1) = -25 is beyond the bound "
                                   "|value| <= 20 (replay.max_abs_obs"));
  EXPECT_EQ(client.stats().rejected_values, 1u);
}

TEST_F(ShardServerTest, StoresTransitionsAtTheBoundsAndAfterARefusalTheStreamGoesOn) {
  start(bounded_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(5, 0, 0, 2, [](auto b) { wire::floats(b.getRewards())[0] = 1e6f; }));  // refused
  ASSERT_TRUE(client.next());
  client.send(insert_frame(5, 0, 0, 2, [](auto b) {  // the same sequence, every value at its bound
    wire::floats(b.getRewards())[0] = -100.0f;
    wire::floats(b.getObservations())[2] = 30.0f;
    wire::floats(b.getNextObservations())[0] = -10.0f;
  }));
  auto ack = client.next();
  ASSERT_TRUE(ack);
  EXPECT_EQ(ack->which, proto::ReplayReply::INSERT_ACK) << ack->reason;
  const Reply s = client.stats();
  EXPECT_EQ(s.size, 2u);
  EXPECT_EQ(s.rejected_values, 1u);
}

TEST_F(ShardServerTest, EchoesWhatItCouldReadOfARejectedRequest) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(/*actor=*/6, /*sequence=*/12, 0, 4, [](auto b) { b.setActionDim(2); }));
  auto r = client.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->actor, 6u);
  EXPECT_EQ(r->sequence, 12u);
  client.send(sample_frame(/*request_id=*/99, 0));
  r = client.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->request_id, 99u);
}

TEST_F(ShardServerTest, ARejectedInsertDoesNotUseUpItsSequenceNumber) {
  start(small_shard());
  Client client(context_, endpoint());
  client.send(insert_frame(4, 0, 0, 4, [](auto b) { b.setObsDim(2); }));  // rejected
  ASSERT_TRUE(client.next());
  client.send(insert_frame(4, 0, 0, 4));                                 // the fixed resend
  auto r = client.next();
  ASSERT_TRUE(r);
  EXPECT_EQ(r->which, proto::ReplayReply::INSERT_ACK);
  const Reply s = client.stats();
  EXPECT_EQ(s.size, 4u);         // stored, not taken for a duplicate
  EXPECT_EQ(s.duplicates, 0u);
  EXPECT_EQ(s.rejected, 1u);
}

TEST_F(ShardServerTest, CountersAfterStoppingMatchTheStats) {
  start(small_shard());
  {
    Client client(context_, endpoint());
    client.send(insert_frame(0, 0, 0, 4));
    ASSERT_TRUE(client.next());
    client.send(zmq::message_t("12345", 5));
    ASSERT_TRUE(client.next());
  }
  stop();
  EXPECT_EQ(server_->counters().insert_batches, 1u);
  EXPECT_EQ(server_->counters().rejected, 1u);
  EXPECT_EQ(server_->table().size(), 4);
}

// ---- rate limiting ---------------------------------------------------------------------

TEST_F(ShardServerTest, HoldsASampleBeyondTheRatioUntilTheNextInsert) {
  start(rate_limited_shard());
  Client actor(context_, endpoint()), learner(context_, endpoint()), monitor(context_, endpoint());
  actor.send(insert_frame(0, 0, 0, 4));             // inserts 4, diff 4
  ASSERT_TRUE(actor.next());
  learner.send(sample_frame(1, 4));                 // diff 4 - 4 = 0 >= 0: served
  auto first = learner.next();
  ASSERT_TRUE(first);
  EXPECT_EQ(first->which, proto::ReplayReply::SAMPLE);

  learner.send(sample_frame(2, 4));                 // diff 0 - 4 < 0: held
  EXPECT_FALSE(learner.next(kSilenceMs));
  const Reply held = monitor.stats();
  EXPECT_EQ(held.pending_samples, 1u);
  EXPECT_EQ(held.samples, 4u);

  actor.send(insert_frame(0, 1, 4, 4));             // inserts 8, diff 4: releases it
  ASSERT_TRUE(actor.next());
  auto second = learner.next();
  ASSERT_TRUE(second) << "the held sample was not released by the insert";
  EXPECT_EQ(second->which, proto::ReplayReply::SAMPLE);
  EXPECT_EQ(second->request_id, 2u);
  const Reply after = monitor.stats();
  EXPECT_EQ(after.pending_samples, 0u);
  EXPECT_EQ(after.samples, 8u);
  EXPECT_GT(after.sample_batches, 1u);
}

TEST_F(ShardServerTest, HoldsAnInsertTooFarAheadUntilTheNextSample) {
  start(rate_limited_shard());
  Client actor(context_, endpoint()), learner(context_, endpoint()), monitor(context_, endpoint());
  actor.send(insert_frame(0, 0, 0, 4));             // inserts 4, diff 4
  ASSERT_TRUE(actor.next());
  actor.send(insert_frame(0, 1, 4, 4));             // inserts 8, diff 8 <= 8
  ASSERT_TRUE(actor.next());
  actor.send(insert_frame(0, 2, 8, 4));             // diff would be 12 > 8: held
  EXPECT_FALSE(actor.next(kSilenceMs));
  const Reply held = monitor.stats();
  EXPECT_EQ(held.pending_inserts, 1u);
  EXPECT_EQ(held.size, 8u);                         // not stored while it waits

  learner.send(sample_frame(1, 4));                 // samples 4: diff 4, room for 4 more
  ASSERT_TRUE(learner.next());
  auto ack = actor.next();
  ASSERT_TRUE(ack) << "the held insert was not released by the sample";
  EXPECT_EQ(ack->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_EQ(ack->sequence, 2u);
  EXPECT_EQ(ack->shard_inserts, 12u);
  EXPECT_EQ(monitor.stats().pending_inserts, 0u);
}

// ---- through the role clients ----------------------------------------------------------

TEST_F(ShardServerTest, StoresWhatAReplayWriterSendsAndServesItToAReplaySampler) {
  ShardOptions o = small_shard();
  o.min_size = 10;
  start(o);
  WriterOptions w;
  w.endpoints = {endpoint()};
  w.actor_id = 0;
  w.obs_dim = kObsDim;
  w.action_dim = kActionDim;
  w.send_batch = 4;
  w.max_in_flight = 2;
  ReplayWriter writer(context_, w);
  for (int id = 0; id < 10; ++id) {
    std::vector<float> obs, next;
    for (int j = 0; j < kObsDim; ++j) {
      obs.push_back(obs_of(id, j));
      next.push_back(next_obs_of(id, j));
    }
    const float action = action_of(id);
    for (int tries = 0; writer.blocked() && tries < 100; ++tries) writer.wait(20);
    ASSERT_FALSE(writer.blocked());
    writer.add({obs, {&action, 1}, float(id), discount_of(id), next, terminated_of(id), truncated_of(id)});
  }
  ASSERT_TRUE(flush_within(writer, kReplyMs));       // 4 + 4 + a partial 2
  EXPECT_EQ(writer.in_flight(), 0);
  EXPECT_EQ(writer.sent_batches(), 3u);
  EXPECT_EQ(writer.shard_inserts(0), 10u);

  SamplerOptions s;
  s.endpoints = {endpoint()};
  s.batch_size = 16;
  s.obs_dim = kObsDim;
  s.action_dim = kActionDim;
  s.prefetch = 1;
  ReplaySampler sampler(context_, s);
  Batch batch(kObsDim, kActionDim, 16);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  EXPECT_EQ(sampler.env_steps(), 10u);
  EXPECT_EQ(sampler.replay_size(), 10u);
  for (int i = 0; i < 16; ++i) {
    const int id = int(batch.rewards[i]);
    ASSERT_GE(id, 0);
    ASSERT_LT(id, 10);
    EXPECT_EQ(batch.obs(0, i), obs_of(id, 0));
    EXPECT_EQ(batch.obs(2, i), obs_of(id, 2));
    EXPECT_EQ(batch.next_obs(1, i), next_obs_of(id, 1));
    EXPECT_EQ(batch.actions(0, i), action_of(id));
    EXPECT_EQ(batch.discounts[i], discount_of(id));
    EXPECT_EQ(batch.keys[size_t(i)], uint64_t(id));     // the only writer: key = id
    EXPECT_EQ(batch.shards[size_t(i)], 0);
    EXPECT_DOUBLE_EQ(batch.probabilities[size_t(i)], 1.0 / 10);  // one shard, uniform
  }
  EXPECT_EQ(batch.replay_size, 10u);
}

}  // namespace
}  // namespace polyak::replay
