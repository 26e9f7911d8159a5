// A durable replay shard across restarts: what it recovers from its data directory (the
// final snapshot, or the journal alone after a crash), what it refuses, and how a
// ReplayWriter's stream resumes against the new incarnation.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <utility>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/shard_server.h"
#include "tests/replay/numbered_transition.h"
#include "tests/replay/request_frames.h"
#include "replay/writer.h"
#include "tests/replay/flush_within.h"

namespace polyak::replay {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr int kObsDim = 3;
constexpr int kActionDim = 1;
constexpr int kReplyMs = 2000;   // an answer that must come
constexpr int kSilenceMs = 100;  // how long an answer that must not come is awaited

// A fresh directory under /tmp per test, removed afterwards.
class TempDir {
 public:
  TempDir() {
    char name[] = "/tmp/polyak-recovery-XXXXXX";
    if (!::mkdtemp(name)) throw std::runtime_error("mkdtemp failed");
    path_ = name;
  }
  ~TempDir() { fs::remove_all(path_); }
  std::string path(const std::string& name) const { return path_ + "/" + name; }

 private:
  std::string path_;
};

using Numbered = NumberedTransition;

// An insert of transitions first_id .. first_id + n - 1.
zmq::message_t insert_frame(uint32_t actor, uint64_t sequence, int first_id, int n) {
  capnp::MallocMessageBuilder message;
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(actor);
  b.setSequence(sequence);
  b.setCount(uint32_t(n));
  b.setObsDim(kObsDim);
  b.setActionDim(kActionDim);
  auto obs = wire::floats(b.initObservations(uint32_t(n * kObsDim)));
  auto next = wire::floats(b.initNextObservations(uint32_t(n * kObsDim)));
  auto act = wire::floats(b.initActions(uint32_t(n)));
  auto rew = wire::floats(b.initRewards(uint32_t(n)));
  auto disc = wire::floats(b.initDiscounts(uint32_t(n)));
  auto term = b.initTerminated(uint32_t(n));
  b.initTruncated(uint32_t(n));
  for (int i = 0; i < n; ++i) {
    const Numbered t(first_id + i);
    for (int j = 0; j < kObsDim; ++j) {
      obs[size_t(i * kObsDim + j)] = t.obs[size_t(j)];
      next[size_t(i * kObsDim + j)] = t.next_obs[size_t(j)];
    }
    act[size_t(i)] = t.action;
    rew[size_t(i)] = t.reward;
    disc[size_t(i)] = t.discount;
    term.set(uint32_t(i), t.terminated);
  }
  return bus::to_frame(message);
}

// The parts of a reply these tests look at.
struct Reply {
  proto::ReplayReply::Which which = proto::ReplayReply::ERROR;
  uint64_t sequence = 0, shard_inserts = 0;  // insertAck
  bool duplicate = false;
  uint32_t updated = 0;                      // priorityAck
  std::string reason;                        // error
};

// A raw DEALER client. Every receive has a timeout.
class Client {
 public:
  Client(zmq::context_t& context, const std::string& endpoint) : socket_(context, zmq::socket_type::dealer) {
    bus::configure_socket(socket_);
    bus::connect(socket_, endpoint);
  }
  void send(zmq::message_t frame) { ASSERT_TRUE(socket_.send(frame, zmq::send_flags::none)); }
  std::optional<Reply> next(int timeout_ms = kReplyMs) {
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    if (bus::poll(&item, 1, timeout_ms) == 0) return std::nullopt;
    zmq::message_t frame;
    if (!socket_.recv(frame, zmq::recv_flags::dontwait)) return std::nullopt;
    bus::InboundMessage message(std::move(frame));
    return bus::decode([&] {
      auto r = message.root<proto::ReplayReply>();
      Reply out;
      out.which = r.which();
      if (r.isInsertAck()) {
        out.sequence = r.getInsertAck().getSequence();
        out.shard_inserts = r.getInsertAck().getShardInserts();
        out.duplicate = r.getInsertAck().getDuplicate();
      } else if (r.isPriorityAck()) {
        out.updated = r.getPriorityAck().getUpdated();
      } else if (r.isError()) {
        out.reason = r.getError().getReason().cStr();
      }
      return out;
    });
  }
  // Inserts and waits for the acknowledgement (which the shard sends after its commit).
  void insert_acknowledged(uint32_t actor, uint64_t sequence, int first_id, int n) {
    send(insert_frame(actor, sequence, first_id, n));
    auto r = next();
    ASSERT_TRUE(r) << "no reply to insert " << actor << "/" << sequence;
    ASSERT_EQ(r->which, proto::ReplayReply::INSERT_ACK) << r->reason;
    ASSERT_EQ(r->sequence, sequence);
  }

