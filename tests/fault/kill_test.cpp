// Processes killed with SIGKILL in the middle of a `polyak train` run (2 actors, 2 shards)
// lose nothing acknowledged. A killed shard is restarted, recovers its snapshot and
// journal, and the actors resend what it had not acknowledged; a killed actor is
// restarted and continues its replay streams. Either way the run finishes, and every batch
// an actor saw acknowledged (its ack ledger) is in its shard, transition for transition, by
// actor id and sequence.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string>
#include <thread>
#include <tuple>
#include <vector>

#include "common/config.h"
#include "tests/support/files.h"
#include "replay/shard_server.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;

using test::read_csv;
using test::slurp;

// Inserts the shard reports in its newest metrics row (0 before the first row).
uint64_t shard_inserts(const fs::path& metrics) {
  const auto rows = read_csv(metrics);
  if (rows.size() < 2 || rows.back().size() < 3) return 0;
  return std::stoull(rows.back()[2]);
}

// The pid of the `program` process whose command line contains `needle`, or -1.
pid_t find_process(const std::string& program, const std::string& needle) {
  for (const auto& entry : fs::directory_iterator("/proc")) {
    const std::string name = entry.path().filename();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::string cmdline = slurp(entry.path() / "cmdline");
    std::replace(cmdline.begin(), cmdline.end(), '\0', ' ');
    if (cmdline.find(program) != std::string::npos && cmdline.find(needle) != std::string::npos) {
      return pid_t(std::stoi(name));
    }
  }
  return -1;
}

using Key = std::tuple<uint32_t, int, uint64_t>;  // actor, shard, sequence

class KillTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-fault-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
    run_dir_ = dir_ / "runs" / "fault";
    out_path_ = (dir_ / "train.out").string();
  }
  void TearDown() override {
    if (train_ > 0 && waitpid(train_, nullptr, WNOHANG) == 0) {
      kill(train_, SIGINT);
      waitpid(train_, nullptr, 0);
    }
    fs::remove_all(dir_);
  }

  // Starts `polyak train` on the test's config, or with `resume` on its run directory.
  void start_run(bool resume = false) {
    const fs::path config_path = dir_ / "fault.toml";
    if (!resume) std::ofstream(config_path) << R"(
[run]
name = "fault"
env = "Pendulum-v1"
algo = "td3"
seed = 5
total_env_steps = 16000
runs_dir = ")" << (dir_ / "runs").string() << R"("

[topology]
actors = 2
shards = 2

[actor]
random_steps = 2000
ack_ledger = true
resend_after_s = 0.5

[replay]
capacity = 100000        # no eviction: every transition of the run stays
min_size = 1000
samples_per_insert = 64
selector = "prioritized"
n_step = 3
durability = "fsync"
snapshot_every_s = 0.5   # a kill lands after snapshots, with journal records after them

[learner]
hidden = [32, 32]
batch_size = 64
checkpoint_every = 1000

[eval]
every_env_steps = 8000
episodes = 1
)";
    train_ = fork();
    ASSERT_GE(train_, 0);
    if (train_ == 0) {
      freopen(out_path_.c_str(), "w", stdout);
      dup2(fileno(stdout), 2);
      const std::string bin = std::string(POLYAK_BIN_DIR) + "/polyak";
      if (resume) {
        execl(bin.c_str(), bin.c_str(), "train", "--resume", run_dir_.c_str(), "--quiet", nullptr);
      } else {
        execl(bin.c_str(), bin.c_str(), "train", config_path.c_str(), "--quiet", nullptr);
      }
      _exit(127);
    }
  }

  // Waits for shard 0 to hold `inserts`, then SIGKILLs the `program` process whose command
  // line contains `needle`.
  void kill_when_shard0_holds(uint64_t inserts, const std::string& program, const std::string& needle) {
    pid_t victim = -1;
    for (int i = 0; i < 600 && victim < 0; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
      if (shard_inserts(run_dir_ / "replay-0.csv") >= inserts) victim = find_process(program, needle);
    }
    ASSERT_GT(victim, 0) << "shard 0 never reached " << inserts << " inserts; launcher output:\n" << slurp(out_path_);
    ASSERT_EQ(kill(victim, SIGKILL), 0);
  }

  void wait_for_shard0(uint64_t inserts) {
    for (int i = 0; i < 600 && shard_inserts(run_dir_ / "replay-0.csv") < inserts; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    ASSERT_GE(shard_inserts(run_dir_ / "replay-0.csv"), inserts) << slurp(out_path_);
  }

  // eval.csv's env_steps and updates never go back (a resumed learner continues them).
  void expect_curve_continues() {
    const auto rows = read_csv(run_dir_ / "eval.csv");
    ASSERT_GT(rows.size(), 2u);
    EXPECT_EQ(rows[0][0], "env_steps");
    for (size_t r = 2; r < rows.size(); ++r) {
      EXPECT_GE(std::stoull(rows[r][0]), std::stoull(rows[r - 1][0])) << "env_steps went back at row " << r;
      EXPECT_GE(std::stoull(rows[r][1]), std::stoull(rows[r - 1][1])) << "updates went back at row " << r;
      EXPECT_GE(std::stod(rows[r][2]), std::stod(rows[r - 1][2])) << "wall_s went back at row " << r;
    }
    EXPECT_EQ(rows.back()[0], "16000");  // the whole budget
  }

  // Waits for the run to end; it must succeed.
  void expect_run_finishes() {
    int status = 0;
    for (int i = 0; i < 1800 && waitpid(train_, &status, WNOHANG) == 0; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
    if (waitpid(train_, &status, WNOHANG) == 0) {
      kill(train_, SIGINT);
      waitpid(train_, &status, 0);
      train_ = -1;
      FAIL() << "the run did not finish within 90 s of the kill; output:\n" << slurp(out_path_);
    }
    train_ = -1;
    out_ = slurp(out_path_);
    ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << out_;
    EXPECT_NE(out_.find("final eval return"), std::string::npos) << out_;
  }

  // What the actors saw acknowledged: (actor, shard, sequence) -> transitions.
  std::map<Key, uint32_t> acknowledged() {
    std::map<Key, uint32_t> acks;
    for (int a = 0; a < 2; ++a) {
      const auto rows = read_csv(run_dir_ / ("acks-" + std::to_string(a) + ".csv"));
      EXPECT_GT(rows.size(), 1u);
      for (size_t r = 1; r < rows.size(); ++r) {
        if (rows[r][0] == "actor") continue;  // a restarted actor's ledger continues the file
        EXPECT_EQ(rows[r].size(), 4u);
        const Key key{uint32_t(std::stoul(rows[r][0])), std::stoi(rows[r][1]), std::stoull(rows[r][2])};
        EXPECT_TRUE(acks.emplace(key, uint32_t(std::stoul(rows[r][3]))).second) << "acknowledged twice";
      }
    }
    return acks;
  }

  // What the shards hold, from their data directories (recovered as a restart would).
  std::map<Key, uint32_t> stored() {
    const RunConfig config = load_config((run_dir_ / "config.toml").string());
    std::map<Key, uint32_t> items;
    for (int s = 0; s < 2; ++s) {
      replay::ShardOptions o;
      o.index = s;
      o.endpoint = "inproc://inspect-" + std::to_string(s);
      o.capacity = config.shard_capacity();
      o.obs_dim = 3;
      o.action_dim = 1;
      o.selector = config.replay.selector;
      o.priority_exponent = config.replay.priority_exponent;
      o.data_dir = (run_dir_ / ("replay-" + std::to_string(s))).string();
      o.sync = false;
      zmq::context_t context(0);
      replay::ShardServer server(context, o);
      const auto& table = server.table();
      for (int64_t slot = 0; slot < table.size(); ++slot) {
        const uint64_t origin = table.origin(slot);
        ++items[Key{replay::origin_actor(origin), s, replay::origin_sequence(origin)}];
      }
    }
    return items;
  }

  // Every acknowledged batch is stored, transition for transition.
  static void expect_acknowledged_stored(const std::map<Key, uint32_t>& acks, const std::map<Key, uint32_t>& items) {
    for (const auto& [key, count] : acks) {
      const auto it = items.find(key);
      ASSERT_NE(it, items.end()) << "actor " << std::get<0>(key) << " batch " << std::get<2>(key) << " on shard "
                                 << std::get<1>(key) << " was acknowledged but is not stored";
      EXPECT_EQ(it->second, count) << "actor " << std::get<0>(key) << " batch " << std::get<2>(key);
    }
  }

  fs::path dir_, run_dir_;
  std::string out_path_, out_;
  pid_t train_ = -1;
};

TEST_F(KillTest, EveryAcknowledgedTransitionSurvivesASigkilledShard) {
  start_run();
  kill_when_shard0_holds(2500, "polyak-replay", (run_dir_ / "replay-0").string());
  expect_run_finishes();
  EXPECT_NE(out_.find("replay-0 died (killed by signal"), std::string::npos) << out_;
  EXPECT_NE(out_.find("restarting it (1 of 3, in "), std::string::npos) << out_;
  const std::string shard_log = slurp(run_dir_ / "logs" / "replay-0.log");
  EXPECT_NE(shard_log.find("recovered"), std::string::npos) << shard_log;

  const auto acks = acknowledged();
  const auto items = stored();
  std::map<uint32_t, uint64_t> per_actor;
  uint64_t total = 0;
  for (const auto& [key, count] : acks) per_actor[std::get<0>(key)] += count;
  for (const auto& [key, count] : items) total += count;
  EXPECT_EQ(per_actor[0], 8000u);  // each actor's whole budget was acknowledged
  EXPECT_EQ(per_actor[1], 8000u);
  expect_acknowledged_stored(acks, items);
  EXPECT_EQ(items.size(), acks.size());  // nothing stored twice, nothing unacknowledged
  EXPECT_EQ(total, 16000u);
}

TEST_F(KillTest, EveryAcknowledgedTransitionSurvivesASigkilledActor) {
  start_run();
  kill_when_shard0_holds(2500, "polyak-actor", (run_dir_ / "config.toml").string() + " --id 0 ");
  const size_t ledger_at_kill = read_csv(run_dir_ / "acks-0.csv").size();
  expect_run_finishes();
  EXPECT_NE(out_.find("actor-0 died (killed by signal"), std::string::npos) << out_;
  EXPECT_NE(out_.find("restarting it (1 of 3, in "), std::string::npos) << out_;

  const auto acks = acknowledged();
  const auto items = stored();
  expect_acknowledged_stored(acks, items);
  // Stored but never acknowledged: only batches the killed actor had in flight (at most
  // actor.max_in_flight per shard), whose acknowledgements died with it.
  int unacknowledged = 0;
  for (const auto& [key, count] : items) {
    if (acks.count(key)) continue;
    ++unacknowledged;
    EXPECT_EQ(std::get<0>(key), 0u) << "actor 1 was not killed: all its batches were acknowledged";
  }
  EXPECT_LE(unacknowledged, 2 * 4);
  // The restarted actor continued its streams: it added acknowledged batches to the ledger
  // after the kill, under sequence numbers its predecessor had not used (acknowledged()
  // fails on any key seen twice).
  EXPECT_GT(read_csv(run_dir_ / "acks-0.csv").size(), ledger_at_kill);
}

TEST_F(KillTest, ASigkilledLearnerResumesFromItsCheckpointAndTheRunFinishes) {
  start_run();
  kill_when_shard0_holds(3000, "polyak-learner", run_dir_.string());
  expect_run_finishes();
  EXPECT_NE(out_.find("learner died (killed by signal"), std::string::npos) << out_;
  EXPECT_NE(out_.find("from its last checkpoint"), std::string::npos) << out_;
  const std::string log = slurp(run_dir_ / "logs" / "learner.log");
  EXPECT_NE(log.find("resuming from"), std::string::npos) << log;
  expect_curve_continues();
  expect_acknowledged_stored(acknowledged(), stored());
}

TEST_F(KillTest, ResumeAfterAnInterruptContinuesTheCurve) {
  start_run();
  wait_for_shard0(3000);
  ASSERT_EQ(kill(train_, SIGINT), 0);  // Ctrl-C: the learner checkpoints, everything stops
  int status = 0;
  waitpid(train_, &status, 0);
  train_ = -1;
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 130) << slurp(out_path_);
  const auto before = read_csv(run_dir_ / "eval.csv");
  ASSERT_GE(before.size(), 2u);  // the interrupted run's final evaluation
  EXPECT_LT(std::stoull(before.back()[0]), 16000u);

  start_run(/*resume=*/true);
  expect_run_finishes();
  expect_curve_continues();
  EXPECT_GT(read_csv(run_dir_ / "eval.csv").size(), before.size());
  const std::string actor_log = slurp(run_dir_ / "logs" / "actor-0.log");
  EXPECT_NE(actor_log.find("done by its predecessors"), std::string::npos) << actor_log;
  expect_acknowledged_stored(acknowledged(), stored());
}

}  // namespace
}  // namespace polyak
