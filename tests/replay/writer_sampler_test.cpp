// The roles' replay clients against real shard servers: ReplayWriter spreading insert
// messages over shards, ReplaySampler assembling one training batch from every shard.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <tuple>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/clock.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/sampler.h"
#include "replay/shard_server.h"
#include "replay/writer.h"
#include "tests/replay/ask_stats.h"
#include "tests/replay/flush_within.h"
#include "tests/replay/numbered_transition.h"

namespace polyak::replay {
namespace {

using ::testing::HasSubstr;

constexpr int kObsDim = 3;
constexpr int kActionDim = 1;
constexpr int kReplyMs = 2000;

using Numbered = NumberedTransition;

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
  SamplerOptions sampler_options(int batch_size, int prefetch = 1) const {
    SamplerOptions s;
    s.endpoints = endpoints_;
    s.batch_size = batch_size;
    s.obs_dim = kObsDim;
    s.action_dim = kActionDim;
    s.prefetch = prefetch;
    s.seed = 11;
    return s;
  }

  zmq::context_t context_{1};
  std::atomic<bool> stop_{false};
  std::vector<std::unique_ptr<ShardServer>> servers_;
  std::vector<std::thread> threads_;
  std::vector<std::string> endpoints_;
};

// Adds transitions first .. last, waiting (bounded) whenever the writer is blocked. As an
// actor does, it first waits (bounded) for every shard's welcome: before it, round robin
// passes over a shard.
void add_numbered(ReplayWriter& writer, int first, int last) {
  for (int tries = 0; !writer.welcomed() && tries < 100; ++tries) writer.wait(20);
  for (int id = first; id <= last; ++id) {
    for (int tries = 0; writer.blocked() && tries < 100; ++tries) writer.wait(20);
    ASSERT_FALSE(writer.blocked()) << "writer still blocked before transition " << id;
    writer.add(Numbered(id).view());
  }
}

// Asks a shard directly for its stats (size, inserts, pending samples, ...).
struct ShardStats {
  uint64_t size = 0, inserts = 0, sample_batches = 0, duplicates = 0, priority_updates = 0, stale_updates = 0;
  uint32_t pending_inserts = 0, pending_samples = 0;
  double mass = 0;
};
ShardStats stats_of(zmq::context_t& context, const std::string& endpoint) {
  ShardStats out;
  ask_stats(context, endpoint, kReplyMs, [&](proto::ReplayStats::Reader s) {
    out.size = s.getSize();
    out.inserts = s.getInserts();
    out.sample_batches = s.getSampleBatches();
    out.pending_inserts = s.getPendingInserts();
    out.pending_samples = s.getPendingSamples();
    out.duplicates = s.getDuplicates();
    out.priority_updates = s.getPriorityUpdates();
    out.stale_updates = s.getStaleUpdates();
    out.mass = s.getMass();
  });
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
  ReplaySampler sampler(context_, sampler_options(128));
  Batch batch(kObsDim, kActionDim, 128);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  std::set<int> shard0 = range(0, 3), shard1 = range(4, 7);
  for (int id : range(8, 11)) shard0.insert(id);
  for (int id : range(12, 15)) shard1.insert(id);
  for (int c = 0; c < 128; ++c) {
    const int id = int(batch.rewards[c]);
    EXPECT_TRUE((batch.shards[size_t(c)] == 0 ? shard0 : shard1).count(id)) << "id " << id << " in column " << c;
  }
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

// A hello the shard refuses for good (here: an actor id outside the run) ends the writer
// with the shard's reason, rather than being resent every resend_after_s forever.
TEST_F(WriterSamplerTest, AHelloTheShardRefusesEndsTheWriterWithTheShardsReason) {
  ShardOptions o = shard_options(0, 1);
  o.max_actors = 2;
  start(o);
  WriterOptions w = writer_options(/*actor_id=*/5, /*send_batch=*/4);
  w.resend_after_s = 0.05;
  ReplayWriter writer(context_, w);
  try {
    for (int i = 0; i < 100 && !writer.welcomed(); ++i) writer.wait(20);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("refused hello"));
    EXPECT_THAT(e.what(), HasSubstr("actorId 5 not allowed; allowed: 0 to 1"));
  }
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

  ReplaySampler sampler(context_, sampler_options(4));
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

// A stand-in shard: a ROUTER that keeps the bytes of every frame and acknowledges inserts,
// except the first `drop_first` (kept, never answered: lost acknowledgements), each after
// `ack_delay_ms` (a slow shard).
class FakeShard {
 public:
  explicit FakeShard(zmq::context_t& context, const std::string& name = "inproc://fake-shard", int drop_first = 0,
                     int ack_delay_ms = 0)
      : socket_(context, zmq::socket_type::router), drop_first_(drop_first), ack_delay_ms_(ack_delay_ms) {
    bus::configure_socket(socket_);
    endpoint_ = bus::bind(socket_, name);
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
        // A writer's hello is answered at once (its stream starts at 0) and not recorded.
        bus::InboundMessage request(zmq::message_t(frame.data(), frame.size()));
        if (request.root<proto::ReplayRequest>().isHello()) {
          capnp::MallocMessageBuilder reply;
          reply.initRoot<proto::ReplayReply>().initWelcome().setActorId(
              request.root<proto::ReplayRequest>().getHello().getActorId());
          (void)socket_.send(identity, zmq::send_flags::sndmore);
          auto out = bus::to_frame(reply);
          (void)socket_.send(out, zmq::send_flags::none);
          continue;
        }
      }
      {
        std::lock_guard lock(mutex_);
        frames_.emplace_back(static_cast<const char*>(frame.data()), frame.size());
      }
      if (drop_first_ > 0) {
        --drop_first_;
        continue;
      }
      if (ack_delay_ms_ > 0) std::this_thread::sleep_for(std::chrono::milliseconds(ack_delay_ms_));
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
  int drop_first_;
  int ack_delay_ms_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// The (actor, sequence) of an insert frame as sent.
std::pair<uint32_t, uint64_t> stream_position(const std::string& bytes) {
  zmq::message_t frame(bytes.data(), bytes.size());
  bus::InboundMessage message(std::move(frame));
  auto b = message.root<proto::ReplayRequest>().getInsert();
  return {b.getActorId(), b.getSequence()};
}
std::vector<uint64_t> sequences_of(const std::vector<std::string>& frames) {
  std::vector<uint64_t> out;
  for (const auto& f : frames) out.push_back(stream_position(f).second);
  return out;
}

// A fresh directory under /tmp, removed afterwards.
class TempDir {
 public:
  TempDir() {
    char name[] = "/tmp/polyak-writer-XXXXXX";
    if (!::mkdtemp(name)) throw std::runtime_error("mkdtemp failed");
    path_ = name;
  }
  ~TempDir() { std::filesystem::remove_all(path_); }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
};

TEST_F(WriterSamplerTest, WriterNumbersEachShardsBatchesFromZero) {
  FakeShard a(context_, "inproc://fake-a"), b(context_, "inproc://fake-b");
  WriterOptions w = writer_options(/*actor_id=*/1, /*send_batch=*/2);
  w.endpoints = {a.endpoint(), b.endpoint()};
  ReplayWriter writer(context_, w);
  add_numbered(writer, 0, 7);                     // 4 batches: shards 1, 0, 1, 0
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_EQ(sequences_of(a.frames()), (std::vector<uint64_t>{0, 1}));  // per (actor, shard)
  EXPECT_EQ(sequences_of(b.frames()), (std::vector<uint64_t>{0, 1}));
  EXPECT_EQ(stream_position(a.frames()[0]).first, 1u);                 // the actor id
  EXPECT_EQ(writer.sent_batches(), 4u);
  EXPECT_EQ(writer.acknowledged_transitions(), 8u);
  EXPECT_EQ(writer.resent_batches(), 0u);
}

TEST_F(WriterSamplerTest, WriterRoutesEveryBatchOfAnActorToOneShardByActor) {
  start(shard_options(0, 1));
  start(shard_options(1, 1));
  start(shard_options(2, 1));
  WriterOptions w = writer_options(/*actor_id=*/4, /*send_batch=*/4);
  w.routing = Routing::kByActor;
  ReplayWriter writer(context_, w);
  add_numbered(writer, 0, 11);                    // 3 batches, all to shard 4 % 3 = 1
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_EQ(writer.shard_inserts(1), 12u);
  EXPECT_EQ(stats_of(context_, endpoints_[0]).size, 0u);
  EXPECT_EQ(stats_of(context_, endpoints_[1]).size, 12u);
  EXPECT_EQ(stats_of(context_, endpoints_[2]).size, 0u);
}

TEST_F(WriterSamplerTest, WriterResendsABatchTheShardLeftUnansweredAfterResendAfterSeconds) {
  FakeShard shard(context_, "inproc://fake-lossy", /*drop_first=*/1);
  WriterOptions w = writer_options(0, /*send_batch=*/4);
  w.endpoints = {shard.endpoint()};
  w.resend_after_s = 0.1;
  ReplayWriter writer(context_, w);
  const double t0 = now_seconds();
  add_numbered(writer, 0, 3);                     // batch 0: its acknowledgement is lost
  ASSERT_TRUE(flush_within(writer, kReplyMs));    // resent after 0.1 s of silence, acked
  EXPECT_GE(now_seconds() - t0, 0.1);
  EXPECT_EQ(sequences_of(shard.frames()), (std::vector<uint64_t>{0, 0}));  // sent, resent
  EXPECT_EQ(writer.resent_batches(), 1u);
  EXPECT_EQ(writer.acknowledged_transitions(), 4u);
}

TEST_F(WriterSamplerTest, WriterCountsABatchOnceWhenItsResendsAreAcknowledgedToo) {
  // Acks take 100 ms, the writer resends after 40 ms of silence: every copy is acked.
  FakeShard shard(context_, "inproc://fake-slow", /*drop_first=*/0, /*ack_delay_ms=*/100);
  WriterOptions w = writer_options(0, /*send_batch=*/4);
  w.endpoints = {shard.endpoint()};
  w.resend_after_s = 0.04;
  ReplayWriter writer(context_, w);
  add_numbered(writer, 0, 3);
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  const double until = now_seconds() + 0.4;       // collect the later acks of the copies
  while (now_seconds() < until) writer.wait(20);
  EXPECT_GE(shard.frames().size(), 2u);           // at least one resend went out
  EXPECT_GE(writer.resent_batches(), 1u);
  EXPECT_EQ(writer.acknowledged_transitions(), 4u);  // 4, not 4 per copy
  EXPECT_EQ(writer.in_flight(), 0);
}

TEST_F(WriterSamplerTest, WriterKeepsALedgerLinePerAcknowledgedBatch) {
  start(shard_options(0, 1));
  start(shard_options(1, 1));
  TempDir dir;
  const std::string ledger = dir.path() + "/acks-0.csv";
  {
    WriterOptions w = writer_options(0, /*send_batch=*/4);
    w.ledger_path = ledger;
    ReplayWriter writer(context_, w);
    add_numbered(writer, 0, 13);                  // shards 0, 1, 0 get 4 each, then 1 gets 2
    ASSERT_TRUE(flush_within(writer, kReplyMs));
    EXPECT_EQ(writer.acknowledged_transitions(), 14u);
  }
  std::ifstream in(ledger);
  std::string header, line;
  std::getline(in, header);
  EXPECT_EQ(header, "actor,shard,sequence,count");
  std::set<std::string> lines;
  while (std::getline(in, line)) lines.insert(line);
  EXPECT_EQ(lines, (std::set<std::string>{"0,0,0,4", "0,0,1,4", "0,1,0,4", "0,1,1,2"}));
}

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

// Shard 0 holds ids 0-29, shard 1 ids 100-109 (one writer per shard): masses 30 and 10.
void fill_30_and_10(zmq::context_t& context, const WriterOptions& w0, const WriterOptions& w1) {
  ReplayWriter a(context, w0), b(context, w1);
  add_numbered(a, 0, 29);
  add_numbered(b, 100, 109);
  ASSERT_TRUE(flush_within(a, kReplyMs));
  ASSERT_TRUE(flush_within(b, kReplyMs));
}

class SamplerSplitTest : public WriterSamplerTest {
 protected:
  void SetUp() override {
    start(shard_options(0, 1));
    start(shard_options(1, 1));
    WriterOptions w0 = writer_options(0, 10), w1 = writer_options(0, 10);
    w0.endpoints = {endpoints_[0]};
    w1.endpoints = {endpoints_[1]};
    fill_30_and_10(context_, w0, w1);
  }
  // Columns drawn from `shard`; checks that each holds one of that shard's transitions.
  static int columns_of(const Batch& batch, int shard) {
    int n = 0;
    for (size_t c = 0; c < batch.shards.size(); ++c) {
      if (batch.shards[c] != shard) continue;
      ++n;
      const int id = int(batch.rewards[int(c)]);
      EXPECT_TRUE(shard == 0 ? id >= 0 && id <= 29 : id >= 100 && id <= 109) << "id " << id << " from shard " << shard;
      EXPECT_EQ(batch.keys[c], uint64_t(shard == 0 ? id : id - 100));  // key = the shard's insert index
    }
    return n;
  }
};

TEST_F(SamplerSplitTest, SplitsEquallyUntilEveryShardHasReportedItsMass) {
  ReplaySampler sampler(context_, sampler_options(10, /*prefetch=*/1));
  Batch batch(kObsDim, kActionDim, 10);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));     // requested before any reply: 1/2 each
  EXPECT_EQ(columns_of(batch, 0), 5);
  EXPECT_EQ(columns_of(batch, 1), 5);
  std::ignore = ids_in(batch, 0, 10);             // every column is a real transition
  for (int c = 0; c < 10; ++c) {
    // share 1/2 times the shard's 1/size: what the draw really had, not 1/40.
    EXPECT_DOUBLE_EQ(batch.probabilities[size_t(c)], batch.shards[size_t(c)] == 0 ? 0.5 / 30 : 0.5 / 10);
  }
  ASSERT_TRUE(sampler.next(batch, kReplyMs));     // requested after the replies: 3/4, 1/4
  const int first = columns_of(batch, 0);
  EXPECT_TRUE(first == 7 || first == 8) << first;  // floor or ceil of 10 * 3/4
}

TEST_F(SamplerSplitTest, SplitsEachBatchInProportionToTheShardsMasses) {
  constexpr int kBatch = 10, kBatches = 200;
  ReplaySampler sampler(context_, sampler_options(kBatch, /*prefetch=*/2));
  Batch batch(kObsDim, kActionDim, kBatch);
  for (int i = 0; i < 2; ++i) ASSERT_TRUE(sampler.next(batch, kReplyMs));  // the equal splits
  int from_first = 0;
  for (int round = 0; round < kBatches; ++round) {
    ASSERT_TRUE(sampler.next(batch, kReplyMs));
    const int n = columns_of(batch, 0);
    ASSERT_TRUE(n == 7 || n == 8) << "batch " << round << ": " << n;  // floor / ceil of 7.5
    ASSERT_EQ(columns_of(batch, 1), kBatch - n);                      // 3 or 2
    from_first += n;
    EXPECT_EQ(batch.replay_size, 40u);
    for (int c = 0; c < kBatch; ++c) {
      // share * 1/size: 3/4 * 1/30 = 1/4 * 1/10 = 1/40, the union's uniform probability.
      ASSERT_NEAR(batch.probabilities[size_t(c)], 1.0 / 40, 1e-15) << "column " << c;
    }
  }
  EXPECT_NEAR(double(from_first) / (kBatch * kBatches), 0.75, 0.02);  // 30 / (30 + 10)
  set_importance_weights(batch, 0.4);
  for (int c = 0; c < kBatch; ++c) EXPECT_NEAR(batch.weights[c], 1.0f, 1e-6f);  // uniform: all 1
  EXPECT_EQ(sampler.env_steps(), 40u);
}

// After one shard of two lost data (or started late) their sizes differ for long, while new
// inserts still split equally. Charged by size, the small shard saw its inserts outrun its
// samples (its insert side waited and blocked the writer) and the large one the opposite
// (its samples waited for inserts the blocked writer never sent): the run stalled, as the
// issue-16 resume did at 5944 of 6000 steps. Charged by credit it goes on.
TEST_F(WriterSamplerTest, ShardsOfVeryUnequalSizeWithEqualNewInsertsNeverStall) {
  for (int s = 0; s < 2; ++s) {
    ShardOptions o = shard_options(s, /*min_size=*/10);
    o.error_buffer = 40;  // spi 1: a shard's inserts wait once 50 ahead of its samples
    start(o);
  }
  // Shard 0 takes 300 transitions sampled by a learner of its own; shard 1 takes 10.
  {
    WriterOptions w = writer_options(1, 10);
    w.endpoints = {endpoints_[0]};
    ReplayWriter only_first(context_, w);
    SamplerOptions so = sampler_options(10, 1);
    so.endpoints = {endpoints_[0]};
    ReplaySampler first_sampler(context_, so);
    Batch batch(kObsDim, kActionDim, 10);
    for (int round = 0; round < 30; ++round) {
      add_numbered(only_first, 1000 + 10 * round, 1009 + 10 * round);
      ASSERT_TRUE(first_sampler.next(batch, kReplyMs)) << "round " << round;
    }
    ASSERT_TRUE(flush_within(only_first, kReplyMs));
  }
  WriterOptions w = writer_options(0, 10);
  w.endpoints = {endpoints_[1]};
  ReplayWriter only_second(context_, w);
  add_numbered(only_second, 0, 9);
  ASSERT_TRUE(flush_within(only_second, kReplyMs));
  // Now one writer over both (round robin: 5 new transitions a round each) and one learner.
  ReplayWriter both(context_, writer_options(2, 10));
  ReplaySampler sampler(context_, sampler_options(10, /*prefetch=*/2));
  Batch batch(kObsDim, kActionDim, 10);
  for (int round = 0; round < 200; ++round) {
    add_numbered(both, 10000 + 10 * round, 10009 + 10 * round);
    ASSERT_TRUE(sampler.next(batch, kReplyMs)) << "round " << round << ": the learner stalled";
  }
  const auto s0 = stats_of(context_, endpoints_[0]), s1 = stats_of(context_, endpoints_[1]);
  EXPECT_GE(s0.inserts, 300u + 900u);  // 200 rounds of 10, round robin (less what is parked)
  EXPECT_GE(s1.inserts, 10u + 900u);
}

TEST_F(SamplerSplitTest, AShardMayServeNoDrawOfABatch) {
  ReplaySampler sampler(context_, sampler_options(/*batch_size=*/1, /*prefetch=*/1));
  Batch batch(kObsDim, kActionDim, 1);
  int per_shard[2] = {0, 0};
  for (int round = 0; round < 100; ++round) {     // one draw each: the other shard gets 0
    ASSERT_TRUE(sampler.next(batch, kReplyMs)) << "batch " << round;
    ++per_shard[batch.shards[0]];
  }
  EXPECT_EQ(per_shard[0] + per_shard[1], 100);
  EXPECT_GT(per_shard[0], 55);                    // ~75 (the first is 50/50)
  EXPECT_GT(per_shard[1], 5);                     // ~25
}

TEST(ImportanceWeightsTest, AreNTimesPToTheMinusBetaDividedByTheLargest) {
  Batch batch(1, 1, 3);
  batch.replay_size = 100;
  batch.probabilities = {0.01, 0.02, 0.005};      // N P = 1, 2, 0.5
  set_importance_weights(batch, 0.5);             // raw 1, 2^-0.5, 0.5^-0.5 = sqrt(2)
  EXPECT_NEAR(batch.weights[0], 1 / std::sqrt(2.0), 1e-6);  // 1 / sqrt(2)
  EXPECT_NEAR(batch.weights[1], 0.5, 1e-6);                 // 2^-0.5 / sqrt(2)
  EXPECT_NEAR(batch.weights[2], 1.0, 1e-6);                 // the largest
  set_importance_weights(batch, 1.0);             // raw 1, 0.5, 2
  EXPECT_NEAR(batch.weights[0], 0.5, 1e-6);
  EXPECT_NEAR(batch.weights[1], 0.25, 1e-6);
  EXPECT_NEAR(batch.weights[2], 1.0, 1e-6);
  set_importance_weights(batch, 0.0);             // beta 0: no correction
  for (int c = 0; c < 3; ++c) EXPECT_EQ(batch.weights[c], 1.0f);
  batch.probabilities = {0.01, 0.01, 0.01};       // uniform: N P = 1
  set_importance_weights(batch, 0.7);
  for (int c = 0; c < 3; ++c) EXPECT_NEAR(batch.weights[c], 1.0f, 1e-6f);
}

TEST(ImportanceWeightsTest, TheBuffersLeastLikelyItemNormalisesNotTheBatchsLargestWeight) {
  Batch batch(1, 1, 3);
  batch.replay_size = 100;
  batch.probabilities = {0.01, 0.02, 0.005};
  batch.min_probability = 0.001;                  // an item not drawn: the buffer's largest weight
  set_importance_weights(batch, 1.0);             // (P_min / P(i))^beta
  EXPECT_NEAR(batch.weights[0], 0.1, 1e-7);
  EXPECT_NEAR(batch.weights[1], 0.05, 1e-7);
  EXPECT_NEAR(batch.weights[2], 0.2, 1e-7);
  batch.min_probability = 0.01;                   // stale, above a drawn item's: that one is 1
  set_importance_weights(batch, 1.0);
  EXPECT_NEAR(batch.weights[2], 1.0, 1e-7);
  EXPECT_NEAR(batch.weights[0], 0.5, 1e-7);
}

// Two prioritized shards (alpha 1: weight = priority) holding ids 0-3 and 100-103.
class SamplerPrioritiesTest : public WriterSamplerTest {
 protected:
  void SetUp() override {
    for (int i = 0; i < 2; ++i) {
      ShardOptions o = shard_options(i, 1);
      o.selector = SelectorKind::kPrioritized;
      o.priority_exponent = 1.0;
      o.capacity = 4;
      start(o);
    }
    fill(0, 100);
  }
  void fill(int first0, int first1) {
    WriterOptions w0 = writer_options(0, 4), w1 = writer_options(0, 4);
    w0.endpoints = {endpoints_[0]};
    w1.endpoints = {endpoints_[1]};
    w1.actor_id = w0.actor_id = next_actor_++;  // a new writer: a new stream
    ReplayWriter a(context_, w0), b(context_, w1);
    add_numbered(a, first0, first0 + 3);
    add_numbered(b, first1, first1 + 3);
    ASSERT_TRUE(flush_within(a, kReplyMs));
    ASSERT_TRUE(flush_within(b, kReplyMs));
  }
  uint32_t next_actor_ = 0;
};

TEST_F(SamplerPrioritiesTest, SendsEachShardThePrioritiesOfTheItemsItServed) {
  ReplaySampler sampler(context_, sampler_options(8, /*prefetch=*/1));
  Batch batch(kObsDim, kActionDim, 8);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));     // 4 columns from each shard
  std::vector<double> priorities;
  std::map<uint64_t, double> last[2];             // per shard: key -> the priority it ends with
  int columns[2] = {0, 0};
  for (int c = 0; c < 8; ++c) {
    priorities.push_back(2.0 + c);
    last[batch.shards[size_t(c)]][batch.keys[size_t(c)]] = 2.0 + c;
    ++columns[batch.shards[size_t(c)]];
  }
  sampler.update_priorities(batch, priorities);
  for (int s = 0; s < 2; ++s) {
    SCOPED_TRACE(s);
    ShardStats stats;
    for (int i = 0; i < 100; ++i) {               // the update travels on another socket
      stats = stats_of(context_, endpoints_[size_t(s)]);
      if (stats.priority_updates >= uint64_t(columns[s])) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    EXPECT_EQ(stats.priority_updates, uint64_t(columns[s]));  // one per column it served
    double mass = double(4 - last[s].size());     // items not updated: weight 1
    for (const auto& [key, p] : last[s]) mass += p;
    EXPECT_DOUBLE_EQ(stats.mass, mass);
  }
  EXPECT_EQ(sampler.stale_priority_updates(), 0u);
}

