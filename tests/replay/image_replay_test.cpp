// Image observations through replay: the writer sends each distinct frame of a batch once as
// uint8, the shards keep each frame once, and the sampler rebuilds the float stacks exactly.
#include <gtest/gtest.h>

#include <atomic>
#include <memory>
#include <string>
#include <thread>
#include <vector>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/frame_compression.h"
#include "common/wire.h"
#include "polyak/proto/replay.capnp.h"
#include "replay/sampler.h"
#include "replay/shard_server.h"
#include "replay/writer.h"
#include "tests/replay/ask_stats.h"
#include "tests/replay/flush_within.h"
#include "tests/replay/request_frames.h"
#include "tests/support/files.h"

namespace polyak::replay {
namespace {

constexpr int kFrameBytes = 24;  // a 6 x 4 grey frame
constexpr int kStack = 3;
constexpr int kObsDim = kStack * kFrameBytes;
constexpr int kReplyMs = 2000;

// Pixel p of frame f of episode e: every frame differs, and its values span 0..255.
float pixel(int e, int f, int p) { return float((e * 101 + f * 7 + p * 11) % 256); }

// The stack a frame-stacked episode observes at step t (padded with its first frame).
std::vector<float> stack_at(int e, int t) {
  std::vector<float> obs;
  for (int j = 0; j < kStack; ++j) {
    const int f = std::max(0, t - kStack + 1 + j);
    for (int p = 0; p < kFrameBytes; ++p) obs.push_back(pixel(e, f, p));
  }
  return obs;
}

// Transition id = e * 1000 + t: step t of episode e, observing stack t, then stack t + 1.
struct Step {
  Step(int e, int t) : obs(stack_at(e, t)), next(stack_at(e, t + 1)), reward(float(e * 1000 + t)) {}
  TransitionView view() const { return {obs, action, reward, 0.99f, next, false, false}; }
  std::vector<float> obs, next;
  std::array<float, 1> action{0.25f};
  float reward;
};

struct FrameStats {
  uint64_t size = 0, frames_in_use = 0, frame_capacity = 0, memory = 0;
};

FrameStats stats_of(zmq::context_t& context, const std::string& endpoint) {
  FrameStats out;
  ask_stats(context, endpoint, kReplyMs, [&](proto::ReplayStats::Reader s) {
    out = {s.getSize(), s.getFramesInUse(), s.getFrameCapacity(), s.getMemoryBytes()};
  });
  return out;
}

class ImageReplayTest : public ::testing::TestWithParam<bool> {
 protected:
  void start(int shards, int64_t frame_capacity) {
    for (int i = 0; i < shards; ++i) {
      ShardOptions o;
      o.index = i;
      o.endpoint = "tcp://127.0.0.1:*";
      o.capacity = 1000;
      o.obs_dim = kObsDim;
      o.action_dim = 1;
      o.frames = {kFrameBytes, kStack, frame_capacity};
      o.min_size = 1;
      o.error_buffer = 1e6;
      o.max_insert_batch = 64;
      o.max_sample_batch = 256;
      o.seed = 5 + uint64_t(i);
      servers_.push_back(std::make_unique<ShardServer>(context_, o));
      ShardServer* server = servers_.back().get();
      threads_.emplace_back([this, server] { server->run(stop_); });
      endpoints_.push_back(server->endpoint());
    }
  }
  void TearDown() override {
    stop_ = true;
    for (auto& t : threads_) t.join();
  }
  WriterOptions writer_options(int send_batch) const {
    WriterOptions w;
    w.endpoints = endpoints_;
    w.obs_dim = kObsDim;
    w.frame_bytes = kFrameBytes;
    w.compress_frames = GetParam();
    w.action_dim = 1;
    w.send_batch = send_batch;
    return w;
  }
  // Episodes of `length` steps, `episodes` of them, then a flush.
  void write(ReplayWriter& writer, int episodes, int length) {
    for (int tries = 0; !writer.welcomed() && tries < 100; ++tries) writer.wait(20);
    for (int e = 0; e < episodes; ++e) {
      for (int t = 0; t < length; ++t) {
        for (int tries = 0; writer.blocked() && tries < 100; ++tries) writer.wait(20);
        ASSERT_FALSE(writer.blocked());
        writer.add(Step(e, t).view());
      }
    }
    ASSERT_TRUE(flush_within(writer, kReplyMs));
  }
  SamplerOptions sampler_options(int batch) const {
    SamplerOptions s;
    s.endpoints = endpoints_;
    s.batch_size = batch;
    s.obs_dim = kObsDim;
    s.action_dim = 1;
    s.frame_bytes = kFrameBytes;
    s.prefetch = 1;
    s.seed = 3;
    return s;
  }