 private:
  zmq::socket_t socket_;
};

// A ShardServer serving on its own thread until halt() (run() returns, final snapshot).
class RunningShard {
 public:
  RunningShard(zmq::context_t& context, const ShardOptions& options)
      : server_(std::make_unique<ShardServer>(context, options)) {}
  ~RunningShard() { halt(); }
  void run() {
    thread_ = std::thread([this] { server_->run(stop_); });
  }
  void halt() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  // Only while not running (before run() or after halt()).
  const ShardServer& server() const { return *server_; }

 private:
  std::unique_ptr<ShardServer> server_;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

// A durable shard whose data lives in `dir`/data and which serves on an ipc endpoint in
// `dir`, so its next incarnation can bind the same address.
ShardOptions durable_shard(const TempDir& dir) {
  ShardOptions o;
  o.endpoint = "ipc://" + dir.path("shard.ipc");
  o.capacity = 1000;
  o.obs_dim = kObsDim;
  o.action_dim = kActionDim;
  o.min_size = 1;
  o.samples_per_insert = 1.0;
  o.error_buffer = 10000.0;   // wide unless a test narrows it
  o.max_insert_batch = 64;
  o.max_sample_batch = 64;
  o.data_dir = dir.path("data");
  o.sync = false;             // page cache: survives the process, enough here
  o.snapshot_every_s = 1e6;   // no periodic snapshot: only the final one
  o.seed = 3;
  return o;
}

WriterOptions writer_to(const ShardOptions& shard, int send_batch) {
  WriterOptions w;
  w.endpoints = {shard.endpoint};
  w.actor_id = 0;
  w.obs_dim = kObsDim;
  w.action_dim = kActionDim;
  w.send_batch = send_batch;
  w.max_in_flight = 4;
  return w;
}

// Adds transitions first .. last, waiting (bounded) whenever the writer is blocked.
void add_numbered(ReplayWriter& writer, int first, int last) {
  for (int id = first; id <= last; ++id) {
    for (int tries = 0; writer.blocked() && tries < 100; ++tries) writer.wait(20);
    ASSERT_FALSE(writer.blocked()) << "writer still blocked before transition " << id;
    writer.add(Numbered(id).view());
  }
}

// After a shard's socket closed: gives the writer's socket time to see its connection end,
// so that what it sends next waits for the new incarnation. A batch sent sooner may go
// down the dying connection and be lost; resend_after_s repairs that, but by the silence
// timer rather than the path a test means to exercise.
void let_the_old_connection_close() { std::this_thread::sleep_for(std::chrono::milliseconds(200)); }

// Stored transitions by where they came from: (actor, sequence) -> count.
std::map<std::pair<uint32_t, uint64_t>, int> origins(const Table& table) {
  std::map<std::pair<uint32_t, uint64_t>, int> out;
  for (int64_t slot = 0; slot < table.size(); ++slot) {
    ++out[{origin_actor(table.origin(slot)), origin_sequence(table.origin(slot))}];
  }
  return out;
}

// Stored transitions by id (reward): id -> count.
std::map<int, int> ids(const Table& table) {
  std::map<int, int> out;
  for (int64_t i = 0; i < table.size(); ++i) ++out[int(table.at(i).reward)];
  return out;
}
std::map<int, int> once_each(int first, int last) {
  std::map<int, int> out;
  for (int id = first; id <= last; ++id) out[id] = 1;
  return out;
}

// ---- recovery --------------------------------------------------------------------------

TEST(ShardRecoveryTest, RecoversEveryAcknowledgedInsertFromTheJournalAloneAfterACrash) {
  TempDir dir;
  zmq::context_t context(1);
  ShardOptions o = durable_shard(dir);
  o.selector = SelectorKind::kPrioritized;
  o.priority_exponent = 1.0;
  RunningShard shard(context, o);
  shard.run();
  Client client(context, o.endpoint);
  client.insert_acknowledged(/*actor=*/0, /*sequence=*/0, /*first_id=*/0, /*n=*/4);  // keys 0 .. 3
  client.insert_acknowledged(0, 1, 4, 4);                                             // keys 4 .. 7
  client.insert_acknowledged(0, 2, 8, 4);                                             // keys 8 .. 11
  client.insert_acknowledged(/*actor=*/1, 0, 100, 4);                                 // keys 12 .. 15
  client.insert_acknowledged(1, 1, 104, 4);                                           // keys 16 .. 19
  client.send(priorities_frame({1, 5}, {7.0, 0.5}));  // max priority becomes 7
  auto ack = client.next();
  ASSERT_TRUE(ack);
  ASSERT_EQ(ack->which, proto::ReplayReply::PRIORITY_ACK);
  EXPECT_EQ(ack->updated, 2u);
  // The priority ack goes out before the turn's commit; an insert's ack comes after one,
  // so once it is here the update is in the journal file too.
  client.insert_acknowledged(1, 2, 108, 4);           // keys 20 .. 23, priority 7

  // The crash: a copy of the directory as it is now, while the shard still runs (its
  // destructor would commit and its run() would end with a snapshot).
  const std::string crashed = dir.path("crashed");
  fs::copy(o.data_dir, crashed, fs::copy_options::recursive);
  ASSERT_FALSE(fs::exists(crashed + "/MANIFEST"));    // no snapshot: the journal alone

  ShardOptions again = o;
  again.endpoint = "ipc://" + dir.path("again.ipc");
  again.data_dir = crashed;
  RunningShard recovered(context, again);
  const Table& table = recovered.server().table();
  EXPECT_EQ(table.size(), 24);                        // 6 batches of 4
  EXPECT_EQ(table.inserts(), 24);
  EXPECT_EQ(recovered.server().counters().recovered_items, 24u);
  const std::map<std::pair<uint32_t, uint64_t>, int> acknowledged = {
      {{0, 0}, 4}, {{0, 1}, 4}, {{0, 2}, 4}, {{1, 0}, 4}, {{1, 1}, 4}, {{1, 2}, 4}};
  EXPECT_EQ(origins(table), acknowledged);            // every acknowledged batch, once
  EXPECT_EQ(ids(table)[105], 1);
  const Selector& selector = table.selector();
  EXPECT_EQ(selector.priority(table.slot_of(1)), 7.0);   // updated
  EXPECT_EQ(selector.priority(table.slot_of(5)), 0.5);   // updated
  EXPECT_EQ(selector.priority(table.slot_of(0)), 1.0);   // inserted at the first max, 1
  EXPECT_EQ(selector.priority(table.slot_of(20)), 7.0);  // inserted after: the new max
  EXPECT_EQ(selector.max_priority(), 7.0);
  EXPECT_DOUBLE_EQ(selector.mass(table.size()), 7 + 0.5 + 18 * 1.0 + 4 * 7.0);  // 53.5

  // The recovered delivery streams: a resend is a duplicate, the next batch is stored.
  recovered.run();
  Client resender(context, again.endpoint);
  resender.send(insert_frame(1, 2, 108, 4));
  auto dup = resender.next();
  ASSERT_TRUE(dup);
  ASSERT_EQ(dup->which, proto::ReplayReply::INSERT_ACK);
  EXPECT_TRUE(dup->duplicate);
  EXPECT_EQ(dup->shard_inserts, 24u);                 // not stored again
  resender.insert_acknowledged(0, 3, 12, 4);          // actor 0 continues at 3
  recovered.halt();
  EXPECT_EQ(recovered.server().table().size(), 28);   // 24 + 4
  EXPECT_EQ(recovered.server().counters().duplicates, 1u);
}

TEST(ShardRecoveryTest, RestoresTheTableAndPrioritiesFromTheFinalSnapshot) {
  TempDir dir;
  zmq::context_t context(1);
  ShardOptions o = durable_shard(dir);
  o.selector = SelectorKind::kPrioritized;
  o.priority_exponent = 1.0;
  {
    RunningShard shard(context, o);
    shard.run();
    Client client(context, o.endpoint);
    client.insert_acknowledged(0, 0, 0, 4);           // keys 0 .. 3
    client.send(priorities_frame({2}, {5.0}));
    ASSERT_TRUE(client.next());
    client.insert_acknowledged(0, 1, 4, 4);           // keys 4 .. 7, priority 5
    shard.halt();                                     // run() ends with a snapshot
    EXPECT_EQ(shard.server().counters().snapshots, 1u);
  }
  ASSERT_TRUE(fs::exists(o.data_dir + "/MANIFEST"));

  RunningShard recovered(context, o);
  const Table& table = recovered.server().table();
  EXPECT_EQ(table.size(), 8);
  EXPECT_EQ(origins(table), (std::map<std::pair<uint32_t, uint64_t>, int>{{{0, 0}, 4}, {{0, 1}, 4}}));
  EXPECT_EQ(table.selector().priority(table.slot_of(2)), 5.0);  // updated
  EXPECT_EQ(table.selector().priority(table.slot_of(0)), 1.0);
  EXPECT_EQ(table.selector().priority(table.slot_of(6)), 5.0);  // inserted after the update
  EXPECT_EQ(table.selector().max_priority(), 5.0);
  EXPECT_DOUBLE_EQ(table.selector().mass(table.size()), 3 * 1.0 + 5 * 5.0);  // 28
}

TEST(ShardRecoveryTest, RefusesADataDirectoryWrittenWithAnotherCapacityOrSelectorNamingBoth) {
  TempDir dir;
  zmq::context_t context(1);
  const ShardOptions o = durable_shard(dir);          // capacity 1000, uniform
  {
    RunningShard shard(context, o);
    shard.run();
    Client client(context, o.endpoint);
    client.insert_acknowledged(0, 0, 0, 4);
  }                                                   // halted: final snapshot
  ShardOptions bigger = o;
  bigger.capacity = 2000;
  try {
    ShardServer refused(context, bigger);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("was written with\ncapacity 1000"));
    EXPECT_THAT(e.what(), HasSubstr("configured with\ncapacity 2000"));
  }
  ShardOptions prioritized = o;
  prioritized.selector = SelectorKind::kPrioritized;
  try {
    ShardServer refused(context, prioritized);
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("selector uniform\nbut"));
    EXPECT_THAT(e.what(), HasSubstr("selector prioritized"));
  }
  RunningShard same(context, o);                      // the directory is still good
  EXPECT_EQ(same.server().table().size(), 4);
}

