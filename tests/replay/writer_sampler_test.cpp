// The roles' replay clients against real shard servers: ReplayWriter spreading insert
// messages over shards, ReplaySampler assembling one training batch from every shard.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <memory>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/clock.h"
#include "common/config.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/sampler.h"
#include "replay/shard_server.h"
#include "replay/writer.h"
#include "tests/replay/flush_within.h"

namespace polyak::replay {
namespace {

using ::testing::HasSubstr;

constexpr int kObsDim = 3;
constexpr int kActionDim = 1;
constexpr int kReplyMs = 2000;

// Transition number `id` (all fields derived from it; reward = id identifies it).
struct Numbered {
  explicit Numbered(int id)
      : obs{float(id), float(id) + 0.25f, float(id) + 0.5f},
        next_obs{float(id) + 1, float(id) + 1.25f, float(id) + 1.5f},
        action(float(id % 9 - 4) / 4.0f),
        reward(float(id)),
        terminated(id % 4 == 3),
        discount(terminated ? 0.0f : 0.98f),
        truncated(id % 7 == 6) {}
  TransitionView view() const { return {obs, {&action, 1}, reward, discount, next_obs, terminated, truncated}; }

  std::vector<float> obs, next_obs;
  float action, reward;
  bool terminated;
  float discount;
  bool truncated;
};

ShardOptions shard_options(int index, int64_t min_size) {
  ShardOptions o;
  o.index = index;
  o.endpoint = "tcp://127.0.0.1:*";
  o.capacity = 1000;
  o.obs_dim = kObsDim;
  o.action_dim = kActionDim;
  o.min_size = min_size;
  o.samples_per_insert = 1.0;
  o.error_buffer = 10000.0;  // wide unless a test narrows it
  o.max_insert_batch = 64;
  o.max_sample_batch = 64;
  o.seed = 100 + uint64_t(index);
  return o;
}

// Shard servers, each on its own thread, stopped and joined when the test ends.
class WriterSamplerTest : public ::testing::Test {
 protected:
  ShardServer& start(const ShardOptions& options) {
    servers_.push_back(std::make_unique<ShardServer>(context_, options));
    ShardServer* server = servers_.back().get();
    threads_.emplace_back([this, server] { server->run(stop_); });
    endpoints_.push_back(server->endpoint());
    return *server;
  }
  void TearDown() override {
    stop_ = true;
    for (auto& t : threads_) t.join();
  }

  WriterOptions writer_options(uint32_t actor_id, int send_batch, int max_in_flight = 4) const {
    WriterOptions w;
    w.endpoints = endpoints_;
    w.actor_id = actor_id;
    w.obs_dim = kObsDim;
    w.action_dim = kActionDim;
    w.send_batch = send_batch;
    w.max_in_flight = max_in_flight;
    return w;
  }
  SamplerOptions sampler_options(std::vector<int> shard_batch, int prefetch = 1) const {
    SamplerOptions s;
    s.endpoints = endpoints_;
    s.shard_batch = std::move(shard_batch);
    s.obs_dim = kObsDim;
    s.action_dim = kActionDim;
    s.prefetch = prefetch;
    return s;
  }

