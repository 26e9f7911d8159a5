// RunLayout: the run directory, private ipc directories, the CPU plan in the command lines,
// and the role command lines the launcher (or another backend) starts.
#include "deploy/run_layout.h"

#include <gtest/gtest.h>
#include <sys/stat.h>

#include <algorithm>
#include <string>
#include <vector>

#include "tests/support/files.h"

namespace polyak::deploy {
namespace {
namespace fs = std::filesystem;

bool has(const std::vector<std::string>& argv, const std::string& flag, const std::string& value) {
  const auto it = std::find(argv.begin(), argv.end(), flag);
  return it != argv.end() && it + 1 != argv.end() && *(it + 1) == value;
}

class RunLayoutTest : public ::testing::Test {
 protected:
  RunLayoutTest() {
    config_.run.name = "layout";
    config_.run.runs_dir = (dir_.path() / "runs").string();
    config_.topology.actors = 2;
    config_.topology.shards = 2;
    options_.bin_dir = "/opt/polyak/bin";
    options_.command_line = "polyak train x.toml";
    options_.code_version = "v1";
  }
  CpuPlacement two_cpus() const {
    CpuPlacement p;
    p.allowed = {0, 1};
    p.learner = 0;
    p.others = {1};
    return p;
  }
  TempDir dir_;
  RunConfig config_;
  LayoutOptions options_;
};

TEST_F(RunLayoutTest, MakesTheRunDirectoryWithItsFiles) {
  const RunLayout layout(config_, options_, two_cpus());
  EXPECT_EQ(layout.run_dir(), dir_.path() / "runs" / "layout");
  EXPECT_TRUE(fs::is_directory(layout.run_dir() / "logs"));
  EXPECT_EQ(test::slurp(layout.run_dir() / "command.txt"), "polyak train x.toml\n");
  EXPECT_EQ(test::slurp(layout.run_dir() / "version.txt"), "v1\n");
  EXPECT_EQ(load_config(layout.config_path()).topology.actors, 2);  // the resolved config
  EXPECT_EQ(layout.log_path("actor-1"), (layout.run_dir() / "logs" / "actor-1.log").string());
}

TEST_F(RunLayoutTest, IpcSocketsLiveInAPrivateDirectoryThatIsNeverReused) {
  config_.network.transport = Transport::kIpc;
  std::string first_dir;
  {
    const RunLayout first(config_, options_, two_cpus());
    const std::string weights = first.endpoints().weights;
    ASSERT_EQ(weights.rfind("ipc://", 0), 0u) << weights;
    first_dir = fs::path(weights.substr(6)).parent_path().string();
    struct stat st {};
    ASSERT_EQ(::stat(first_dir.c_str(), &st), 0);
    EXPECT_EQ(st.st_mode & 0777, 0700u);  // only this user can reach the sockets
    config_.run.name = "layout-2";
    const RunLayout second(config_, options_, two_cpus());
    const std::string second_dir = fs::path(second.endpoints().weights.substr(6)).parent_path().string();
    EXPECT_NE(second_dir, first_dir);  // a fresh directory, never an existing one
    EXPECT_EQ(second.endpoints().shards.size(), 2u);
    EXPECT_EQ(fs::path(second.endpoints().shards[1].substr(6)).parent_path(), second_dir);
  }
  EXPECT_FALSE(fs::exists(first_dir));  // removed with its layout
}

TEST_F(RunLayoutTest, TcpEndpointsGetFreePortsOnTheHost) {
  config_.network.transport = Transport::kTcp;
  config_.network.host = "127.0.0.1";
  const RunLayout layout(config_, options_, two_cpus());
  EXPECT_EQ(layout.endpoints().weights.rfind("tcp://127.0.0.1:", 0), 0u) << layout.endpoints().weights;
  EXPECT_EQ(layout.endpoints().shard_list(), layout.endpoints().shards[0] + "," + layout.endpoints().shards[1]);
}

TEST_F(RunLayoutTest, ANewRunRefusesADirectoryThatHoldsARun) {
  {
    const RunLayout layout(config_, options_, two_cpus());
    std::ofstream(layout.run_dir() / "eval.csv") << "env_steps\n";
  }
  EXPECT_THROW(RunLayout(config_, options_, two_cpus()), ConfigError);
  options_.resume = true;
  EXPECT_NO_THROW(RunLayout(config_, options_, two_cpus()));
  EXPECT_EQ(test::slurp(dir_.path() / "runs" / "layout" / "command.txt"), "polyak train x.toml\npolyak train x.toml\n");
}

// A resumed run's clock continues from the latest wall_s it recorded: an interrupt can write
// the final evaluation (eval.csv) after the last metrics row, and the resumed run's rows must
// not go back behind it.
TEST_F(RunLayoutTest, AResumedRunsClockStartsAfterItsLatestMetricsOrEvaluationRow) {
  fs::path run_dir;
  {
    const RunLayout layout(config_, options_, two_cpus());
    run_dir = layout.run_dir();
  }
  std::ofstream(run_dir / "metrics.csv") << "wall_s,env_steps\n10.5,100\n30.25,900\n";
  std::ofstream(run_dir / "eval.csv") << "env_steps,updates,wall_s,policy_version,return_mean\n500,400,20.0,4,-900\n"
                                         "1000,950,30.75,9,-500\n";
  options_.resume = true;
  options_.start_unix = 1000.0;
  EXPECT_DOUBLE_EQ(RunLayout(config_, options_, two_cpus()).start_unix(), 1000.0 - 30.75);
  std::ofstream(run_dir / "eval.csv") << "env_steps,updates,wall_s\n500,400,20.0\n";  // metrics later this time
  EXPECT_DOUBLE_EQ(RunLayout(config_, options_, two_cpus()).start_unix(), 1000.0 - 30.25);
  std::ofstream(run_dir / "eval.csv") << "env_steps,updates,wall_s\n500,400,soon\n";
  try {
    (void)RunLayout(config_, options_, two_cpus());
    ADD_FAILURE() << "a damaged eval.csv was taken";
  } catch (const ConfigError& e) {
    EXPECT_NE(std::string(e.what()).find((run_dir / "eval.csv").string() + ":2:3: wall_s 'soon' is not a number"),
              std::string::npos)
        << e.what();
  }
}

TEST_F(RunLayoutTest, TheLearnerGetsItsCoreAndTheOthersTheRestOfTheSet) {
  const RunLayout layout(config_, options_, two_cpus());
  const auto learner = layout.learner_command();
  EXPECT_EQ(learner.role, "learner");
  EXPECT_EQ(learner.argv[0], "/opt/polyak/bin/polyak-learner");
  EXPECT_TRUE(has(learner.argv, "--cpu", "0"));
  EXPECT_TRUE(has(learner.argv, "--replay", layout.endpoints().shard_list()));
  EXPECT_EQ(learner.cpus, (std::vector<int>{0, 1}));  // its I/O thread runs off its core
  EXPECT_EQ(layout.actor_command(1).cpus, (std::vector<int>{1}));
  EXPECT_EQ(layout.replay_command(0).cpus, (std::vector<int>{1}));
}

TEST_F(RunLayoutTest, RoleCommandLinesCarryTheirRolesFlags) {
  config_.actor.ack_ledger = true;
  const RunLayout durable(config_, options_, two_cpus());
  const auto shard = durable.replay_command(1);
  EXPECT_EQ(shard.role, "replay-1");
  EXPECT_TRUE(has(shard.argv, "--bind", durable.endpoints().shards[1]));
  EXPECT_TRUE(has(shard.argv, "--data-dir", (durable.run_dir() / "replay-1").string()));
  const auto actor = durable.actor_command(0);
  EXPECT_EQ(actor.role, "actor-0");
  EXPECT_TRUE(has(actor.argv, "--id", "0"));
  EXPECT_TRUE(has(actor.argv, "--ack-ledger", durable.csv_path("acks-0")));

  config_.run.name = "memory";
  config_.replay.durability = Durability::kNone;
  const RunLayout memory(config_, options_, two_cpus());
  const auto argv = memory.replay_command(0).argv;
  EXPECT_EQ(std::find(argv.begin(), argv.end(), "--data-dir"), argv.end());  // nothing to recover
}

}  // namespace
}  // namespace polyak::deploy