TEST_F(SamplerPrioritiesTest, TheLeastLikelyItemOfBothShardsIsTheBatchsMinProbability) {
  ReplaySampler sampler(context_, sampler_options(8, /*prefetch=*/1));
  Batch batch(kObsDim, kActionDim, 8);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  EXPECT_DOUBLE_EQ(batch.min_probability, 1.0 / 8);  // 8 items of priority 1
  // Shard 0's items all get priority 4 (alpha 1: weight 4); shard 1 keeps weight 1.
  std::vector<double> priorities(8, 1.0);
  for (int c = 0; c < 8; ++c) if (batch.shards[size_t(c)] == 0) priorities[size_t(c)] = 4.0;
  sampler.update_priorities(batch, priorities);
  for (int i = 0; i < 100 && stats_of(context_, endpoints_[0]).priority_updates < 4; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  const double mass0 = stats_of(context_, endpoints_[0]).mass, mass1 = stats_of(context_, endpoints_[1]).mass;
  ASSERT_DOUBLE_EQ(mass1, 4.0);
  // Two batches on, the shares are the updated masses' (each request is split by the masses
  // last reported); the least likely item is one of shard 1's, or shard 0's untouched ones.
  for (int i = 0; i < 3; ++i) ASSERT_TRUE(sampler.next(batch, kReplyMs));
  const double least_weight = mass0 < 16.0 ? 1.0 : 4.0;
  EXPECT_DOUBLE_EQ(batch.min_probability, least_weight / (mass0 + mass1));
  for (int c = 0; c < 8; ++c) EXPECT_GE(batch.probabilities[size_t(c)], batch.min_probability) << "column " << c;
}

TEST_F(SamplerPrioritiesTest, CountsUpdatesForItemsEvictedSinceTheyWereDrawn) {
  ReplaySampler sampler(context_, sampler_options(8, /*prefetch=*/1));
  Batch batch(kObsDim, kActionDim, 8);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  fill(10, 110);                                  // capacity 4: every drawn item is evicted
  sampler.update_priorities(batch, std::vector<double>(8, 3.0));
  for (int i = 0; i < 100 && sampler.stale_priority_updates() < 8; ++i) {
    (void)sampler.next(batch, 10);                // receives the priority acks
  }
  EXPECT_EQ(sampler.stale_priority_updates(), 8u);
  EXPECT_EQ(stats_of(context_, endpoints_[0]).priority_updates, 0u);
  EXPECT_EQ(stats_of(context_, endpoints_[1]).priority_updates, 0u);
}

TEST_F(WriterSamplerTest, UpdatePrioritiesRefusesBadValuesNamingTheColumn) {
  start(shard_options(0, 1));
  ReplaySampler sampler(context_, sampler_options(3));
  Batch batch(kObsDim, kActionDim, 3);            // keys 0, shard 0: never sent anyway
  const double nan = std::numeric_limits<double>::quiet_NaN();
  try {
    sampler.update_priorities(batch, std::vector<double>{1.0, nan, 1.0});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("priority of batch column 1 is nan"));
  }
  try {
    sampler.update_priorities(batch, std::vector<double>{1.0, 1.0, -2.0});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("priority of batch column 2 is -2.0"));
  }
  try {
    sampler.update_priorities(batch, std::vector<double>{1.0});
    FAIL() << "expected std::invalid_argument";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), HasSubstr("1 priorities for a batch of 3"));
  }
  EXPECT_EQ(stats_of(context_, endpoints_[0]).priority_updates, 0u);  // nothing was sent
}