  zmq::context_t context_{1};
  std::atomic<bool> stop_{false};
  std::vector<std::unique_ptr<ShardServer>> servers_;
  std::vector<std::thread> threads_;
  std::vector<std::string> endpoints_;
};

// Adds transitions first .. last, waiting (bounded) whenever the writer is blocked.
void add_numbered(ReplayWriter& writer, int first, int last) {
  for (int id = first; id <= last; ++id) {
    for (int tries = 0; writer.blocked() && tries < 100; ++tries) writer.wait(20);
    ASSERT_FALSE(writer.blocked()) << "writer still blocked before transition " << id;
    writer.add(Numbered(id).view());
  }
}

// Asks a shard directly for its stats (size, inserts, pending samples).
struct ShardStats {
  uint64_t size = 0, inserts = 0, sample_batches = 0;
  uint32_t pending_inserts = 0, pending_samples = 0;
};
ShardStats stats_of(zmq::context_t& context, const std::string& endpoint) {
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  bus::configure_socket(socket);
  bus::connect(socket, endpoint);
  capnp::MallocMessageBuilder request;
  request.initRoot<proto::ReplayRequest>().setStats();
  auto frame = bus::to_frame(request);
  (void)socket.send(frame, zmq::send_flags::none);
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  ShardStats out;
  if (bus::poll(&item, 1, kReplyMs) == 0) {
    ADD_FAILURE() << "no stats reply from " << endpoint;
    return out;
  }
  zmq::message_t reply;
  (void)socket.recv(reply, zmq::recv_flags::dontwait);
  bus::InboundMessage message(std::move(reply));
  auto s = message.root<proto::ReplayReply>().getStats();
  out.size = s.getSize();
  out.inserts = s.getInserts();
  out.sample_batches = s.getSampleBatches();
  out.pending_inserts = s.getPendingInserts();
  out.pending_samples = s.getPendingSamples();
  return out;
}

// The ids (rewards) in columns [first, first + n) of a batch; checks each column's other
// fields against its id.
std::set<int> ids_in(const Batch& batch, int first, int n) {
  std::set<int> ids;
  for (int c = first; c < first + n; ++c) {
    const int id = int(batch.rewards[c]);
    const Numbered want(id);
    EXPECT_EQ(batch.rewards[c], want.reward) << "column " << c;
    for (int j = 0; j < kObsDim; ++j) {
      EXPECT_EQ(batch.obs(j, c), want.obs[size_t(j)]) << "column " << c;
      EXPECT_EQ(batch.next_obs(j, c), want.next_obs[size_t(j)]) << "column " << c;
    }
    EXPECT_EQ(batch.actions(0, c), want.action) << "column " << c;
    EXPECT_EQ(batch.discounts[c], want.discount) << "column " << c;
    ids.insert(id);
  }
  return ids;
}

bool all_within(const std::set<int>& ids, std::set<int> allowed) {
  for (int id : ids) {
    if (!allowed.count(id)) return false;
  }
  return true;
}

std::set<int> range(int first, int last) {
  std::set<int> s;
  for (int i = first; i <= last; ++i) s.insert(i);
  return s;
}

// ---- ReplayWriter ----------------------------------------------------------------------

TEST_F(WriterSamplerTest, WriterSpreadsBatchesRoundRobinOverTheShards) {
  start(shard_options(0, 1));
  start(shard_options(1, 1));
  ReplayWriter writer(context_, writer_options(/*actor_id=*/0, /*send_batch=*/4));
  add_numbered(writer, 0, 15);                    // 4 batches: shards 0, 1, 0, 1
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_EQ(writer.sent_batches(), 4u);
  EXPECT_EQ(writer.shard_inserts(0), 8u);         // batches 0 and 2
  EXPECT_EQ(writer.shard_inserts(1), 8u);         // batches 1 and 3
  EXPECT_EQ(stats_of(context_, endpoints_[0]).size, 8u);
  EXPECT_EQ(stats_of(context_, endpoints_[1]).size, 8u);

  // Which transitions went where: shard 0 holds ids 0-3 and 8-11.
  ReplaySampler sampler(context_, sampler_options({64, 64}));
  Batch batch(kObsDim, kActionDim, 128);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  std::set<int> shard0 = range(0, 3), shard1 = range(4, 7);
  for (int id : range(8, 11)) shard0.insert(id);
  for (int id : range(12, 15)) shard1.insert(id);
  EXPECT_TRUE(all_within(ids_in(batch, 0, 64), shard0));
  EXPECT_TRUE(all_within(ids_in(batch, 64, 64), shard1));
}

TEST_F(WriterSamplerTest, ActorsStartOnDifferentShards) {
  start(shard_options(0, 1));
  start(shard_options(1, 1));
  ReplayWriter writer(context_, writer_options(/*actor_id=*/1, /*send_batch=*/4));
  add_numbered(writer, 0, 3);                     // one batch: actor 1 starts at shard 1
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_EQ(writer.shard_inserts(0), 0u);
  EXPECT_EQ(writer.shard_inserts(1), 4u);
}

TEST_F(WriterSamplerTest, FlushSendsAPartialBatchAndWaitsForItsAcknowledgement) {
  start(shard_options(0, 1));
  ReplayWriter writer(context_, writer_options(0, /*send_batch=*/4));
  add_numbered(writer, 0, 5);                     // one full batch sent, 2 buffered
  EXPECT_EQ(writer.sent_batches(), 1u);
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_EQ(writer.in_flight(), 0);               // everything acknowledged
  EXPECT_EQ(writer.sent_batches(), 2u);           // + the partial one
  EXPECT_EQ(writer.shard_inserts(0), 6u);         // 4 + 2
  EXPECT_EQ(stats_of(context_, endpoints_[0]).size, 6u);
}

TEST_F(WriterSamplerTest, FlushWithNothingBufferedReturnsAtOnce) {
  start(shard_options(0, 1));
  ReplayWriter writer(context_, writer_options(0, 4));
  const double t0 = now_seconds();
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_LT(now_seconds() - t0, 0.5);
  EXPECT_EQ(writer.sent_batches(), 0u);
}

TEST_F(WriterSamplerTest, WriterBlocksWhileTheShardHoldsItsInserts) {
  // spi 1, min_size 4, buffer 4: max_diff 8, so a third insert of 4 waits for a sample.
  ShardOptions o = shard_options(0, 4);
  o.error_buffer = 4.0;
  start(o);
  ReplayWriter writer(context_, writer_options(0, /*send_batch=*/4, /*max_in_flight=*/1));
  add_numbered(writer, 0, 7);                     // two batches stored: diff 8
  for (int i = 0; i < 50 && writer.in_flight() > 0; ++i) writer.wait(20);
  ASSERT_EQ(writer.in_flight(), 0);
  add_numbered(writer, 8, 11);                    // sent, held by the rate limiter
  EXPECT_EQ(writer.in_flight(), 1);
  for (int id = 12; id <= 15; ++id) writer.add(Numbered(id).view());
  EXPECT_TRUE(writer.blocked());                  // full batch, window of 1 in use
  writer.wait(100);
  EXPECT_TRUE(writer.blocked());                  // still held

  ReplaySampler sampler(context_, sampler_options({4}));
  Batch batch(kObsDim, kActionDim, 4);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));     // diff 4: the held insert proceeds
  for (int i = 0; i < 100 && writer.blocked(); ++i) writer.wait(20);
  EXPECT_FALSE(writer.blocked());                 // its ack came, the next batch went
  EXPECT_GT(writer.blocked_seconds(), 0.05);
}

