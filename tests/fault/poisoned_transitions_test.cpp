// A participant of a Pendulum-v1 run that inserts poison: while the run trains, a client
// configured like the run's own actors (the run's config.toml, its security settings, the
// repository's ReplayWriter) sends shard 0 batches whose rewards are 3e38 or whose
// observations are NaN, as one of the run's actor ids. Every one is refused with a
// reason naming the value and counted; the run still finishes, its real actors take all their
// env steps, its final evaluation is >= -200 and metrics.csv holds no NaN or Inf.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <atomic>
#include <chrono>
#include <fstream>
#include <limits>
#include <regex>
#include <string>
#include <thread>

#include "common/config.h"
#include "common/security.h"
#include "common/subprocess.h"
#include "common/bus.h"
#include "polyak/proto/replay.capnp.h"
#include "tests/support/files.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using namespace std::chrono_literals;
using ::testing::HasSubstr;

constexpr int kPoisonedBatches = 40;  // half with reward 3e38, half with a NaN observation
constexpr int kBatch = 16;

// The endpoint shard 0 serves, from its log ("serving <endpoint> (...)"), or "" by `until`.
std::string shard0_endpoint(const fs::path& run_dir, std::chrono::steady_clock::time_point until) {
  const std::regex serving(R"(serving (\S+) \()");
  while (std::chrono::steady_clock::now() < until) {
    std::smatch m;
    const std::string log = test::slurp(run_dir / "logs" / "replay-0.log");
    if (std::regex_search(log, m, serving)) return m[1];
    std::this_thread::sleep_for(20ms);
  }
  return "";
}

// One poisoned insert for actor 1 (an id the run has: a buggy participant, not a stranger
// the shard would refuse for its id), sent as a raw frame by a client with the run's own
// security settings; returns why the shard refused it ("" if it was acknowledged, or nothing
// came back within 5 s). Values are checked before the stream, so actor 1's real stream is
// never touched.
std::string insert_poison(zmq::context_t& context, const std::string& endpoint, const bus::Security& security,
                          bool nan_observation) {
  capnp::MallocMessageBuilder message;
  auto b = message.initRoot<proto::ReplayRequest>().initInsert();
  b.setActorId(1);
  b.setSequence(0);
  b.setCount(kBatch);
  b.setObsDim(3);
  b.setActionDim(1);
  b.setWriterIncarnation(0x9e3779b97f4a7c15u);
  const float nan = std::numeric_limits<float>::quiet_NaN();
  auto obs = b.initObservations(3 * kBatch), next = b.initNextObservations(3 * kBatch);
  auto actions = b.initActions(kBatch), rewards = b.initRewards(kBatch), discounts = b.initDiscounts(kBatch);
  b.initTerminated(kBatch);
  b.initTruncated(kBatch);
  for (uint32_t i = 0; i < uint32_t(kBatch); ++i) {
    for (uint32_t d = 0; d < 3; ++d) {
      obs.set(3 * i + d, nan_observation && d == 0 ? nan : 0.5f);
      next.set(3 * i + d, 0.5f);
    }
    actions.set(i, 0.5f);
    rewards.set(i, nan_observation ? -1.0f : 3e38f);
    discounts.set(i, 0.98f);
  }
  zmq::socket_t socket(context, zmq::socket_type::dealer);
  bus::configure_socket(socket);
  bus::connect(socket, endpoint, &security);
  (void)socket.send(bus::to_frame(message), zmq::send_flags::none);
  zmq::pollitem_t item{socket.handle(), 0, ZMQ_POLLIN, 0};
  if (bus::poll(&item, 1, 5000) == 0) return "";
  zmq::message_t reply;
  (void)socket.recv(reply);
  bus::InboundMessage in(std::move(reply));
  const auto r = in.root<proto::ReplayReply>();
  return r.isError() ? std::string(r.getError().getReason().cStr()) : "";
}

const char* kConfig = R"(
[run]
name = "poison"
env = "Pendulum-v1"
algo = "td3"
seed = 16
total_env_steps = 8000

[topology]
actors = 2
shards = 2