TEST_F(WriterSamplerTest, SamplerKeepsPrefetchRequestsInFlight) {
  start(shard_options(0, 1));
  {
    ReplayWriter writer(context_, writer_options(0, 4));
    add_numbered(writer, 0, 3);
    ASSERT_TRUE(flush_within(writer, kReplyMs));
  }
  ReplaySampler sampler(context_, sampler_options(2, /*prefetch=*/3));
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
  ReplaySampler sampler(context_, sampler_options(4));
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
  // 8 over two shards that have reported no mass yet: 4 each.
  ReplaySampler sampler(context_, sampler_options(8, /*prefetch=*/2));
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
  ReplaySampler sampler(context_, sampler_options(8));  // more than the shard allows
  Batch batch(kObsDim, kActionDim, 8);
  try {
    sampler.next(batch, kReplyMs);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("refused a sample request"));
    EXPECT_THAT(e.what(), HasSubstr("batchSize 8 not allowed"));
  }
}

TEST_F(WriterSamplerTest, SamplerNeedsAShardAPositiveBatchSizeAndPrefetch) {
  SamplerOptions s;
  s.obs_dim = kObsDim;
  s.action_dim = kActionDim;
  EXPECT_THROW(ReplaySampler(context_, s), std::invalid_argument);  // no endpoints
  s.endpoints = {"inproc://a", "inproc://b"};
  s.batch_size = 0;
  EXPECT_THROW(ReplaySampler(context_, s), std::invalid_argument);
  s.batch_size = 4;
  s.prefetch = 0;
  EXPECT_THROW(ReplaySampler(context_, s), std::invalid_argument);
}