TEST_F(WriterSamplerTest, WriterThrowsWhenAShardRejectsABatch) {
  ShardOptions o = shard_options(0, 1);
  o.max_insert_batch = 2;                         // the writer sends 4 per message
  start(o);
  ReplayWriter writer(context_, writer_options(0, 4));
  add_numbered(writer, 0, 3);
  try {
    for (int i = 0; i < 100; ++i) writer.wait(20);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("rejected insert 0"));
    EXPECT_THAT(e.what(), HasSubstr("count 4 exceeds the limit of 2"));
  }
}

// A stand-in shard: a ROUTER that keeps the bytes of every frame and acknowledges inserts.
class FakeShard {
 public:
  explicit FakeShard(zmq::context_t& context) : socket_(context, zmq::socket_type::router) {
    bus::configure_socket(socket_);
    endpoint_ = bus::bind(socket_, "inproc://fake-shard");
    thread_ = std::thread([this] { serve(); });
  }
  ~FakeShard() {
    stop_ = true;
    thread_.join();
  }
  const std::string& endpoint() const { return endpoint_; }
  std::vector<std::string> frames() {
    std::lock_guard lock(mutex_);
    return frames_;
  }

 private:
  void serve() {
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    uint64_t inserts = 0;
    while (!stop_) {
      if (bus::poll(&item, 1, 10) == 0) continue;
      zmq::message_t identity, frame;
      if (!socket_.recv(identity, zmq::recv_flags::dontwait)) continue;
      (void)socket_.recv(frame);
      {
        std::lock_guard lock(mutex_);
        frames_.emplace_back(static_cast<const char*>(frame.data()), frame.size());
      }
      bus::InboundMessage in(std::move(frame));
      auto batch = in.root<proto::ReplayRequest>().getInsert();
      inserts += batch.getCount();
      capnp::MallocMessageBuilder reply;
      auto ack = reply.initRoot<proto::ReplayReply>().initInsertAck();
      ack.setActorId(batch.getActorId());
      ack.setSequence(batch.getSequence());
      ack.setShardInserts(inserts);
      (void)socket_.send(identity, zmq::send_flags::sndmore);
      auto out = bus::to_frame(reply);
      (void)socket_.send(out, zmq::send_flags::none);
    }
  }

