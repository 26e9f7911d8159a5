// The learner's batch pipeline against a real shard server: batches sampled on its I/O
// thread, priorities handed back reaching the shard, the shard's refusals and bad
// priorities surfacing on the caller's thread, prompt shutdown, the I/O thread kept off
// the compute thread's CPU, and a compute side that allocates nothing.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <dirent.h>
#include <sched.h>

#include <algorithm>
#include <array>
#include <atomic>
#include <cstdlib>
#include <fstream>
#include <limits>
#include <map>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>
#include <thread>
#include <tuple>
#include <zmq.hpp>

#include "common/affinity.h"
#include "common/clock.h"
#include "learner/batch_pipeline.h"
#include "replay/shard_server.h"
#include "replay/stats_query.h"
#include "replay/writer.h"
#include "tests/replay/flush_within.h"
#include "tests/replay/numbered_transition.h"
#include "tests/support/allocation_counter.h"

namespace polyak::learner {
namespace {

using ::testing::HasSubstr;

constexpr int kObsDim = 3;
constexpr int kActionDim = 1;
constexpr int kReplyMs = 2000;

using Transition = replay::NumberedTransition;

replay::ShardOptions shard_options(int64_t min_size) {
  replay::ShardOptions o;
  o.endpoint = "tcp://127.0.0.1:*";
  o.capacity = 1000;
  o.obs_dim = kObsDim;
  o.action_dim = kActionDim;
  o.min_size = min_size;
  o.error_buffer = 1e6;  // the rate limiter never holds a sample back
  o.seed = 7;
  return o;
}

// One shard server on its own thread, stopped and joined when the test ends.
class BatchPipelineTest : public ::testing::Test {
 protected:
  void start_shard(const replay::ShardOptions& options) {
    shard_ = std::make_unique<replay::ShardServer>(context_, options);
    shard_thread_ = std::thread([this] { shard_->run(stop_); });
  }
  void TearDown() override {
    stop_ = true;
    if (shard_thread_.joinable()) shard_thread_.join();
  }

  // Inserts transitions 0 .. count - 1 (their keys are their ids) and waits until the shard
  // has acknowledged them all.
  void insert(int count) {
    replay::WriterOptions w;
    w.endpoints = {shard_->endpoint()};
    w.obs_dim = kObsDim;
    w.action_dim = kActionDim;
    w.send_batch = 10;
    replay::ReplayWriter writer(context_, w);
    for (int tries = 0; !writer.welcomed() && tries < 100; ++tries) writer.wait(20);
    for (int id = 0; id < count; ++id) {
      for (int tries = 0; writer.blocked() && tries < 100; ++tries) writer.wait(20);
      ASSERT_FALSE(writer.blocked()) << "writer still blocked before transition " << id;
      writer.add(Transition(id).view());
    }
    ASSERT_TRUE(replay::flush_within(writer, kReplyMs));
  }

  BatchPipelineOptions options(int batch_size) const {
    BatchPipelineOptions o;
    o.sampler.endpoints = {shard_->endpoint()};
    o.sampler.batch_size = batch_size;
    o.sampler.obs_dim = kObsDim;
    o.sampler.action_dim = kActionDim;
    o.sampler.prefetch = 2;
    o.sampler.seed = 11;
    return o;
  }

