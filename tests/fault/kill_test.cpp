// Processes killed with SIGKILL at random moments of a Pendulum-v1 run that learns (2
// actors, 2 shards, a learner; TD3 with prioritized 3-step replay on 64-64 networks, which
// solves Pendulum in a few thousand steps): each time the run finishes with a final
// evaluation >= -200, and nothing acknowledged is lost. A killed shard is restarted,
// recovers its snapshot and journal, and the actors resend what it had not acknowledged; a
// killed actor is restarted and continues its replay streams; a killed learner resumes
// from its newest checkpoint, its counters continuing from there. Every batch an actor saw
// acknowledged (its ack ledger) is in its shard, transition for transition, by actor id
// and sequence.
//
// The kill moments are drawn from a seed printed with each test (POLYAK_FAULT_SEED=N
// replays one).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <regex>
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
    const char* fixed = std::getenv("POLYAK_FAULT_SEED");
    seed_ = fixed ? std::stoull(fixed) : std::random_device{}();
    rng_.seed(seed_);
    std::printf("kill moments from POLYAK_FAULT_SEED=%llu\n", static_cast<unsigned long long>(seed_));
    RecordProperty("fault_seed", std::to_string(seed_));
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
seed = 16  # undisturbed: final -118 (64-64 or 128-128); other seeds' evaluation starts are
           # harder (seeds 12 and 13 end near -200 however well trained): kill moments vary, not it
total_env_steps = 20000
runs_dir = ")" << (dir_ / "runs").string() << R"("

[topology]
actors = 2
shards = 2

[actor]
random_steps = 1000
ack_ledger = true
resend_after_s = 0.5

[replay]
capacity = 100000        # no eviction: every transition of the run stays
min_size = 1000
samples_per_insert = 100
selector = "prioritized"
n_step = 3
durability = "fsync"
snapshot_every_s = 0.5   # a kill lands after snapshots, with journal records after them

[learner]
hidden = [64, 64]
batch_size = 100
checkpoint_every = 1000