// A directory holding only journal segments (a crash before the first snapshot) is
// checked too (its SETTINGS file): otherwise another capacity or selector would be
// accepted silently, and other dims would make store() read past the journaled lists.
TEST(ShardRecoveryTest, RefusesAJournalWrittenWithAnotherCapacityOrSelector) {
  TempDir dir;
  zmq::context_t context(1);
  const ShardOptions o = durable_shard(dir);          // capacity 1000, uniform
  RunningShard shard(context, o);
  shard.run();
  Client client(context, o.endpoint);
  client.insert_acknowledged(0, 0, 0, 4);
  const std::string crashed = dir.path("crashed");
  fs::copy(o.data_dir, crashed, fs::copy_options::recursive);  // no snapshot in it
  for (const auto& [name, change] : std::vector<std::pair<std::string, std::function<void(ShardOptions&)>>>{
           {"capacity", [](ShardOptions& x) { x.capacity = 2000; }},
           {"selector", [](ShardOptions& x) { x.selector = SelectorKind::kPrioritized; }}}) {
    SCOPED_TRACE(name);
    const std::string copy = dir.path("copy-" + name);
    fs::copy(crashed, copy, fs::copy_options::recursive);
    ShardOptions other = o;
    other.endpoint = "ipc://" + dir.path(name + ".ipc");
    other.data_dir = copy;
    change(other);
    EXPECT_THROW(ShardServer(context, other), std::runtime_error);
  }
}

