// The real entry point end to end: `polyak train` with 2 actors, 2 replay shards and a
// learner as separate processes on loopback TCP, with a short budget.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <regex>
#include <sstream>
#include <string>
#include <thread>
#include <cmath>
#include <algorithm>
#include <vector>

#include "common/bus.h"
#include "common/security.h"
#include "polyak/proto/replay.capnp.h"
#include "tests/support/command.h"
#include "tests/support/files.h"
#include "tests/support/tfevents.h"

namespace {
namespace fs = std::filesystem;

using Output = polyak::test::CommandOutput;
using polyak::test::run_command;
const auto run = run_command;

using polyak::test::read_csv;
using polyak::test::slurp;

class TrainIntegrationTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-it-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }

  // A short Pendulum run on loopback TCP: 2 actors, 2 shards, 8000 steps, 64-64 networks.
  fs::path write_config(const std::string& name) const {
    std::string text = R"(
[run]
name = "{name}"
env = "Pendulum-v1"
algo = "td3"
seed = 3
total_env_steps = 8000
runs_dir = "{runs}"

[topology]
actors = 2
shards = 2

[network]
transport = "tcp"
host = "127.0.0.1"

[actor]
random_steps = 1000
send_batch = 8

[replay]
capacity = 20000
min_size = 1000
samples_per_insert = 100

[learner]
gamma = 0.98
batch_size = 100
hidden = [64, 64]
publish_every = 5

[eval]
every_env_steps = 2000
episodes = 10
)";
    text = std::regex_replace(text, std::regex("\\{name\\}"), name);
    text = std::regex_replace(text, std::regex("\\{runs\\}"), (dir_ / "runs").string());
    const fs::path path = dir_ / (name + ".toml");
    std::ofstream(path) << text;
    return path;
  }
  // The final evaluation's mean return, from `polyak train`'s last line.
  static double final_return(const std::string& output) {
    std::smatch m;
    const std::regex final_line(R"(final eval return: (-?[0-9.]+) ± ([0-9.]+) \((\d+) episodes\) after (\d+) env steps, (\d+) updates, ([0-9.]+) s\n?$)");
    if (!std::regex_search(output, m, final_line)) return std::nan("");
    return std::stod(m[1]);
  }
  // The mean return of 10 random-policy episodes (`polyak rollout --random`).
  double random_policy_mean() const {
    const auto random = run(std::string(POLYAK_BIN_DIR) + "/polyak rollout --env Pendulum-v1 --random --seed 5 --episodes 10 --out " +
                            (dir_ / "random.csv").string());
    double sum = 0;
    int n = 0;
    const std::regex episode_line(R"(episode \d+: return (-?[0-9.e+-]+))");
    for (auto it = std::sregex_iterator(random.text.begin(), random.text.end(), episode_line); it != std::sregex_iterator(); ++it) {
      sum += std::stod((*it)[1]);
      ++n;
    }
    return random.status == 0 && n == 10 ? sum / n : std::nan("");
  }
  fs::path dir_;
};