[eval]
every_env_steps = 4000
episodes = 10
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
  // line contains `needle` (not `spare`: a process already killed once). Returns its pid.
  pid_t kill_when_shard0_holds(uint64_t inserts, const std::string& program, const std::string& needle, pid_t spare = -1) {
    pid_t victim = -1;
    for (int i = 0; i < 3600 && victim < 0; ++i) {  // 90 s: a slow, busy 2-core machine
      std::this_thread::sleep_for(std::chrono::milliseconds(25));
      if (shard_inserts(run_dir_ / "replay-0.csv") >= inserts) victim = find_process(program, needle);
      if (victim == spare) victim = -1;
    }
    EXPECT_GT(victim, 0) << "shard 0 never reached " << inserts << " inserts; launcher output:\n" << slurp(out_path_);
    if (victim > 0) {
      EXPECT_EQ(kill(victim, SIGKILL), 0);
    }
    std::printf("killed %s (pid %d) at %llu inserts into shard 0\n", program.c_str(), int(victim),
                static_cast<unsigned long long>(inserts));
    return victim;
  }

  void wait_for_shard0(uint64_t inserts) {
    for (int i = 0; i < 1800 && shard_inserts(run_dir_ / "replay-0.csv") < inserts; ++i) {  // 90 s, as above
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
    EXPECT_EQ(rows.back()[0], "20000");  // the whole budget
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

  // A moment to strike: shard 0 holding between `low` and `high` transitions (it gets
  // about half of the run's 20000).
  uint64_t moment(uint64_t low, uint64_t high) { return std::uniform_int_distribution<uint64_t>(low, high)(rng_); }

  // The final evaluation's mean return (10 episodes), from the launcher's last line.
  double final_return() const {
    std::smatch m;
    if (!std::regex_search(out_, m, std::regex(R"(final eval return: (-?[0-9.]+) ± [0-9.]+ \(10 episodes\))"))) return -1e9;
    return std::stod(m[1]);
  }
  void expect_solved() const {
    std::printf("final evaluation %.1f (10 episodes)\n", final_return());
    EXPECT_GE(final_return(), -200.0) << "POLYAK_FAULT_SEED=" << seed_ << "\n" << out_;
  }

  uint64_t seed_ = 0;
  std::mt19937_64 rng_;
  fs::path dir_, run_dir_;
  std::string out_path_, out_;
  pid_t train_ = -1;
};

TEST_F(KillTest, EveryAcknowledgedTransitionSurvivesASigkilledShard) {
  start_run();
  kill_when_shard0_holds(moment(1500, 8000), "polyak-replay", (run_dir_ / "replay-0").string());
  expect_run_finishes();
  EXPECT_NE(out_.find("replay-0 died (killed by signal"), std::string::npos) << out_;
  EXPECT_NE(out_.find("restarting it (1 of 3, in "), std::string::npos) << out_;
  const std::string shard_log = slurp(run_dir_ / "logs" / "replay-0.log");
  EXPECT_NE(shard_log.find("recovered"), std::string::npos) << shard_log;
  expect_solved();

  const auto acks = acknowledged();
  const auto items = stored();
  std::map<uint32_t, uint64_t> per_actor;
  uint64_t total = 0;
  for (const auto& [key, count] : acks) per_actor[std::get<0>(key)] += count;
  for (const auto& [key, count] : items) total += count;
  EXPECT_EQ(per_actor[0], 10000u);  // each actor's whole budget was acknowledged
  EXPECT_EQ(per_actor[1], 10000u);
  expect_acknowledged_stored(acks, items);
  EXPECT_EQ(items.size(), acks.size());  // nothing stored twice, nothing unacknowledged
  EXPECT_EQ(total, 20000u);
}

TEST_F(KillTest, EveryAcknowledgedTransitionSurvivesAnActorSigkilledTwice) {
  start_run();
  const std::string first = " --id " + std::to_string(rng_() % 2) + " ", second = " --id " + std::to_string(rng_() % 2) + " ";
  const std::string config = (run_dir_ / "config.toml").string();
  const uint64_t at = moment(1500, 5000);
  const pid_t killed = kill_when_shard0_holds(at, "polyak-actor", config + first);
  kill_when_shard0_holds(at + moment(500, 3000), "polyak-actor", config + second, killed);
  expect_run_finishes();
  size_t deaths = 0;
  for (size_t p = out_.find("died (killed by signal"); p != std::string::npos; p = out_.find("died (killed by signal", p + 1)) ++deaths;
  EXPECT_EQ(deaths, 2u) << out_;
  expect_solved();

  const auto acks = acknowledged();
  const auto items = stored();
  expect_acknowledged_stored(acks, items);
  // Stored but never acknowledged: only batches a killed actor had in flight (at most
  // actor.max_in_flight per shard, per kill), whose acknowledgements died with it.
  int unacknowledged = 0;
  for (const auto& [key, count] : items) {
    if (acks.count(key)) continue;
    ++unacknowledged;
    EXPECT_TRUE(first.find(std::to_string(std::get<0>(key))) != std::string::npos ||
                second.find(std::to_string(std::get<0>(key))) != std::string::npos)
        << "actor " << std::get<0>(key) << " was not killed: all its batches were acknowledged";
  }
  EXPECT_LE(unacknowledged, 2 * 2 * 4);
  std::printf("%zu batches acknowledged and stored, %d stored without an acknowledgement (in flight at a kill)\n",
              acks.size(), unacknowledged);
}

TEST_F(KillTest, ASigkilledLearnerResumesFromItsCheckpointAndItsCountersContinue) {
  start_run();
  kill_when_shard0_holds(moment(2000, 8000), "polyak-learner", run_dir_.string());
  // The learner is dead: its newest checkpoint is the one the next learner must resume from.
  const fs::path newest = fs::read_symlink(run_dir_ / "checkpoint");
  const uint64_t checkpoint_updates = std::stoull(newest.filename().string());
  expect_run_finishes();
  EXPECT_NE(out_.find("learner died (killed by signal"), std::string::npos) << out_;
  EXPECT_NE(out_.find("from its last checkpoint"), std::string::npos) << out_;
  const std::string log = slurp(run_dir_ / "logs" / "learner.log");
  std::smatch m;
  ASSERT_TRUE(std::regex_search(log, m, std::regex(R"(resuming from (\S+): (\d+) updates, (\d+) env steps)"))) << log;
  EXPECT_EQ(fs::path(m[1].str()).filename(), newest.filename());
  EXPECT_EQ(std::stoull(m[2]), checkpoint_updates);
  // Every evaluation after the resume counts on from the checkpoint.
  const auto rows = read_csv(run_dir_ / "eval.csv");
  for (size_t r = 1; r < rows.size(); ++r) {
    if (std::stoull(rows[r][0]) > std::stoull(m[3])) {
      EXPECT_GE(std::stoull(rows[r][1]), checkpoint_updates) << "row " << r;
    }
  }
  expect_curve_continues();
  expect_solved();
  expect_acknowledged_stored(acknowledged(), stored());
}

TEST_F(KillTest, ResumeAfterAnInterruptContinuesTheCurveAndSolvesTheTask) {
  start_run();
  wait_for_shard0(moment(2000, 7000));
  ASSERT_EQ(kill(train_, SIGINT), 0);  // Ctrl-C: the learner checkpoints, everything stops
  int status = 0;
  waitpid(train_, &status, 0);
  train_ = -1;
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 130) << slurp(out_path_);
  const auto before = read_csv(run_dir_ / "eval.csv");
  ASSERT_GE(before.size(), 2u);  // the interrupted run's final evaluation
  EXPECT_LT(std::stoull(before.back()[0]), 20000u);

  start_run(/*resume=*/true);
  expect_run_finishes();
  expect_curve_continues();
  expect_solved();
  EXPECT_GT(read_csv(run_dir_ / "eval.csv").size(), before.size());
  const std::string actor_log = slurp(run_dir_ / "logs" / "actor-0.log");
  EXPECT_NE(actor_log.find("done by its predecessors"), std::string::npos) << actor_log;
  expect_acknowledged_stored(acknowledged(), stored());
}

}  // namespace
}  // namespace polyak