  zmq::context_t context_{1};  // outlives every pipeline and the shard
  std::atomic<bool> stop_{false};
  std::unique_ptr<replay::ShardServer> shard_;
  std::thread shard_thread_;
};

TEST_F(BatchPipelineTest, DeliversBatchesOfTheInsertedTransitionsAndTheirEnvSteps) {
  start_shard(shard_options(1));
  insert(40);
  BatchPipeline pipeline(context_, options(8));
  for (int round = 0; round < 20; ++round) {  // 20 batches: the pool of 4 slots goes round
    SCOPED_TRACE(round);
    BatchSlot* slot = pipeline.next(kReplyMs);
    ASSERT_NE(slot, nullptr);
    const replay::Batch& b = slot->batch;
    ASSERT_EQ(b.obs.rows(), kObsDim);
    ASSERT_EQ(b.obs.cols(), 8);
    ASSERT_EQ(b.next_obs.cols(), 8);
    ASSERT_EQ(b.actions.rows(), kActionDim);
    ASSERT_EQ(b.rewards.size(), 8);
    ASSERT_EQ(slot->priorities.size(), 8u);
    for (int c = 0; c < 8; ++c) {
      const int id = int(b.rewards[c]);
      ASSERT_TRUE(id >= 0 && id < 40) << "column " << c << ": reward " << b.rewards[c];
      const Transition want(id);
      for (int j = 0; j < kObsDim; ++j) {
        EXPECT_EQ(b.obs(j, c), want.obs[size_t(j)]) << "column " << c;
        EXPECT_EQ(b.next_obs(j, c), want.next_obs[size_t(j)]) << "column " << c;
      }
      EXPECT_EQ(b.actions(0, c), want.action) << "column " << c;
      EXPECT_EQ(b.discounts[c], want.discount) << "column " << c;
      EXPECT_EQ(b.keys[size_t(c)], uint64_t(id)) << "column " << c;  // key = insert index
      EXPECT_EQ(b.weights[c], 1.0f) << "column " << c;                // uniform: no correction
    }
    pipeline.done(slot, /*send_priorities=*/false);
  }
  EXPECT_EQ(pipeline.env_steps(), 40u);    // every reply carries the shard's counters
  EXPECT_EQ(pipeline.replay_size(), 40u);
}

TEST_F(BatchPipelineTest, EnvStepsAdvanceWhileReplayIsBelowMinSize) {
  start_shard(shard_options(/*min_size=*/100));
  BatchPipeline pipeline(context_, options(8));
  insert(40);
  uint64_t steps = 0;
  for (int i = 0; i < 40 && steps < 40; ++i) {  // the I/O thread asks for stats every 0.2 s
    EXPECT_EQ(pipeline.next(25), nullptr);     // no batch while below min size ...
    steps = pipeline.env_steps();
  }
  EXPECT_EQ(steps, 40u);                       // ... but the counters come
}

TEST_F(BatchPipelineTest, NextTimesOutWithNoBatchAndCountsTheWait) {
  start_shard(shard_options(/*min_size=*/100));
  BatchPipeline pipeline(context_, options(8));
  const double t0 = now_seconds();
  EXPECT_EQ(pipeline.next(100), nullptr);
  const double waited = now_seconds() - t0;
  EXPECT_GE(waited, 0.09);
  EXPECT_LT(waited, 1.0);
  EXPECT_GE(pipeline.waited_seconds(), 0.09);
  EXPECT_LE(pipeline.waited_seconds(), waited);
}

// One prioritized shard (alpha 1: weight = priority) holding ids 0-39, all of weight 1.
// The first batch's items get priorities 1e6 x (column + 1): once that update has landed,
// the other 32-odd items hold about 1e-6 of the mass.
TEST_F(BatchPipelineTest, PrioritiesHandedBackSteerTheShardsDrawsAndTheImportanceWeights) {
  replay::ShardOptions o = shard_options(1);
  o.selector = SelectorKind::kPrioritized;
  o.priority_exponent = 1.0;
  start_shard(o);
  insert(40);
  BatchPipelineOptions po = options(8);
  po.prioritized = true;
  po.importance_exponent = 0.4;
  po.total_env_steps = 40;  // all inserted: beta annealed to 1
  BatchPipeline pipeline(context_, po);

  BatchSlot* first = pipeline.next(kReplyMs);
  ASSERT_NE(first, nullptr);
  std::map<uint64_t, double> favoured;  // key -> its new priority (a key drawn twice: the last)
  for (int c = 0; c < 8; ++c) {
    first->priorities[size_t(c)] = 1e6 * (c + 1);
    favoured[first->batch.keys[size_t(c)]] = 1e6 * (c + 1);
  }
  pipeline.done(first, /*send_priorities=*/true);

  // The batches drawn before the update arrived are mixed; after it, every one is favoured.
  int favoured_in_a_row = 0;
  for (int round = 0; round < 200 && favoured_in_a_row < 10; ++round) {
    BatchSlot* slot = pipeline.next(kReplyMs);
    ASSERT_NE(slot, nullptr) << "batch " << round;
    const replay::Batch& b = slot->batch;
    bool all_favoured = true;
    double smallest = std::numeric_limits<double>::infinity();
    for (uint64_t key : b.keys) {
      all_favoured = all_favoured && favoured.contains(key);
      if (favoured.contains(key)) smallest = std::min(smallest, favoured[key]);
    }
    favoured_in_a_row = all_favoured ? favoured_in_a_row + 1 : 0;
    if (all_favoured) {
      // beta 1: w = (N P)^-1 / the buffer's largest = the least stored priority (1: the
      // 32-odd items never drawn) / the item's; not the batch's smallest / the item's.
      ASSERT_LT(favoured.size(), 40u);
      ASSERT_GT(smallest, 1.0);
      for (int c = 0; c < 8; ++c) {
        EXPECT_NEAR(b.weights[c], 1.0 / favoured[b.keys[size_t(c)]], 1e-12) << "batch " << round << " column " << c;
      }
    }
    pipeline.done(slot, /*send_priorities=*/false);
  }
  EXPECT_EQ(favoured_in_a_row, 10);
}

TEST_F(BatchPipelineTest, AShardRefusingASampleRequestSurfacesFromNext) {
  replay::ShardOptions o = shard_options(1);
  o.max_sample_batch = 4;
  start_shard(o);
  BatchPipeline pipeline(context_, options(8));  // asks for more than the shard allows
  for (int call = 0; call < 2; ++call) {         // and stays failed
    try {
      for (int i = 0; i < 100; ++i) ASSERT_EQ(pipeline.next(50), nullptr);
      FAIL() << "expected std::runtime_error";
    } catch (const std::runtime_error& e) {
      EXPECT_THAT(e.what(), HasSubstr("refused a sample request"));
      EXPECT_THAT(e.what(), HasSubstr("batchSize 8 not allowed"));
    }
  }
}

TEST_F(BatchPipelineTest, AShardRefusingPrioritiesSurfacesFromNext) {
  start_shard(shard_options(1));  // uniform: it takes no priorities
  insert(40);
  BatchPipeline pipeline(context_, options(8));
  BatchSlot* slot = pipeline.next(kReplyMs);
  ASSERT_NE(slot, nullptr);
  std::fill(slot->priorities.begin(), slot->priorities.end(), 1.0);
  pipeline.done(slot, /*send_priorities=*/true);
  try {
    for (int i = 0; i < 200; ++i) {
      if (BatchSlot* s = pipeline.next(50)) pipeline.done(s, false);
    }
    FAIL() << "expected std::runtime_error";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), HasSubstr("refused a priorities request"));
    EXPECT_THAT(e.what(), HasSubstr("selector is uniform"));
  }
}