[actor]
random_steps = 1000

[replay]
capacity = 100000
min_size = 1000
samples_per_insert = 100
selector = "prioritized"
n_step = 3

[learner]
hidden = [64, 64]
batch_size = 100

[eval]
every_env_steps = 4000
episodes = 10
)";

TEST(PoisonedTransitionsTest, ARunRefusesPoisonedInsertsAndFinishesWithItsActorsWholeBudget) {
  TempDir dir;
  const fs::path config = dir.path() / "poison.toml";
  std::string text = kConfig;
  text.insert(text.find("total_env_steps"), "runs_dir = \"" + (dir.path() / "runs").string() + "\"\n");
  std::ofstream(config) << text;
  const fs::path run_dir = dir.path() / "runs" / "poison";
  Subprocess::Options o;
  o.argv = {std::string(POLYAK_BIN_DIR) + "/polyak", "train", config.string(), "--quiet"};
  o.log_path = (dir.path() / "train.out").string();
  Subprocess launcher(std::move(o));
  const auto deadline = std::chrono::steady_clock::now() + 60s;

  const std::string endpoint = shard0_endpoint(run_dir, deadline);
  ASSERT_FALSE(endpoint.empty()) << test::slurp(dir.path() / "train.out");
  // Training, not just starting: shard 0 reports inserts.
  while (test::read_csv(run_dir / "replay-0.csv").size() < 2 && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(20ms);
  }
  const RunConfig run = load_config((run_dir / "config.toml").string());
  zmq::context_t context(1);
  const auto security = bus::Security::from_config(context, run, bus::Role::kClient);
  for (int b = 0; b < kPoisonedBatches; ++b) {
    const bool nan_observation = b % 2 == 1;
    SCOPED_TRACE(nan_observation ? "a NaN observation" : "a reward of 3e38");
    EXPECT_THAT(insert_poison(context, endpoint, *security, nan_observation),
                HasSubstr(nan_observation ? "observations[0] is not finite"
                                          : "rewards[0] = 3e+38 is beyond the bound |reward| <="));
  }

  const bool ended = launcher.wait_for(std::chrono::duration_cast<std::chrono::milliseconds>(
      std::max(deadline - std::chrono::steady_clock::now(), std::chrono::steady_clock::duration(1s))));
  if (!ended) launcher.stop(2s);
  const std::string out = test::slurp(dir.path() / "train.out");
  ASSERT_TRUE(ended) << "the run did not finish within 60 s:\n" << out;
  ASSERT_EQ(describe_exit(*launcher.wait_status()), "exit code 0") << out;

  // Counted: every reward of 3e38 as a value beyond the bounds (the NaN ones fail the
  // finiteness check before), in the shard's last words.
  const std::string shard_log = test::slurp(run_dir / "logs" / "replay-0.log");
  EXPECT_THAT(shard_log, HasSubstr("(" + std::to_string(kPoisonedBatches / 2) + " for values beyond the bounds)"));
  // The real actors took their whole shares; nothing of the poison counted as their steps.
  for (int a = 0; a < 2; ++a) {
    EXPECT_THAT(test::slurp(run_dir / "logs" / ("actor-" + std::to_string(a) + ".log")),
                HasSubstr("actor " + std::to_string(a) + ": done: 4000 env steps"));
  }
  const auto eval = test::read_csv(run_dir / "eval.csv");
  ASSERT_GE(eval.size(), 2u);
  EXPECT_EQ(eval.back()[0], "8000");
  const std::string metrics = test::slurp(run_dir / "metrics.csv");
  EXPECT_EQ(metrics.find("nan"), std::string::npos) << metrics;
  EXPECT_EQ(metrics.find("inf"), std::string::npos) << metrics;
  std::smatch m;
  ASSERT_TRUE(std::regex_search(out, m, std::regex(R"(final eval return: (-?[0-9.]+) ± [0-9.]+ \(10 episodes\))"))) << out;
  EXPECT_GE(std::stod(m[1]), -200.0) << out;
}

}  // namespace
}  // namespace polyak