// ---- the writer's stream across a restart ------------------------------------------------

TEST(ShardRecoveryTest, WriterContinuesAfterTheShardRestartsOnItsDataDirectory) {
  TempDir dir;
  zmq::context_t context(1);
  ShardOptions o = durable_shard(dir);
  o.sync = true;                                      // fdatasync per group commit, once here
  WriterOptions w = writer_to(o, /*send_batch=*/4);
  w.resend_after_s = 1.0;
  auto first = std::make_unique<RunningShard>(context, o);
  first->run();
  ReplayWriter writer(context, w);
  add_numbered(writer, 0, 19);                        // batches 0 .. 4
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_EQ(writer.acknowledged_transitions(), 20u);
  first->halt();
  EXPECT_EQ(first->server().counters().snapshots, 1u);  // the final one
  first.reset();                                      // closes its socket and journal
  let_the_old_connection_close();

  RunningShard second(context, o);
  EXPECT_EQ(second.server().table().size(), 20);      // all of it, from the snapshot
  EXPECT_EQ(second.server().table().inserts(), 20);
  EXPECT_EQ(second.server().counters().recovered_items, 20u);
  second.run();
  add_numbered(writer, 20, 31);                       // batches 5 .. 7: the stream goes on
  ASSERT_TRUE(flush_within(writer, kReplyMs));
  EXPECT_EQ(writer.acknowledged_transitions(), 32u);  // 20 + 12
  second.halt();
  EXPECT_EQ(ids(second.server().table()), once_each(0, 31));  // each exactly once
  EXPECT_EQ(second.server().counters().duplicates, 0u);       // nothing was sent twice
}