  zmq::context_t context_{1};
  std::atomic<bool> stop_{false};
  std::vector<std::unique_ptr<ShardServer>> servers_;
  std::vector<std::thread> threads_;
  std::vector<std::string> endpoints_;
};

// Each test with the frames compressed on the wire (replay.compress_frames) and raw.
INSTANTIATE_TEST_SUITE_P(Wire, ImageReplayTest, ::testing::Values(true, false),
                         [](const auto& info) { return info.param ? "zstd" : "raw"; });

TEST_P(ImageReplayTest, SampledStacksAreTheObservationsWrittenAndEachFrameIsStoredOnce) {
  start(/*shards=*/2, /*frame_capacity=*/4000);
  ReplayWriter writer(context_, writer_options(/*send_batch=*/16));
  write(writer, /*episodes=*/3, /*length=*/101);  // the last batch is partial
  // Each 16-transition message stores its 16 newest frames and up to 3 older ones (a new
  // episode's first stack is one frame): about 1.2 frames a transition, not 2 x 3.
  const FrameStats a = stats_of(context_, endpoints_[0]), b = stats_of(context_, endpoints_[1]);
  EXPECT_EQ(a.size + b.size, 303u);
  EXPECT_EQ(a.frame_capacity, 4000u);
  EXPECT_LE(a.frames_in_use + b.frames_in_use, 303u + 20u * 4u);
  EXPECT_GE(a.frames_in_use + b.frames_in_use, 303u);

  ReplaySampler sampler(context_, sampler_options(256));
  Batch batch(kObsDim, 1, 256);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  EXPECT_EQ(batch.obs_dtype, Dtype::kUint8);
  for (int c = 0; c < 256; ++c) {
    const int id = int(batch.rewards[c]), e = id / 1000, t = id % 1000;
    ASSERT_TRUE(e < 3 && t < 101) << id;
    const Step want(e, t);
    for (int k = 0; k < kObsDim; ++k) {
      ASSERT_EQ(batch.obs(k, c), want.obs[size_t(k)]) << "id " << id << " value " << k;
      ASSERT_EQ(batch.next_obs(k, c), want.next[size_t(k)]) << "id " << id << " value " << k;
    }
    EXPECT_EQ(batch.actions(0, c), 0.25f);
  }
}

TEST_P(ImageReplayTest, AShardShortOfFramesKeepsTheNewestTransitionsWhole) {
  // 50 frames for up to 1000 transitions: the oldest go once the frames run out.
  start(/*shards=*/1, /*frame_capacity=*/50);
  ReplayWriter writer(context_, writer_options(/*send_batch=*/8));
  write(writer, /*episodes=*/1, /*length=*/200);
  const FrameStats s = stats_of(context_, endpoints_[0]);
  EXPECT_LE(s.frames_in_use, 50u);
  EXPECT_LT(s.size, 50u);
  EXPECT_GE(s.size, 24u);
  ReplaySampler sampler(context_, sampler_options(128));
  Batch batch(kObsDim, 1, 128);
  ASSERT_TRUE(sampler.next(batch, kReplyMs));
  for (int c = 0; c < 128; ++c) {
    const int t = int(batch.rewards[c]);
    EXPECT_GE(t, 200 - int(s.size));
    const Step want(0, t);
    for (int k = 0; k < kObsDim; ++k) ASSERT_EQ(batch.next_obs(k, c), want.next[size_t(k)]) << t;
  }
}

// ---- durability ------------------------------------------------------------------------

// Insert message `sequence` of actor 0 as a writer builds it: episode 0's steps
// 8 sequence .. 8 sequence + 7, each distinct frame once (compressed or not).
zmq::message_t image_insert(uint64_t sequence, bool compress) {
  constexpr int n = 8;
  const int first = int(sequence) * n, first_frame = std::max(0, first - kStack + 1);
  std::vector<uint8_t> frames;
  for (int f = first_frame; f <= first + n; ++f) {
    for (int p = 0; p < kFrameBytes; ++p) frames.push_back(uint8_t(pixel(0, f, p)));
  }
  capnp::MallocMessageBuilder message;
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  b.setSequence(sequence);
  b.setWriterIncarnation(7);
  b.setCount(n);
  b.setObsDim(kObsDim);
  b.setActionDim(1);
  b.setFrameBytes(kFrameBytes);
  FrameCompressor compressor(frames.size());
  const auto packed = compress ? compressor.compress(frames) : std::span<const uint8_t>(frames);
  b.setFramesZstd(compress);
  std::ranges::copy(packed, b.initFrames(uint32_t(packed.size())).begin());
  auto obs = b.initObservationFrames(n * kStack);
  auto next = b.initNextObservationFrames(n * kStack);
  auto rewards = wire::floats(b.initRewards(n));
  for (int i = 0; i < n; ++i) {
    for (int j = 0; j < kStack; ++j) {
      obs.set(uint32_t(i * kStack + j), uint32_t(std::max(0, first + i - kStack + 1 + j) - first_frame));
      next.set(uint32_t(i * kStack + j), uint32_t(std::max(0, first + i - kStack + 2 + j) - first_frame));
    }
    rewards[size_t(i)] = float(first + i);
  }
  b.initActions(n);
  b.initDiscounts(n);
  b.initTerminated(n);
  b.initTruncated(n);
  return bus::to_frame(message);
}

// Every stored transition's stacks are those of the step its reward names.
void expect_stacks(const Table& table) {
  ASSERT_GT(table.size(), 0);
  for (int64_t i = 0; i < table.size(); ++i) {
    const int64_t slot = (table.inserts() - table.size() + i) % table.capacity();
    const Step want(0, int(table.reward(slot)));
    for (int k = 0; k < 2 * kStack; ++k) {
      const auto frame = table.frame(table.frame_id(slot, k >= kStack, k % kStack));
      const auto& values = k < kStack ? want.obs : want.next;
      for (int p = 0; p < kFrameBytes; ++p) {
        ASSERT_EQ(float(frame[size_t(p)]), values[size_t((k % kStack) * kFrameBytes + p)]) << "slot " << slot;
      }
    }
  }
}

TEST(ImageDurabilityTest, TheJournalAndThenTheSnapshotBringEveryFrameBack) {
  TempDir dir;
  ShardOptions o;
  o.endpoint = "inproc://image-durable";
  o.capacity = 100;
  o.obs_dim = kObsDim;
  o.action_dim = 1;
  o.frames = {kFrameBytes, kStack, 40};  // 4 messages of 10-11 frames: the oldest go early
  o.max_insert_batch = 8;
  o.data_dir = dir.path().string();
  o.sync = false;
  o.snapshot_every_s = 3600;
  zmq::context_t context(1);
  int64_t size = 0;
  {
    ShardServer server(context, o);
    server.serve_one(zmq::message_t(std::string("actor")), hello_frame(0, 7));
    for (uint64_t s = 0; s < 10; ++s) server.serve_one(zmq::message_t(std::string("actor")), image_insert(s, s % 2 == 0));
    EXPECT_EQ(server.table().inserts(), 80);
    size = server.table().size();
    EXPECT_LT(size, 80);
    expect_stacks(server.table());
  }  // gone without its final snapshot: the journal alone
  {
    o.endpoint += "-journal";
    ShardServer server(context, o);
    EXPECT_EQ(server.table().inserts(), 80);
    EXPECT_EQ(server.table().size(), size);
    expect_stacks(server.table());
    const std::atomic<bool> stop{true};
    server.run(stop);  // stops at once, with the final snapshot
  }
  o.endpoint += "-snapshot";
  ShardServer server(context, o);
  EXPECT_EQ(server.counters().recovered_items, uint64_t(size));
  EXPECT_LE(server.table().frames_in_use(), 40u);
  expect_stacks(server.table());
  server.serve_one(zmq::message_t(std::string("actor")), image_insert(10, true));  // the stream goes on
  EXPECT_EQ(server.table().inserts(), 88);
  expect_stacks(server.table());
}

// A raw insert request of one image transition, to see what a shard refuses.
struct RawInsert {
  RawInsert(uint32_t frame_bytes, uint32_t frames, std::vector<uint32_t> obs, std::vector<uint32_t> next) {
    auto b = message.initRoot<proto::ReplayRequest>().initInsert();
    b.setCount(1);
    b.setObsDim(kObsDim);
    b.setActionDim(1);
    b.setFrameBytes(frame_bytes);
    b.initFrames(frames * frame_bytes);
    auto o = b.initObservationFrames(uint32_t(obs.size()));
    for (uint32_t i = 0; i < obs.size(); ++i) o.set(i, obs[i]);
    auto n = b.initNextObservationFrames(uint32_t(next.size()));
    for (uint32_t i = 0; i < next.size(); ++i) n.set(i, next[i]);
    b.initActions(1);
    b.initRewards(1);
    b.initDiscounts(1);
    b.initTerminated(1);
    b.initTruncated(1);
  }
  std::string problem(uint64_t max_frames = 100) {
    return wire::check_batch(message.getRoot<proto::ReplayRequest>().getInsert().asReader(), kObsDim, 1, 64,
                             {kFrameBytes, max_frames});
  }
  capnp::MallocMessageBuilder message;
};

// An insert whose compressed frames cannot be read (garbage, or more than a message may
// carry) is refused with an error reply naming it, and stores nothing.
TEST(ImageInsertTest, CompressedFramesThatCannotBeReadAreRefusedNamingWhy) {
  zmq::context_t context(1);
  ShardOptions o;
  o.endpoint = "inproc://image-refusal";
  o.capacity = 100;
  o.obs_dim = kObsDim;
  o.action_dim = 1;
  o.frames = {kFrameBytes, kStack, 100};
  o.max_insert_batch = 4;
  ShardServer server(context, o);
  zmq::socket_t client(context, zmq::socket_type::dealer);
  client.set(zmq::sockopt::routing_id, "hostile");
  client.connect(o.endpoint);
  const auto refuse = [&](const std::vector<uint8_t>& frames, const std::string& reason) {
    capnp::MallocMessageBuilder message;
    auto b = message.initRoot<proto::ReplayRequest>().initInsert();
    b.setCount(1);
    b.setObsDim(kObsDim);
    b.setActionDim(1);
    b.setFrameBytes(kFrameBytes);
    b.setFramesZstd(true);
    std::copy(frames.begin(), frames.end(), b.initFrames(uint32_t(frames.size())).begin());
    for (auto list : {b.initObservationFrames(kStack), b.initNextObservationFrames(kStack)}) {
      for (uint32_t i = 0; i < kStack; ++i) list.set(i, 0);
    }
    b.initActions(1);
    b.initRewards(1);
    b.initDiscounts(1);
    b.initTerminated(1);
    b.initTruncated(1);
    const uint64_t rejected = server.counters().rejected;
    server.serve_one(zmq::message_t(std::string("hostile")), bus::to_frame(message));
    EXPECT_EQ(server.counters().rejected, rejected + 1) << reason;
    zmq::message_t reply;
    ASSERT_TRUE(client.recv(reply, zmq::recv_flags::dontwait));
    bus::InboundMessage in(std::move(reply));
    const std::string said = in.root<proto::ReplayReply>().getError().getReason();
    EXPECT_NE(said.find(reason), std::string::npos) << said;
  };
  refuse(std::vector<uint8_t>(64, 0x5a), "not zstd-compressed");
  // A bomb: 2 MB of zeros compress to a few hundred bytes; a message may carry 2 x 3 x 4 frames.
  FrameCompressor compressor(2 << 20);
  const auto bomb = compressor.compress(std::vector<uint8_t>(2 << 20, 0));
  refuse({bomb.begin(), bomb.end()}, "more than the " + std::to_string(2 * kStack * 4 * kFrameBytes) + " allowed");
  EXPECT_EQ(server.table().size(), 0);
}

TEST(ImageBatchCheckTest, RefusesBatchesWhoseFramesOrIndicesDoNotFitNamingThem) {
  EXPECT_EQ(RawInsert(kFrameBytes, 4, {0, 1, 2}, {1, 2, 3}).problem(), "");
  EXPECT_NE(RawInsert(kFrameBytes, 4, {0, 1, 2}, {1, 2, 4}).problem().find("nextObservationFrames[2] = 4 names no frame"),
            std::string::npos);
  EXPECT_NE(RawInsert(kFrameBytes, 4, {0, 1}, {1, 2, 3}).problem().find("observationFrames"), std::string::npos);
  EXPECT_NE(RawInsert(kFrameBytes, 0, {0, 0, 0}, {0, 0, 0}).problem().find("expected 1 to 100 whole frames"),
            std::string::npos);
  EXPECT_NE(RawInsert(kFrameBytes, 4, {0, 1, 2}, {1, 2, 3}).problem(3).find("expected 1 to 3"), std::string::npos);
  EXPECT_NE(RawInsert(kFrameBytes + 1, 4, {0, 1, 2}, {1, 2, 3}).problem().find("frameBytes 25 does not match"),
            std::string::npos);
  // A float table refuses frames.
  RawInsert frames(kFrameBytes, 4, {0, 1, 2}, {1, 2, 3});
  EXPECT_NE(wire::check_batch(frames.message.getRoot<proto::ReplayRequest>().getInsert().asReader(), kObsDim, 1, 64)
                .find("stores float observations"),
            std::string::npos);
}

}  // namespace
}  // namespace polyak::replay