TEST_F(BatchPipelineTest, RefusesWhatTheSamplerRefusesWhenMade) {
  start_shard(shard_options(1));
  BatchPipelineOptions o = options(8);
  o.sampler.endpoints.clear();
  EXPECT_THROW(BatchPipeline(context_, o), std::invalid_argument);
  o = options(8);
  o.sampler.prefetch = 0;
  EXPECT_THROW(BatchPipeline(context_, o), std::invalid_argument);
}

TEST_F(BatchPipelineTest, DestructionWhileReplayIsBelowMinSizeIsPrompt) {
  start_shard(shard_options(/*min_size=*/100));
  auto pipeline = std::make_unique<BatchPipeline>(context_, options(8));
  EXPECT_EQ(pipeline->next(20), nullptr);
  const double t0 = now_seconds();
  pipeline.reset();
  EXPECT_LT(now_seconds() - t0, 0.5);
}

TEST_F(BatchPipelineTest, DoneRefusesABadPriorityNamingItAndKeepsServing) {
  start_shard(shard_options(1));
  insert(40);
  BatchPipeline pipeline(context_, options(8));
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (const auto& [column, value, named] : {std::tuple{1, nan, "priority of batch column 1 is nan"},
                                             std::tuple{2, -2.0, "priority of batch column 2 is -2.0"}}) {
    BatchSlot* slot = pipeline.next(kReplyMs);
    ASSERT_NE(slot, nullptr);
    std::fill(slot->priorities.begin(), slot->priorities.end(), 1.0);
    slot->priorities[size_t(column)] = value;
    try {
      pipeline.done(slot, /*send_priorities=*/true);
      FAIL() << "expected std::invalid_argument";
    } catch (const std::invalid_argument& e) {
      EXPECT_THAT(e.what(), HasSubstr(named));
    }
  }
  // Both slots went back unsent: the pool (4 slots) still goes round ...
  for (int round = 0; round < 10; ++round) {
    BatchSlot* slot = pipeline.next(kReplyMs);
    ASSERT_NE(slot, nullptr) << "batch " << round;
    pipeline.done(slot, false);
  }
  // ... and the uniform shard, which would have refused any priorities, got none.
  EXPECT_THAT(replay::query_stats(shard_->endpoint(), kReplyMs), HasSubstr("priorityUpdates: 0\n"));
}

