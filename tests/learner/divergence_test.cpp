// A learner that meets a non-finite loss, Q or parameter stops naming it, before anything of
// it is published, evaluated or checkpointed (learner/divergence.h).
#include "learner/divergence.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <unistd.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <limits>
#include <string>
#include <thread>

#include "learner/learner.h"
#include "replay/shard_server.h"
#include "replay/writer.h"
#include "tests/replay/flush_within.h"

namespace polyak::learner {
namespace {

namespace fs = std::filesystem;
using ::testing::HasSubstr;

constexpr double kNaN = std::numeric_limits<double>::quiet_NaN();

std::string diverged_message(const std::function<void()>& check) {
  try {
    check();
    return "";
  } catch (const Diverged& e) {
    return e.what();
  }
}

TEST(DivergenceTest, AFiniteUpdatePasses) {
  EXPECT_EQ(diverged_message([] { check_update({.critic_loss = 1.5, .actor_loss = -2.0, .q_mean = -3.0, .actor_updated = true}, 7); }), "");
}

TEST(DivergenceTest, ANonFiniteCriticLossNamesTheQuantityAndTheUpdate) {
  const std::string m = diverged_message([] { check_update({.critic_loss = kNaN, .q_mean = -2.0}, 42); });
  EXPECT_THAT(m, HasSubstr("learner diverged at update 42: critic loss is nan (not finite)"));
}

TEST(DivergenceTest, AnInfiniteQNamesQ) {
  const double inf = std::numeric_limits<double>::infinity();
  EXPECT_THAT(diverged_message([=] { check_update({.critic_loss = 1.0, .q_mean = inf}, 3); }), HasSubstr("mean Q is inf"));
}

TEST(DivergenceTest, TheActorLossCountsOnlyWhenTheActorWasUpdated) {
  EXPECT_EQ(diverged_message([] { check_update({.critic_loss = 1.0, .actor_loss = kNaN, .actor_updated = false}, 3); }), "");  // a stale value
  EXPECT_THAT(diverged_message([] { check_update({.critic_loss = 1.0, .actor_loss = kNaN, .actor_updated = true}, 4); }), HasSubstr("actor loss is nan"));
}

TEST(DivergenceTest, ANonFinitePolicyParameterNamesItsIndexAndWhatWasStopped) {
  nn::Mlp policy({3, 4, 1}, nn::Activation::kRelu, nn::Activation::kTanh, 1);
  EXPECT_EQ(diverged_message([&] { check_policy(policy, 9, "publishing it"); }), "");
  policy.params()[5] = float(kNaN);
  EXPECT_THAT(diverged_message([&] { check_policy(policy, 9, "publishing it"); }),
              HasSubstr("update 9: parameter of the policy network[5] is nan (not finite); stopped before publishing it"));
}

// A shard that checks no bounds (as if replay's check had been bypassed) holding
// transitions whose reward is 3e38, and a learner on it that checkpoints after every update.
TEST(DivergenceTest, ALearnerOnAPoisonedBatchStopsNamingTheCriticLossAndWritesNoCheckpoint) {
  const fs::path dir = fs::temp_directory_path() / ("polyak-divergence-" + std::to_string(getpid()));
  fs::remove_all(dir);
  fs::create_directories(dir);
  zmq::context_t context(1);
  replay::ShardOptions o;
  o.endpoint = "tcp://127.0.0.1:*";
  o.capacity = 64;
  o.obs_dim = 3;  // Pendulum-v1
  o.action_dim = 1;
  o.min_size = 8;
  o.error_buffer = 1e6;  // not about rate limiting
  o.max_insert_batch = 8;
  o.max_sample_batch = 4;
  replay::ShardServer shard(context, o);
  std::atomic<bool> stop_shard{false};
  std::thread serving([&] { shard.run(stop_shard); });

  replay::WriterOptions w;
  w.endpoints = {shard.endpoint()};
  w.obs_dim = 3;
  w.action_dim = 1;
  w.send_batch = 8;
  replay::ReplayWriter writer(context, w);
  const std::vector<float> obs{1.0f, 0.0f, 0.5f}, next{0.9f, 0.1f, 0.6f};
  const float action = 0.25f;
  for (int i = 0; i < 8; ++i) writer.add({obs, {&action, 1}, 3e38f, 0.98f, next, false, false});
  ASSERT_TRUE(replay::flush_within(writer, 5000));

  RunConfig config;
  config.topology.actors = 1;
  config.learner.hidden = {8};
  config.learner.batch_size = 4;
  config.learner.checkpoint_every = 1;  // every update would be checkpointed
  config.learner.publish_every = 1;
  config.eval.episodes = 1;
  LearnerEndpoints endpoints{{shard.endpoint()}, "ipc://" + (dir / "weights").string(),
                             "ipc://" + (dir / "episodes").string()};
  std::string problem;
  {
    Learner learner(config, endpoints, (dir / "run").string(), unix_seconds(), -1);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(20);
    try {
      while (std::chrono::steady_clock::now() < deadline) learner.step();
    } catch (const Diverged& e) {
      problem = e.what();
    }
  }
  stop_shard = true;
  serving.join();
  EXPECT_THAT(problem, HasSubstr("learner diverged at update 1: critic loss is"));
  EXPECT_TRUE(!fs::exists(dir / "run" / "checkpoints") || fs::is_empty(dir / "run" / "checkpoints"));
  EXPECT_FALSE(fs::exists(dir / "run" / "checkpoint"));
  fs::remove_all(dir);
}

}  // namespace
}  // namespace polyak::learner