  zmq::socket_t socket_;
  std::string endpoint_;
  std::mutex mutex_;
  std::vector<std::string> frames_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// True when the bits of `list` past its `bits_per_element * size()` up to the end of its
// last word are all zero: nothing but the list's own values was written there.
bool padding_is_zero(capnp::AnyList::Reader list, size_t bits_per_element) {
  const auto* bytes = list.getRawBytes().begin();
  const size_t used = list.size() * bits_per_element;
  const size_t end = (used + 63) / 64 * 64;
  for (size_t bit = used; bit < end; ++bit) {
    if ((bytes[bit / 8] >> (bit % 8)) & 1) return false;
  }
  return true;
}

TEST_F(WriterSamplerTest, PartialBatchCarriesOnlyTheBufferedTransitions) {
  FakeShard shard(context_);
  WriterOptions w = writer_options(0, /*send_batch=*/8, /*max_in_flight=*/4);
  w.endpoints = {shard.endpoint()};
  ReplayWriter writer(context_, w);
  add_numbered(writer, 1, 8);                     // a full batch: fills every buffer slot
  add_numbered(writer, 9, 11);                    // 3 of 8: the rest hold ids 4 .. 8
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  const auto frames = shard.frames();
  ASSERT_EQ(frames.size(), 2u);

  zmq::message_t frame(frames[1].data(), frames[1].size());
  bus::InboundMessage message(std::move(frame));
  auto b = message.root<proto::ReplayRequest>().getInsert();
  ASSERT_EQ(b.getCount(), 3u);
  EXPECT_EQ(b.getSequence(), 1u);
  EXPECT_EQ(wire::check_batch(b, kObsDim, kActionDim, 8), "");
  for (uint32_t i = 0; i < 3; ++i) {
    const Numbered want(int(9 + i));
    EXPECT_EQ(wire::floats(b.getRewards())[i], want.reward);
    EXPECT_EQ(wire::floats(b.getObservations())[i * kObsDim + 2], want.obs[2]);
    EXPECT_EQ(wire::floats(b.getNextObservations())[i * kObsDim], want.next_obs[0]);
    EXPECT_EQ(b.getTerminated()[i], want.terminated);
  }
  // Nothing of the earlier batch spilled into the message past the ends of the lists.
  EXPECT_TRUE(padding_is_zero(capnp::AnyList::Reader(b.getObservations()), 32)) << "observations";
  EXPECT_TRUE(padding_is_zero(capnp::AnyList::Reader(b.getActions()), 32)) << "actions";
  EXPECT_TRUE(padding_is_zero(capnp::AnyList::Reader(b.getRewards()), 32)) << "rewards";
  EXPECT_TRUE(padding_is_zero(capnp::AnyList::Reader(b.getDiscounts()), 32)) << "discounts";
  EXPECT_TRUE(padding_is_zero(capnp::AnyList::Reader(b.getNextObservations()), 32)) << "nextObservations";
  EXPECT_TRUE(padding_is_zero(capnp::AnyList::Reader(b.getTerminated()), 1)) << "terminated";
  EXPECT_TRUE(padding_is_zero(capnp::AnyList::Reader(b.getTruncated()), 1)) << "truncated";
}

// ---- ReplaySampler ---------------------------------------------------------------------

TEST_F(WriterSamplerTest, SamplerAssemblesABatchWithEachShardsShare) {
  start(shard_options(0, 1));
  start(shard_options(1, 1));
  {
    // Shard 0 gets ids 0-9, shard 1 ids 100-109 (one writer per shard).
    WriterOptions w0 = writer_options(0, 10), w1 = writer_options(0, 10);
    w0.endpoints = {endpoints_[0]};
    w1.endpoints = {endpoints_[1]};
    ReplayWriter a(context_, w0), b(context_, w1);
    add_numbered(a, 0, 9);
    add_numbered(b, 100, 109);
    ASSERT_TRUE(flush_within(a, kReplyMs));
    ASSERT_TRUE(flush_within(b, kReplyMs));
  }
  // learner.batch_size 5 over 2 shards: shares 3 and 2, as the learner computes them.
  RunConfig config;
  config.topology.shards = 2;
  config.learner.batch_size = 5;
  ASSERT_EQ(config.shard_batch(0), 3);
  ASSERT_EQ(config.shard_batch(1), 2);
  ReplaySampler sampler(context_, sampler_options({config.shard_batch(0), config.shard_batch(1)}, /*prefetch=*/2));
  Batch batch(kObsDim, kActionDim, 5);
  for (int round = 0; round < 3; ++round) {       // three batches in a row
    SCOPED_TRACE(round);
    ASSERT_TRUE(sampler.next(batch, kReplyMs));
    EXPECT_TRUE(all_within(ids_in(batch, 0, 3), range(0, 9)));      // columns 0-2: shard 0
    EXPECT_TRUE(all_within(ids_in(batch, 3, 2), range(100, 109)));  // columns 3-4: shard 1
  }
  EXPECT_EQ(sampler.env_steps(), 20u);             // 10 + 10, from the sample replies
  EXPECT_EQ(sampler.replay_size(), 20u);
}

TEST_F(WriterSamplerTest, SamplerKeepsPrefetchRequestsInFlight) {
  start(shard_options(0, 1));
  {
    ReplayWriter writer(context_, writer_options(0, 4));
    add_numbered(writer, 0, 3);
    ASSERT_TRUE(flush_within(writer, kReplyMs));
  }
  ReplaySampler sampler(context_, sampler_options({2}, /*prefetch=*/3));
  auto answered = [&](uint64_t want) {             // sample batches the shard has answered
    ShardStats s;
    for (int i = 0; i < 100; ++i) {
      s = stats_of(context_, endpoints_[0]);
      if (s.sample_batches >= want) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    return s.sample_batches;
  };
  EXPECT_EQ(answered(3), 3u);                      // 3 requested at construction
  Batch batch(kObsDim, kActionDim, 2);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  EXPECT_EQ(answered(4), 4u);                      // one consumed, one more requested
}

TEST_F(WriterSamplerTest, SamplerTimesOutWhileReplayIsBelowMinSize) {
  start(shard_options(0, /*min_size=*/100));
  ReplaySampler sampler(context_, sampler_options({4}));
  Batch batch(kObsDim, kActionDim, 4);
  const double t0 = now_seconds();
  EXPECT_FALSE(sampler.next(batch, 100));
  const double waited = now_seconds() - t0;
  EXPECT_GE(waited, 0.09);
  EXPECT_LT(waited, 1.0);
  EXPECT_GE(sampler.waited_seconds(), 0.09);
}

TEST_F(WriterSamplerTest, RequestStatsUpdatesEnvStepsWhileSamplesAreHeldBack) {
  start(shard_options(0, /*min_size=*/50));
  start(shard_options(1, /*min_size=*/50));
  ReplaySampler sampler(context_, sampler_options({4, 4}, /*prefetch=*/2));
  {
    ReplayWriter writer(context_, writer_options(0, 4));
    add_numbered(writer, 0, 9);                   // shard 0: 4 + 2, shard 1: 4
    ASSERT_TRUE(flush_within(writer, kReplyMs));
  }
  Batch batch(kObsDim, kActionDim, 8);
  EXPECT_FALSE(sampler.next(batch, 50));          // held: below min size
  EXPECT_EQ(sampler.env_steps(), 0u);             // no reply has said anything yet
  sampler.request_stats();
  uint64_t steps = 0;
  for (int i = 0; i < 40 && steps < 10; ++i) {
    EXPECT_FALSE(sampler.next(batch, 25));        // still no batch ...
    steps = sampler.env_steps();
  }
  EXPECT_EQ(steps, 10u);                          // ... but the stats replies counted
  EXPECT_EQ(sampler.replay_size(), 10u);
  EXPECT_EQ(stats_of(context_, endpoints_[0]).pending_samples, 2u);  // prefetch still waits
}

TEST_F(WriterSamplerTest, SamplerThrowsOnAnErrorReply) {
  ShardOptions o = shard_options(0, 1);
  o.max_sample_batch = 4;
  start(o);
  ReplaySampler sampler(context_, sampler_options({8}));  // more than the shard allows
  Batch batch(kObsDim, kActionDim, 8);
  try {
    sampler.next(batch, kReplyMs);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("refused a sample request"));
    EXPECT_THAT(e.what(), HasSubstr("batchSize 8 not allowed"));
  }
}

TEST_F(WriterSamplerTest, SamplerNeedsOneSharePerShard) {
  SamplerOptions s;
  s.endpoints = {"inproc://a", "inproc://b"};
  s.shard_batch = {4};
  EXPECT_THROW(ReplaySampler(context_, s), std::invalid_argument);
}

TEST_F(WriterSamplerTest, WriterNeedsAShard) {
  WriterOptions w;
  w.obs_dim = kObsDim;
  w.action_dim = kActionDim;
  EXPECT_THROW(ReplayWriter(context_, w), std::invalid_argument);
}

}  // namespace
}  // namespace polyak::replay