TEST_F(WriterSamplerTest, WriterNeedsAShard) {
  WriterOptions w;
  w.obs_dim = kObsDim;
  w.action_dim = kActionDim;
  EXPECT_THROW(ReplayWriter(context_, w), std::invalid_argument);
}

// A shard on its own thread that a test can stop (as if its process died) and start again
// on the same endpoint (empty: durability is off, so it is a new shard to its clients).
class RestartableShard {
 public:
  RestartableShard(zmq::context_t& context, ShardOptions options) : context_(context), options_(std::move(options)) { start(); }
  ~RestartableShard() { stop(); }
  void start() {
    stop_ = false;
    server_ = std::make_unique<ShardServer>(context_, options_);
    options_.endpoint = server_->endpoint();  // the port it got: a restart binds it again
    thread_ = std::thread([this] { server_->run(stop_); });
  }
  void stop() {
    if (!server_) return;
    stop_ = true;
    thread_.join();
    server_.reset();
  }
  const std::string& endpoint() const { return options_.endpoint; }

 private:
  zmq::context_t& context_;
  ShardOptions options_;
  std::unique_ptr<ShardServer> server_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

TEST(ShardDownTest, WriterAndSamplerGoOnWithTheOtherShardWhileOneIsDownAndTakeItBack) {
  zmq::context_t context(1);
  RestartableShard a(context, shard_options(0, 1)), b(context, shard_options(1, 1));
  WriterOptions w;
  w.endpoints = {a.endpoint(), b.endpoint()};
  w.obs_dim = kObsDim;
  w.action_dim = kActionDim;
  w.send_batch = 4;
  w.max_in_flight = 2;
  w.resend_after_s = 0.2;
  ReplayWriter writer(context, w);
  for (int i = 0; i < 100 && !writer.welcomed(); ++i) writer.wait(20);
  ASSERT_TRUE(writer.welcomed());
  add_numbered(writer, 0, 31);
  ASSERT_TRUE(flush_within(writer, kReplyMs));

  SamplerOptions s;
  s.endpoints = w.endpoints;
  s.batch_size = 8;
  s.obs_dim = kObsDim;
  s.action_dim = kActionDim;
  s.shard_timeout_s = 0.5;
  ReplaySampler sampler(context, s);
  Batch batch(kObsDim, kActionDim, 8);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  EXPECT_FALSE(sampler.shard_down(1));

  b.stop();
  // The writer goes on: round robin passes over shard 1 once its window is full.
  add_numbered(writer, 32, 95);
  // The sampler hands out what had arrived, waits the timeout once, then draws every batch
  // from shard 0.
  const double t0 = now_seconds();
  int batches = 0;
  while (!sampler.shard_down(1) && now_seconds() - t0 < 3.0) batches += sampler.next(batch, 100);
  EXPECT_TRUE(sampler.shard_down(1));
  EXPECT_LT(now_seconds() - t0, 2.0);
  EXPECT_LE(batches, 2);  // the prefetched ones
  for (int i = 0; i < 5; ++i) {
    ASSERT_TRUE(sampler.next(batch, kReplyMs));
    EXPECT_THAT(batch.shards, ::testing::Each(0)) << "batch " << i;
    for (double p : batch.probabilities) EXPECT_GT(p, 0.0);
  }
  EXPECT_TRUE(sampler.shard_down(1));
  EXPECT_EQ(sampler.shard_down_events(), 1u);

  b.start();
  // The writer resends what shard 1 never acknowledged; the sampler takes it back.
  bool from_b = false;
  for (int i = 0; i < 200 && !from_b; ++i) {
    writer.wait(5);
    if (sampler.next(batch, 50)) from_b = std::ranges::count(batch.shards, 1) > 0;
  }
  EXPECT_TRUE(from_b);
  EXPECT_FALSE(sampler.shard_down(1));
  EXPECT_TRUE(flush_within(writer, kReplyMs));
}

TEST(ShardDownTest, TheLastShardUpIsWaitedForNotSampledAround) {
  zmq::context_t context(1);
  RestartableShard a(context, shard_options(0, 1));
  SamplerOptions s;
  s.endpoints = {a.endpoint()};
  s.batch_size = 4;
  s.obs_dim = kObsDim;
  s.action_dim = kActionDim;
  s.shard_timeout_s = 0.2;
  ReplaySampler sampler(context, s);
  a.stop();
  Batch batch(kObsDim, kActionDim, 4);
  EXPECT_FALSE(sampler.next(batch, 600));
  EXPECT_FALSE(sampler.shard_down(0));
  EXPECT_EQ(sampler.shard_down_events(), 0u);
}

}  // namespace
}  // namespace polyak::replay