TEST_F(TrainIntegrationTest, TwoActorsTwoShardsOnLoopbackLearnPendulum) {
  const fs::path config = write_config("it");
  const std::string bin = POLYAK_BIN_DIR;
  const auto train = run(bin + "/polyak train " + config.string());
  ASSERT_EQ(train.status, 0) << train.text;
  const fs::path run_dir = dir_ / "runs" / "it";

  // The last line is the final evaluation.
  std::smatch m;
  const std::regex final_line(R"(final eval return: (-?[0-9.]+) ± ([0-9.]+) \((\d+) episodes\) after (\d+) env steps, (\d+) updates, ([0-9.]+) s\n?$)");
  ASSERT_TRUE(std::regex_search(train.text, m, final_line)) << train.text;
  const double final_return = std::stod(m[1]);
  EXPECT_EQ(m[3], "10");
  EXPECT_GE(std::stoll(m[4]), 8000);
  EXPECT_GT(std::stoll(m[5]), 0);

  // Transitions reached both shards.
  for (int s = 0; s < 2; ++s) {
    const std::string log = slurp(run_dir / "logs" / ("replay-" + std::to_string(s) + ".log"));
    std::smatch sm;
    ASSERT_TRUE(std::regex_search(log, sm, std::regex(R"((\d+) transitions stored, (\d+) inserted)"))) << log;
    EXPECT_GT(std::stoll(sm[2]), 2000) << "shard " << s;
  }

  // Weight versions advance in both actors: episodes report ever newer policies.
  const auto episodes = read_csv(run_dir / "episodes.csv");
  ASSERT_EQ(episodes.at(0).at(0), "actor");
  std::map<std::string, long> max_version, min_version;
  for (size_t i = 1; i < episodes.size(); ++i) {
    const long v = std::stol(episodes[i].at(4));
    auto& hi = max_version.try_emplace(episodes[i][0], v).first->second;
    auto& lo = min_version.try_emplace(episodes[i][0], v).first->second;
    hi = std::max(hi, v);
    lo = std::min(lo, v);
  }
  ASSERT_EQ(max_version.size(), 2u);
  for (const auto& [actor, v] : max_version) EXPECT_GT(v, min_version[actor] + 10) << "actor " << actor;

  // eval.csv has the documented leading columns and a row per evaluation.
  const auto eval = read_csv(run_dir / "eval.csv");
  const std::vector<std::string> header = {"env_steps", "updates", "wall_s", "policy_version", "return_mean", "return_std", "episodes"};
  ASSERT_GE(eval.at(0).size(), header.size());
  EXPECT_TRUE(std::equal(header.begin(), header.end(), eval[0].begin()));
  EXPECT_GE(eval.size(), 4u);  // header, evaluations at 2000, 4000, 6000 and the final one
  EXPECT_TRUE(fs::exists(run_dir / "checkpoint" / "MANIFEST"));
  EXPECT_TRUE(fs::exists(run_dir / "config.toml"));
  EXPECT_TRUE(fs::exists(run_dir / "metrics.csv"));

  // tb/ holds one events file with every curve; its evaluations are eval.csv's.
  const auto tb_files = polyak::test::tf_event_files(run_dir / "tb");
  ASSERT_EQ(tb_files.size(), 1u);
  std::map<std::string, std::vector<polyak::test::TfEvent>> curves;
  for (const auto& e : polyak::test::read_tf_events(tb_files[0])) {
    if (e.has_summary) curves[e.tag].push_back(e);
  }
  for (const char* tag : {"eval/return_mean", "eval/return_std", "episode/return", "episode/length", "episode/policy_lag",
                          "train/critic_loss", "train/actor_loss", "train/q_mean", "train/updates", "perf/updates_per_s",
                          "perf/env_steps_per_s", "perf/sample_wait_frac", "replay/size", "replay/insert_rate",
                          "replay/sample_rate", "policy/version", "actor/0/blocked_s", "actor/1/blocked_s"}) {
    EXPECT_FALSE(curves[tag].empty()) << tag;
  }
  EXPECT_TRUE(curves["train/temperature"].empty());  // TD3 has none
  // An actor's blocked time only grows.
  for (const char* tag : {"actor/0/blocked_s", "actor/1/blocked_s"}) {
    const auto& c = curves[tag];
    for (size_t i = 1; i < c.size(); ++i) EXPECT_GE(c[i].simple_value, c[i - 1].simple_value) << tag << " point " << i;
  }
  const auto& eval_curve = curves["eval/return_mean"];
  ASSERT_EQ(eval_curve.size(), eval.size() - 1);
  for (size_t i = 0; i < eval_curve.size(); ++i) {
    EXPECT_EQ(eval_curve[i].step, std::stoll(eval[i + 1][0])) << "evaluation " << i;              // env_steps
    EXPECT_FLOAT_EQ(eval_curve[i].simple_value, std::stof(eval[i + 1][4])) << "evaluation " << i;  // return_mean
  }
  EXPECT_EQ(curves["episode/return"].size(), episodes.size() - 1);  // one point per episodes.csv row

  // The trained policy beats the random policy on the same task.
  const double random_mean = random_policy_mean();
  ASSERT_FALSE(std::isnan(random_mean));
  EXPECT_GT(final_return, random_mean + 300) << "random policy: " << random_mean;

  // The checkpoint drives a rollout.
  const auto replayed = run(bin + "/polyak rollout --env Pendulum-v1 --policy " + (run_dir / "checkpoint").string() +
                            " --seed 5 --episodes 2 --out " + (dir_ / "policy.csv").string());
  EXPECT_EQ(replayed.status, 0) << replayed.text;

  // RUN/best holds the policy of the best row of eval.csv, and `polyak eval --checkpoint
  // best --seed RUN_SEED` plays it on the same episode starts: the same return, up to the
  // order of sums.
  double best_row = -1e300;
  for (size_t i = 1; i < eval.size(); ++i) best_row = std::max(best_row, std::stod(eval[i][4]));
  std::istringstream best_line(slurp(run_dir / "best" / "EVAL"));
  double best_recorded = 0;
  ASSERT_TRUE(best_line >> best_recorded) << slurp(run_dir / "best" / "EVAL");
  EXPECT_NEAR(best_recorded, best_row, 1e-3 * std::abs(best_row));
  const auto best = run(bin + "/polyak eval " + run_dir.string() + " --checkpoint best --seed 3");
  ASSERT_EQ(best.status, 0) << best.text;
  std::smatch b;
  ASSERT_TRUE(std::regex_search(best.text, b, std::regex(R"((-?[0-9]+\.[0-9]+) ± )"))) << best.text;
  EXPECT_NEAR(std::stod(b[1]), best_row, 0.5) << best.text;
  EXPECT_NE(best.text.find("best"), std::string::npos) << best.text;  // it says which checkpoint
  const auto wrong = run(bin + "/polyak eval " + run_dir.string() + " --checkpoint newest");
  EXPECT_EQ(wrong.status, 2) << wrong.text;
  EXPECT_NE(wrong.text.find("latest"), std::string::npos) << wrong.text;
}