// The thread id of this process's thread named `name`, or -1.
pid_t thread_named(const std::string& name) {
  DIR* tasks = opendir("/proc/self/task");
  pid_t found = -1;
  while (dirent* e = tasks ? readdir(tasks) : nullptr) {
    std::string comm;
    std::getline(std::ifstream(std::string("/proc/self/task/") + e->d_name + "/comm"), comm);
    if (comm == name) found = pid_t(std::atoi(e->d_name));
  }
  if (tasks) closedir(tasks);
  return found;
}

TEST_F(BatchPipelineTest, PinsItsIoThreadToEveryCpuButTheComputeThreads) {
  if (cpu_count() < 2) GTEST_SKIP() << "one CPU: the I/O thread stays unpinned";
  start_shard(shard_options(/*min_size=*/100));
  BatchPipelineOptions o = options(8);
  o.compute_cpu = 0;
  BatchPipeline pipeline(context_, o);
  const pid_t io = thread_named("replay-io");
  ASSERT_GT(io, 0) << "no thread named replay-io";
  cpu_set_t set;
  CPU_ZERO(&set);
  ASSERT_EQ(sched_getaffinity(io, sizeof(set), &set), 0);
  EXPECT_FALSE(CPU_ISSET(0, &set));
  for (int c = 1; c < cpu_count(); ++c) EXPECT_TRUE(CPU_ISSET(c, &set)) << "CPU " << c;
}

TEST_F(BatchPipelineTest, NextAndDoneAllocateNothingOnTheComputeThread) {
  replay::ShardOptions o = shard_options(1);
  o.selector = SelectorKind::kPrioritized;  // so that the priorities handed back are taken
  start_shard(o);
  insert(40);
  BatchPipelineOptions po = options(8);
  po.prioritized = true;
  po.total_env_steps = 1000;
  BatchPipeline pipeline(context_, po);
  auto round = [&] {
    BatchSlot* slot = pipeline.next(kReplyMs);
    if (slot == nullptr) return false;
    for (size_t c = 0; c < slot->priorities.size(); ++c) slot->priorities[c] = 1.0 + double(c);
    pipeline.done(slot, /*send_priorities=*/true);
    return true;
  };
  for (int i = 0; i < 10; ++i) ASSERT_TRUE(round());  // warm-up
  int batches = 0;
  long allocations = 0;
  {
    ThreadAllocationCounter counter;  // this thread only: the I/O thread's sockets allocate
    for (int i = 0; i < 50; ++i) batches += round() ? 1 : 0;
    allocations = counter.count();
  }
  EXPECT_EQ(batches, 50);
  EXPECT_EQ(allocations, 0);
}

TEST(ThreadAllocationCounterTest, CountsThisThreadsAllocationsOnly) {
  std::atomic<bool> go{false}, allocated{false};
  std::thread other([&] {
    while (!go) std::this_thread::yield();
    auto p = std::make_unique<std::array<char, 256>>();  // another thread's: not counted
    (*p)[0] = 1;
    allocated = true;
  });
  long others = 0, own = 0;
  {
    ThreadAllocationCounter counter;
    go = true;
    while (!allocated) std::this_thread::yield();
    others = counter.count();
    auto p = std::make_unique<std::array<char, 256>>();  // this thread's: counted
    (*p)[0] = 1;
    own = counter.count();
  }
  other.join();
  EXPECT_EQ(others, 0);
  EXPECT_GT(own, 0);
}

}  // namespace
}  // namespace polyak::learner
