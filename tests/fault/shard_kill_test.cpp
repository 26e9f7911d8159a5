// A replay shard killed with SIGKILL in the middle of a run loses nothing: `polyak train`
// restarts it, it recovers its snapshot and journal, the actors resend what it had not
// acknowledged, and the run finishes. Every batch an actor saw acknowledged (its ack
// ledger) is then in the shard, transition for transition, by actor id and sequence.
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
#include "replay/shard_server.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;

std::string slurp(const fs::path& path) {
  std::ifstream in(path);
  std::stringstream ss;
  ss << in.rdbuf();
  return ss.str();
}

std::vector<std::vector<std::string>> read_csv(const fs::path& path) {
  std::vector<std::vector<std::string>> rows;
  std::ifstream in(path);
  for (std::string line; std::getline(in, line);) {
    std::vector<std::string> row;
    std::stringstream ss(line);
    for (std::string cell; std::getline(ss, cell, ',');) row.push_back(cell);
    if (!row.empty()) rows.push_back(row);
  }
  return rows;
}

// Inserts the shard reports in its newest metrics row (0 before the first row).
uint64_t shard_inserts(const fs::path& metrics) {
  const auto rows = read_csv(metrics);
  if (rows.size() < 2 || rows.back().size() < 3) return 0;
  return std::stoull(rows.back()[2]);
}

// The pid of the process whose command line contains `needle`, or -1.
pid_t find_process(const std::string& needle) {
  for (const auto& entry : fs::directory_iterator("/proc")) {
    const std::string name = entry.path().filename();
    if (name.find_first_not_of("0123456789") != std::string::npos) continue;
    std::string cmdline = slurp(entry.path() / "cmdline");
    std::replace(cmdline.begin(), cmdline.end(), '\0', ' ');
    if (cmdline.find("polyak-replay") != std::string::npos && cmdline.find(needle) != std::string::npos) {
      return pid_t(std::stoi(name));
    }
  }
  return -1;
}

class ShardKillTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("polyak-fault-" + std::to_string(getpid()));
    fs::remove_all(dir_);
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  fs::path dir_;
};

TEST_F(ShardKillTest, EveryAcknowledgedTransitionSurvivesASigkilledShard) {
  const fs::path config_path = dir_ / "fault.toml";
  std::ofstream(config_path) << R"(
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
snapshot_every_s = 0.5   # the kill lands after snapshots, with journal records after them

[learner]
hidden = [32, 32]
batch_size = 64

[eval]
every_env_steps = 8000
episodes = 1
)";
  const fs::path run_dir = dir_ / "runs" / "fault";
  const std::string out_path = (dir_ / "train.out").string();
  const pid_t train = fork();
  ASSERT_GE(train, 0);
  if (train == 0) {
    freopen(out_path.c_str(), "w", stdout);
    dup2(fileno(stdout), 2);
    const std::string bin = std::string(POLYAK_BIN_DIR) + "/polyak";
    execl(bin.c_str(), bin.c_str(), "train", config_path.c_str(), "--quiet", nullptr);
    _exit(127);
  }

  // Kill shard 0 once it holds a third of its share, after a snapshot or two.
  const fs::path metrics = run_dir / "replay-0.csv";
  pid_t shard = -1;
  for (int i = 0; i < 600 && shard < 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
    if (shard_inserts(metrics) >= 2500) shard = find_process((run_dir / "replay-0").string());
  }
  ASSERT_GT(shard, 0) << "shard 0 never reached 2500 inserts; launcher output:\n" << slurp(out_path);
  const uint64_t before_kill = shard_inserts(metrics);
  ASSERT_EQ(kill(shard, SIGKILL), 0);

  int status = 0;
  for (int i = 0; i < 1800 && waitpid(train, &status, WNOHANG) == 0; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
  if (waitpid(train, &status, WNOHANG) == 0) {
    kill(train, SIGINT);
    waitpid(train, &status, 0);
    FAIL() << "the run did not finish within 90 s of the kill; output:\n" << slurp(out_path);
  }
  const std::string out = slurp(out_path);
  ASSERT_TRUE(WIFEXITED(status) && WEXITSTATUS(status) == 0) << out;
  EXPECT_NE(out.find("replay-0 died (killed by signal"), std::string::npos) << out;
  EXPECT_NE(out.find("restarting it (1 of 3)"), std::string::npos) << out;
  EXPECT_NE(out.find("final eval return"), std::string::npos) << out;
  const std::string shard_log = slurp(run_dir / "logs" / "replay-0.log");
  EXPECT_NE(shard_log.find("recovered"), std::string::npos) << shard_log;

  // What the actors saw acknowledged: (actor, shard, sequence) -> transitions.
  std::map<std::tuple<uint32_t, int, uint64_t>, uint32_t> acknowledged;
  std::map<uint32_t, uint64_t> per_actor;
  for (int a = 0; a < 2; ++a) {
    const auto rows = read_csv(run_dir / ("acks-" + std::to_string(a) + ".csv"));
    ASSERT_GT(rows.size(), 1u);
    for (size_t r = 1; r < rows.size(); ++r) {
      ASSERT_EQ(rows[r].size(), 4u);
      const auto key = std::make_tuple(uint32_t(std::stoul(rows[r][0])), std::stoi(rows[r][1]), std::stoull(rows[r][2]));
      EXPECT_TRUE(acknowledged.emplace(key, uint32_t(std::stoul(rows[r][3]))).second) << "acknowledged twice";
      per_actor[std::get<0>(key)] += std::stoul(rows[r][3]);
    }
  }
  EXPECT_EQ(per_actor[0], 8000u);  // each actor's whole budget was acknowledged
  EXPECT_EQ(per_actor[1], 8000u);

  // What the shards hold, from their data directories (recovered as a restart would).
  const RunConfig config = load_config((run_dir / "config.toml").string());
  std::map<std::tuple<uint32_t, int, uint64_t>, uint32_t> stored;
  uint64_t total = 0;
  for (int s = 0; s < 2; ++s) {
    replay::ShardOptions o;
    o.index = s;
    o.endpoint = "inproc://inspect-" + std::to_string(s);
    o.capacity = config.shard_capacity();
    o.obs_dim = 3;
    o.action_dim = 1;
    o.selector = config.replay.selector;
    o.priority_exponent = config.replay.priority_exponent;
    o.data_dir = (run_dir / ("replay-" + std::to_string(s))).string();
    o.sync = false;
    zmq::context_t context(0);
    replay::ShardServer server(context, o);
    const auto& table = server.table();
    for (int64_t slot = 0; slot < table.size(); ++slot) {
      const uint64_t origin = table.origin(slot);
      ++stored[std::make_tuple(replay::origin_actor(origin), s, replay::origin_sequence(origin))];
    }
    total += uint64_t(table.size());
  }
  for (const auto& [key, count] : acknowledged) {
    const auto it = stored.find(key);
    ASSERT_NE(it, stored.end()) << "actor " << std::get<0>(key) << " batch " << std::get<2>(key) << " on shard "
                                << std::get<1>(key) << " was acknowledged but is not stored";
    EXPECT_EQ(it->second, count) << "actor " << std::get<0>(key) << " batch " << std::get<2>(key);
  }
  EXPECT_EQ(stored.size(), acknowledged.size());  // nothing stored twice, nothing unacknowledged
  EXPECT_EQ(total, 16000u);
  EXPECT_GT(before_kill, 0u);
}

}  // namespace
}  // namespace polyak