TEST(ShardRecoveryTest, WriterResendsTheBatchesARestartedShardNeverStored) {
  TempDir dir;
  zmq::context_t context(1);
  // spi 1, min_size 4, buffer 4: max_diff 8, so the third batch of 4 is parked.
  ShardOptions o = durable_shard(dir);
  o.min_size = 4;
  o.error_buffer = 4.0;
  WriterOptions w = writer_to(o, /*send_batch=*/4);
  w.resend_after_s = 1.0;                             // long: the resend reply comes first
  auto first = std::make_unique<RunningShard>(context, o);
  first->run();
  ReplayWriter writer(context, w);
  add_numbered(writer, 0, 15);                        // 0, 1 stored; 2, 3 parked
  for (int i = 0; i < 100 && writer.acknowledged_transitions() < 8; ++i) writer.wait(20);
  ASSERT_EQ(writer.acknowledged_transitions(), 8u);
  writer.wait(kSilenceMs);
  ASSERT_EQ(writer.in_flight(), 2);                   // batches 2 and 3: unacknowledged
  first->halt();                                      // the parked batches die with it
  first.reset();
  let_the_old_connection_close();

  ShardOptions wide = o;
  wide.error_buffer = 10000.0;                        // the rate limiter may differ
  RunningShard second(context, wide);
  EXPECT_EQ(second.server().table().size(), 8);       // batches 0, 1
  second.run();
  add_numbered(writer, 16, 19);                       // batch 4: ahead of the stream, which
  ASSERT_TRUE(flush_within(writer, kReplyMs));        // expects 2: resend 2, 3, 4
  EXPECT_EQ(writer.resent_batches(), 3u);             // 2, 3, 4, once each
  EXPECT_EQ(writer.acknowledged_transitions(), 20u);
  second.halt();
  EXPECT_EQ(ids(second.server().table()), once_each(0, 19));
  EXPECT_EQ(second.server().counters().resend_requests, 1u);  // for batch 4
  EXPECT_EQ(second.server().counters().duplicates, 0u);
}

// A shard that came back without its journal (replay.durability = "os" after a machine
// crash) answers resend{0}, but the writer dropped batches 0 and 1 when they were
// acknowledged: it renumbers what it still holds (2, 3, 4 become 0, 1, 2), says what was
// lost, and the stream goes on instead of asking for 0 forever.
TEST(ShardRecoveryTest, WriterResendsItsUnacknowledgedBatchesToAShardThatLostAcknowledgedOnes) {
  TempDir dir;
  zmq::context_t context(1);
  ShardOptions o = durable_shard(dir);
  o.min_size = 4;
  o.error_buffer = 4.0;                               // batch 2 onwards parked, as above
  WriterOptions w = writer_to(o, /*send_batch=*/4);
  w.resend_after_s = 0.2;
  auto first = std::make_unique<RunningShard>(context, o);
  first->run();
  ReplayWriter writer(context, w);
  add_numbered(writer, 0, 15);                        // 0, 1 acknowledged; 2, 3 parked
  for (int i = 0; i < 100 && writer.acknowledged_transitions() < 8; ++i) writer.wait(20);
  ASSERT_EQ(writer.acknowledged_transitions(), 8u);
  first->halt();
  first.reset();
  let_the_old_connection_close();

  ShardOptions fresh = o;                             // lost everything: expects 0 again
  fresh.data_dir = dir.path("fresh");
  fresh.error_buffer = 10000.0;
  RunningShard second(context, fresh);
  second.run();
  add_numbered(writer, 16, 19);                       // batch 4
  EXPECT_TRUE(flush_within(writer, kReplyMs));        // 2, 3, 4 stored in the end
  second.halt();
  EXPECT_EQ(ids(second.server().table()), once_each(8, 19));
  EXPECT_GE(second.server().counters().resend_requests, 1u);
  EXPECT_EQ(writer.lost_batches(), 2u);               // 0 and 1: acknowledged, then lost
}

}  // namespace
}  // namespace polyak::replay