// With CURVE on, the run's own processes (keys from `polyak keygen`) train as usual, while a
// client with an unknown key or without CURVE gets nothing from a shard or the learner.
TEST_F(TrainIntegrationTest, WithCurveTheRunTrainsAndStrangersAreRefused) {
  const std::string bin = POLYAK_BIN_DIR;
  const fs::path keys = dir_ / "keys";
  fs::create_directories(keys / "allowed");
  fs::permissions(keys / "allowed", fs::perms::owner_all | fs::perms::group_read | fs::perms::group_exec);
  for (const char* name : {"server", "client"}) {
    const auto out = run(bin + "/polyak keygen " + (keys / name).string());
    ASSERT_EQ(out.status, 0) << out.text;
  }
  fs::copy_file(keys / "client.pub", keys / "allowed" / "client.pub");

  // Fixed ports, so the strangers below know where to knock: four free ones in a row, below
  // the ephemeral range (32768 on): there, the run's own outgoing connections could take
  // one of them before its server binds it.
  int base_port = 0;
  {
    zmq::context_t context(1);
    std::mt19937 pick(std::random_device{}());
    for (int attempt = 0; attempt < 50 && base_port == 0; ++attempt) {
      const int first = 20000 + int(pick() % 12000);
      try {
        std::vector<zmq::socket_t> probes;
        for (int i = 0; i < 4; ++i) {
          probes.emplace_back(context, zmq::socket_type::pair).set(zmq::sockopt::linger, 0);
          probes.back().bind("tcp://127.0.0.1:" + std::to_string(first + i));
        }
        base_port = first;
      } catch (const zmq::error_t&) {
      }
    }
    ASSERT_GT(base_port, 0) << "no four free ports in a row";
  }
  const std::string command = bin + "/polyak train " + write_config("curve").string() +
                              " --set network.base_port=" + std::to_string(base_port) + " --set run.total_env_steps=16000" +
                              " --set security.curve=true --set security.server_key=" + (keys / "server.key").string() +
                              " --set security.client_key=" + (keys / "client.key").string() +
                              " --set security.allowed_clients=" + (keys / "allowed").string();
  Output train;
  std::thread runner([&] { train = run(command); });

  const fs::path run_dir = dir_ / "runs" / "curve";
  for (int i = 0; i < 200 && slurp(run_dir / "logs" / "replay-0.log").find("serving") == std::string::npos; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  zmq::context_t context(1);
  const auto stranger = std::make_unique<polyak::bus::Security>(
      context, std::nullopt, std::vector<std::string>{}, polyak::bus::generate_keypair(),
      polyak::bus::read_public_key((keys / "server.pub").string()));
  const auto plain = std::make_unique<polyak::bus::Security>();
  const std::string weights = "tcp://127.0.0.1:" + std::to_string(base_port);
  const std::string shard = "tcp://127.0.0.1:" + std::to_string(base_port + 2);
  // Both strangers at once, each asking a shard for stats and subscribing to the weights.
  std::vector<zmq::socket_t> sockets;
  std::vector<zmq::pollitem_t> items;
  for (const auto* security : {stranger.get(), plain.get()}) {
    auto& dealer = sockets.emplace_back(context, zmq::socket_type::dealer);
    polyak::bus::configure_socket(dealer);
    polyak::bus::connect(dealer, shard, security);
    capnp::MallocMessageBuilder request;
    request.initRoot<polyak::proto::ReplayRequest>().setStats();
    (void)dealer.send(polyak::bus::to_frame(request), zmq::send_flags::dontwait);
    auto& sub = sockets.emplace_back(context, zmq::socket_type::sub);
    polyak::bus::configure_socket(sub);
    sub.set(zmq::sockopt::subscribe, "");
    polyak::bus::connect(sub, weights, security);
  }
  for (auto& socket : sockets) items.push_back({socket.handle(), 0, ZMQ_POLLIN, 0});
  EXPECT_EQ(polyak::bus::poll(items.data(), items.size(), 1500), 0) << "a stranger got an answer or weights";
  const bool still_running = !fs::exists(run_dir / "logs" / "replay-0.log") ||
                             slurp(run_dir / "logs" / "replay-0.log").find("stopping") == std::string::npos;
  EXPECT_TRUE(still_running) << "the run ended before the strangers knocked: the check proves nothing";
  sockets.clear();
  runner.join();
  ASSERT_EQ(train.status, 0) << train.text;

  const double random_mean = random_policy_mean();
  ASSERT_FALSE(std::isnan(random_mean));
  EXPECT_GT(final_return(train.text), random_mean + 300) << train.text;
  // Counted: the shard's last line, and its metrics file has the column.
  std::smatch refused;
  const std::string shard_log = slurp(run_dir / "logs" / "replay-0.log");
  ASSERT_TRUE(std::regex_search(shard_log, refused, std::regex(R"((\d+) clients refused)"))) << shard_log;
  EXPECT_GE(std::stoi(refused[1]), 2) << shard_log;  // the unknown key and the plain client
  EXPECT_THAT(slurp(run_dir / "replay-0.csv"), ::testing::HasSubstr("refused_clients"));
  EXPECT_THAT(slurp(run_dir / "logs" / "learner.log"), ::testing::HasSubstr("is not on the allow-list"));
  // The plain client fails the handshake (the learner sees either the mechanism mismatch or
  // the client hanging up first, as the race goes).
  EXPECT_THAT(slurp(run_dir / "logs" / "learner.log"), ::testing::HasSubstr("refused a client on"));
}

// Four environments per actor, acted for by one batched forward pass: the run learns as
// well, and the budget is spent exactly: 8000 steps = 2 actors x 4 environments x 1000,
// five whole Pendulum episodes (200 steps) each.
TEST_F(TrainIntegrationTest, FourEnvironmentsPerActorLearnAndSpendTheBudgetExactly) {
  const std::string bin = POLYAK_BIN_DIR;
  const auto train = run(bin + "/polyak train " + write_config("envs").string() +
                         " --set actor.envs=4 --set actor.ack_ledger=true");
  ASSERT_EQ(train.status, 0) << train.text;
  const fs::path run_dir = dir_ / "runs" / "envs";
  const double random_mean = random_policy_mean();
  ASSERT_FALSE(std::isnan(random_mean));
  EXPECT_GT(final_return(train.text), random_mean + 300) << train.text;
  const auto episodes = read_csv(run_dir / "episodes.csv");
  ASSERT_EQ(episodes.size(), 1u + 40u);
  for (size_t r = 1; r < episodes.size(); ++r) EXPECT_EQ(episodes[r].at(3), "200") << "row " << r;
  uint64_t acknowledged = 0;
  for (int a = 0; a < 2; ++a) {
    const auto acks = read_csv(run_dir / ("acks-" + std::to_string(a) + ".csv"));
    for (size_t r = 1; r < acks.size(); ++r) acknowledged += std::stoull(acks[r].at(3));
  }
  EXPECT_EQ(acknowledged, 8000u);
  EXPECT_THAT(slurp(run_dir / "logs" / "actor-0.log"), ::testing::HasSubstr("on 4 x Pendulum-v1"));
}

// SAC end to end: the actors sample the tanh-Gaussian policy the learner publishes, the
// evaluation and the exported ONNX model take its mean.
TEST_F(TrainIntegrationTest, SacLearnsPendulumAndExportsItsMeanAction) {
  const std::string bin = POLYAK_BIN_DIR;
  const auto train = run(bin + "/polyak train " + write_config("sac").string() +
                         " --set run.algo=sac --set learner.policy_delay=1 --set learner.sac_temperature_lr=1e-3");
  ASSERT_EQ(train.status, 0) << train.text;
  const double random_mean = random_policy_mean();
  ASSERT_FALSE(std::isnan(random_mean));
  EXPECT_GT(final_return(train.text), random_mean + 300) << train.text;
  const fs::path run_dir = dir_ / "runs" / "sac";
  // The temperature falls from 1 while the policy's entropy comes down towards -|A| = -1.
  const auto tb_files = polyak::test::tf_event_files(run_dir / "tb");
  ASSERT_EQ(tb_files.size(), 1u);
  std::map<std::string, std::vector<polyak::test::TfEvent>> curves;
  for (const auto& e : polyak::test::read_tf_events(tb_files[0])) {
    if (e.has_summary) curves[e.tag].push_back(e);
  }
  ASSERT_FALSE(curves["train/temperature"].empty());
  ASSERT_FALSE(curves["train/entropy"].empty());
  EXPECT_LT(curves["train/temperature"].back().simple_value, 0.5f);
  const auto exported = run(bin + "/polyak export " + run_dir.string() + " --out " + (dir_ / "sac.onnx").string());
  ASSERT_EQ(exported.status, 0) << exported.text;
  EXPECT_THAT(exported.text, ::testing::HasSubstr("-> action (batch x 1)"));  // the mean, not mean and log-std
  const auto evaluated = run(bin + "/polyak eval " + run_dir.string() + " --episodes 2");
  ASSERT_EQ(evaluated.status, 0) << evaluated.text;
  EXPECT_THAT(evaluated.text, ::testing::HasSubstr("over 2 episodes"));
}

// [wrappers] are keys of a run: Pendulum with each action stepped twice and the last three
// observations stacked. An episode is 100 wrapped steps; the checkpoint records the wrapped
// id, so eval, export and rollout step the environment the policy was trained on.
TEST_F(TrainIntegrationTest, WrappersAreKeysOfARunAndItsCheckpointsRecordThem) {
  const std::string bin = POLYAK_BIN_DIR;
  const auto train = run(bin + "/polyak train " + write_config("wrapped").string() +
                         " --set wrappers.action_repeat=2 --set wrappers.frame_stack=3");
  ASSERT_EQ(train.status, 0) << train.text;
  const fs::path run_dir = dir_ / "runs" / "wrapped";
  const double random_mean = random_policy_mean();  // 200 unwrapped steps: the same episode
  ASSERT_FALSE(std::isnan(random_mean));
  EXPECT_GT(final_return(train.text), random_mean + 300) << train.text;
  const auto episodes = read_csv(run_dir / "episodes.csv");
  ASSERT_EQ(episodes.size(), 1u + 80u);
  for (size_t r = 1; r < episodes.size(); ++r) EXPECT_EQ(episodes[r].at(3), "100") << "row " << r;
  EXPECT_THAT(slurp(run_dir / "logs" / "actor-0.log"), ::testing::HasSubstr("on 1 x Pendulum-v1+repeat2+stack3"));
  const auto evaluated = run(bin + "/polyak eval " + run_dir.string() + " --episodes 2");
  ASSERT_EQ(evaluated.status, 0) << evaluated.text;
  EXPECT_THAT(evaluated.text, ::testing::HasSubstr("(Pendulum-v1+repeat2+stack3)"));
  const auto exported = run(bin + "/polyak export " + run_dir.string() + " --out " + (dir_ / "wrapped.onnx").string());
  ASSERT_EQ(exported.status, 0) << exported.text;
  EXPECT_THAT(exported.text, ::testing::HasSubstr("observation (batch x 9)"));
  const std::string policy = " --policy " + (run_dir / "checkpoint").string() + " --episodes 1 --out " + (dir_ / "r.csv").string();
  const auto wrapped = run(bin + "/polyak rollout --env Pendulum-v1+repeat2+stack3" + policy);
  EXPECT_EQ(wrapped.status, 0) << wrapped.text;
  const auto by_flags = run(bin + "/polyak rollout --env Pendulum-v1 --action-repeat 2 --frame-stack 3" + policy);
  EXPECT_EQ(by_flags.status, 0) << by_flags.text;
  EXPECT_EQ(by_flags.text, wrapped.text);
  const auto plain = run(bin + "/polyak rollout --env Pendulum-v1" + policy);
  EXPECT_NE(plain.status, 0) << plain.text;
  EXPECT_THAT(plain.text, ::testing::HasSubstr("is for another environment (observation 9"));
  // A resume keeps the wrappers.
  const auto resumed = run(bin + "/polyak train --resume " + run_dir.string() + " --set wrappers.frame_stack=4");
  EXPECT_EQ(resumed.status, 2) << resumed.text;
  EXPECT_THAT(resumed.text, ::testing::HasSubstr("wrappers is action_repeat 2, grayscale false, resize none, frame_stack 3 there"));
}

// A short CarRacing pixel run (grey 24 x 24, a stack of 2, action repeat 4, 300 env steps,
// evaluations of one episode at 150 and 300, checkpoints every 50 updates, random shift 2, a
// joint critic chain of dense(16)) of `algo`, with `layers` (its networks' keys) in [learner].
std::string pixel_run_config(const fs::path& runs, const std::string& name, const std::string& algo,
                             const std::string& layers) {
  return "[run]\nenv = \"CarRacing-v3\"\nalgo = \"" + algo + "\"\nname = \"" + name + "\"\nruns_dir = \"" +
         runs.string() +
         "\"\ntotal_env_steps = 300\n[wrappers]\ngrayscale = true\nresize = [24, 24]\nframe_stack = 2\n"
         "action_repeat = 4\n[topology]\nactors = 1\n[actor]\nrandom_steps = 100\n[replay]\n"
         "capacity = 1000\nmin_size = 100\nsamples_per_insert = 16\n[learner]\nbatch_size = 16\n"
         "random_shift = 2\ncheckpoint_every = 50\ncritic_layers = [\"dense(16)\", \"relu\", \"dense(out)\"]\n" +
         layers + "[eval]\nevery_env_steps = 150\nepisodes = 1\n";
}

// A pixel run end to end: CarRacing as a stack of small grey frames, convolutional actor
// and critic with batch normalisation and DrQ's random shift. It trains through real
// processes, evaluates, checkpoints the policy's layers and their running statistics, and
// `polyak eval` rebuilds that policy from the checkpoint alone.
TEST_F(TrainIntegrationTest, APixelRunTrainsEvaluatesAndItsCheckpointRebuildsItsConvolutionalPolicy) {
  const fs::path config = dir_ / "pixels.toml";
  std::ofstream(config) << pixel_run_config(dir_ / "runs", "pixels", "td3",
                                            "actor_layers = [\"pixels\", \"conv2d(4, kernel 3, stride 2)\", \"batch_norm\", "
                                            "\"relu\", \"flatten\", \"dense(16)\", \"relu\", \"dense(out)\", \"tanh\"]\n"
                                            "critic_observation_layers = [\"pixels\", \"conv2d(4, kernel 3, stride 2)\", "
                                            "\"relu\", \"flatten\"]\n");
  const std::string bin = POLYAK_BIN_DIR;
  const auto train = run(bin + "/polyak train " + config.string() + " --quiet");
  ASSERT_EQ(train.status, 0) << train.text;
  const fs::path run_dir = dir_ / "runs" / "pixels";
  EXPECT_GE(read_csv(run_dir / "eval.csv").size(), 3u);  // the header, 150, 300
  const auto evaluated = run(bin + "/polyak eval " + run_dir.string() + " --episodes 1");
  ASSERT_EQ(evaluated.status, 0) << evaluated.text;
  EXPECT_THAT(evaluated.text, ::testing::HasSubstr("(CarRacing-v3+repeat4+gray+resize24x24+stack2)"));
  // Its ONNX model (Conv and BatchNormalization; checked against the C++ policy in NumPy by
  // tests/learner/check_onnx.py).
  const auto exported = run(bin + "/polyak export " + run_dir.string() + " --out " + (dir_ / "pixels.onnx").string());
  EXPECT_EQ(exported.status, 0) << exported.text;
  EXPECT_GT(fs::file_size(dir_ / "pixels.onnx"), 1000u);
}

// The same through a shared encoder (learner/shared_encoder.h) in front of SAC: the actors
// run the encoder and the actor as one chain, which `polyak eval` rebuilds from the
// checkpoint and `polyak export` writes as one ONNX graph.
TEST_F(TrainIntegrationTest, APixelRunWithASharedEncoderTrainsEvaluatesAndExports) {
  const fs::path config = dir_ / "encoder.toml";
  std::ofstream(config) << pixel_run_config(dir_ / "runs", "encoder", "sac",
                                            "encoder_layers = [\"pixels\", \"conv2d(4, kernel 3, stride 2)\", "
                                            "\"batch_norm\", \"relu\", \"flatten\"]\n"
                                            "actor_layers = [\"dense(16)\", \"layer_norm\", \"tanh\", \"dense(out)\"]\n"
                                            "critic_observation_layers = [\"dense(16)\", \"layer_norm\", \"tanh\"]\n");
  const std::string bin = POLYAK_BIN_DIR;
  const auto train = run(bin + "/polyak train " + config.string() + " --quiet");
  ASSERT_EQ(train.status, 0) << train.text;
  const fs::path run_dir = dir_ / "runs" / "encoder";
  const auto rows = read_csv(run_dir / "eval.csv");
  ASSERT_GE(rows.size(), 3u);  // the header, 150, 300
  // Played on the final evaluation's episode start (--seed RUN_SEED), the checkpoint's
  // policy drives as the learner's evaluation of it did.
  const auto evaluated = run(bin + "/polyak eval " + run_dir.string() + " --episodes 1 --seed 0");
  ASSERT_EQ(evaluated.status, 0) << evaluated.text;
  EXPECT_THAT(evaluated.text, ::testing::HasSubstr("(CarRacing-v3+repeat4+gray+resize24x24+stack2)"));
  std::smatch m;
  ASSERT_TRUE(std::regex_search(evaluated.text, m, std::regex(R"((-?[0-9]+\.[0-9]+) ± )"))) << evaluated.text;
  EXPECT_NEAR(std::stod(m[1]), std::stod(rows.back()[4]), 0.5) << evaluated.text;
  const auto exported = run(bin + "/polyak export " + run_dir.string() + " --out " + (dir_ / "encoder.onnx").string());
  EXPECT_EQ(exported.status, 0) << exported.text;
  EXPECT_GT(fs::file_size(dir_ / "encoder.onnx"), 1000u);
}

TEST_F(TrainIntegrationTest, AWrapperThatDoesNotFitTheEnvironmentIsRefusedNamingIt) {
  const fs::path config = dir_ / "gray.toml";
  std::ofstream(config) << "[run]\nname = \"never-made\"\nruns_dir = \"" << (dir_ / "runs").string()
                        << "\"\n[wrappers]\ngrayscale = true\n";
  const auto out = run(std::string(POLYAK_BIN_DIR) + "/polyak train " + config.string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_THAT(out.text, ::testing::HasSubstr(config.string() + ": wrappers: Pendulum-v1 (Box(float32, [3])): grayscale needs an RGB image"));
  EXPECT_FALSE(fs::exists(dir_ / "runs" / "never-made"));
}

TEST_F(TrainIntegrationTest, RefusesToOverwriteAnExistingRun) {
  const fs::path runs = dir_ / "runs";
  fs::create_directories(runs / "taken");
  std::ofstream(runs / "taken" / "eval.csv") << "env_steps,updates\n1,2\n";
  const fs::path config = dir_ / "taken.toml";
  std::ofstream(config) << "[run]\nname = \"taken\"\nruns_dir = \"" << runs.string() << "\"\n";
  const auto out = run(std::string(POLYAK_BIN_DIR) + "/polyak train " + config.string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find("already holds a run"), std::string::npos) << out.text;
  EXPECT_EQ(slurp(runs / "taken" / "eval.csv"), "env_steps,updates\n1,2\n");  // untouched
}

TEST_F(TrainIntegrationTest, AnEnvironmentIdPicksItsZooEntry) {
  const std::string polyak = std::string(POLYAK_BIN_DIR) + "/polyak";
  const std::string zoo = std::string(POLYAK_SOURCE_DIR) + "/deploy/configs/";
  // `config ENV_ID --algo A` resolves exactly as the zoo file does.
  const auto by_id = run(polyak + " config Pendulum-v1 --algo ddpg --set learner.tau=0.01");
  const auto by_file = run(polyak + " config " + zoo + "pendulum-ddpg.toml --set learner.tau=0.01");
  EXPECT_EQ(by_id.status, 0) << by_id.text;
  EXPECT_EQ(by_id.text, by_file.text);
  EXPECT_NE(by_id.text.find("tau = 0.01"), std::string::npos) << by_id.text;
  const auto fast = run(polyak + " config Pendulum-v1 --variant fast");
  EXPECT_EQ(fast.text, run(polyak + " config " + zoo + "pendulum-td3-fast.toml").text);
  // No entry: exit 2, naming what the zoo has for that environment.
  const auto missing = run(polyak + " train MountainCarContinuous-v0 --variant fast");
  EXPECT_EQ(missing.status, 2) << missing.text;
  EXPECT_NE(missing.text.find("no mountaincar-td3-fast.toml"), std::string::npos) << missing.text;
  EXPECT_NE(missing.text.find("mountaincar-ddpg.toml"), std::string::npos) << missing.text;
  EXPECT_NE(missing.text.find("mountaincar-td3.toml"), std::string::npos) << missing.text;
  // Neither a file nor an environment id.
  const auto neither = run(polyak + " train NoSuchTask-v9");
  EXPECT_EQ(neither.status, 2) << neither.text;
  EXPECT_NE(neither.text.find("NoSuchTask-v9"), std::string::npos) << neither.text;
}

TEST_F(TrainIntegrationTest, BadConfigIsRefusedNamingTheKey) {
  const fs::path config = dir_ / "bad.toml";
  std::ofstream(config) << "[learner]\ngamma = 1.5\n";
  const auto out = run(std::string(POLYAK_BIN_DIR) + "/polyak train " + config.string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find("learner.gamma"), std::string::npos) << out.text;
  EXPECT_NE(out.text.find("[0, 1]"), std::string::npos) << out.text;
}

TEST_F(TrainIntegrationTest, AnUnknownEnvironmentInAConfigIsRefusedNamingTheKeyAndTheKnownIds) {
  const fs::path config = dir_ / "unknown-env.toml";
  std::ofstream(config) << "[run]\nenv = \"CartPole-v1\"\nname = \"never-made\"\nruns_dir = \"" << (dir_ / "runs").string()
                        << "\"\n";
  const auto out = run(std::string(POLYAK_BIN_DIR) + "/polyak train " + config.string());
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find(config.string() + ": run.env: unknown environment 'CartPole-v1'; known: Pendulum-v1"),
            std::string::npos)
      << out.text;
  EXPECT_FALSE(fs::exists(dir_ / "runs" / "never-made"));  // nothing left behind
}

// What cannot train is refused before anything starts, naming the key and what is allowed:
// a Discrete action space, a random shift of observations that are no images, layers that
// do not fit the observation.
TEST_F(TrainIntegrationTest, WhatCannotTrainIsRefusedNamingTheKeyAndMakesNoRun) {
  const struct {
    const char* toml;
    const char* says;
  } cases[] = {
      {"[run]\nenv = \"CarRacingDiscrete-v3\"\n",
       "run.env: CarRacingDiscrete-v3 acts in Discrete(5); training needs Box actions"},
      {"[run]\nenv = \"Pendulum-v1\"\n[learner]\nrandom_shift = 4\n",
       "learner.random_shift: Pendulum-v1 observes Box(float32, [3]), no image"},
      {"[run]\nenv = \"CarRacing-v3\"\n[wrappers]\ngrayscale = true\nframe_stack = 2\n[replay]\nframe_capacity = 60\n",
       "replay.frame_capacity 60 keeps 60 frames a shard, fewer than one insert message may bring (2 x 2 frames x "
       "actor.send_batch 16 = 64)"},
      {"[run]\nenv = \"Pendulum-v1\"\n[learner]\nactor_layers = [\"conv2d(4, kernel 3)\", \"dense(out)\", \"tanh\"]\n",
       "learner layers: Network: layer 0, conv2d(4, kernel 3, stride 1, padding 0): needs an image, not a vector of 3"},
      {"[run]\nenv = \"Pendulum-v1\"\n[learner]\nactor_layers = [\"dense(16)\", \"relu\", \"dense(out)\"]\n",
       "must end in tanh"},
  };
  for (const auto& c : cases) {
    const fs::path config = dir_ / "refused.toml";
    std::ofstream(config) << c.toml;
    const auto out = run(std::string(POLYAK_BIN_DIR) + "/polyak train " + config.string() + " --set 'run.runs_dir=\"" +
                         (dir_ / "runs").string() + "\"' --set 'run.name=\"never-made\"'");
    EXPECT_EQ(out.status, 2) << out.text;
    EXPECT_NE(out.text.find(c.says), std::string::npos) << out.text;
    EXPECT_FALSE(fs::exists(dir_ / "runs" / "never-made")) << c.toml;
  }
}

}  // namespace
