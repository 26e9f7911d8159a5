// SIGKILL of the `polyak train` launcher itself, in the middle of a Pendulum run: it gets
// no chance to stop anything, yet within a few seconds no process of the run is left (its
// children die with it: PR_SET_PDEATHSIG, common/subprocess.h).
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>

#include <chrono>
#include <fstream>
#include <string>
#include <thread>

#include "common/subprocess.h"
#include "tests/support/files.h"
#include "tests/support/run_processes.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using namespace std::chrono_literals;

TEST(LauncherKillTest, ASigkilledLauncherLeavesNoProcessOfItsRunBehind) {
  TempDir dir;
  const fs::path config = dir.path() / "run.toml";
  std::ofstream(config) << "[run]\nname = \"orphans\"\nenv = \"Pendulum-v1\"\ntotal_env_steps = 200000\n"
                        << "runs_dir = \"" << (dir.path() / "runs").string() << "\"\n"
                        << "[topology]\nactors = 2\nshards = 2\n"
                        << "[network]\ntransport = \"tcp\"\nhost = \"127.0.0.1\"\n"
                        << "[replay]\nmin_size = 500\n[learner]\nhidden = [16, 16]\n";
  const std::string run_dir = (dir.path() / "runs" / "orphans").string();
  Subprocess::Options o;
  o.argv = {std::string(POLYAK_BIN_DIR) + "/polyak", "train", config.string(), "--quiet"};
  o.log_path = (dir.path() / "train.out").string();
  Subprocess launcher(std::move(o));

  // The whole run is up: the learner, 2 actors and 2 shards.
  const auto until = std::chrono::steady_clock::now() + 30s;
  while (test::run_processes(run_dir).size() < 5 && std::chrono::steady_clock::now() < until && !launcher.poll()) {
    std::this_thread::sleep_for(20ms);
  }
  ASSERT_EQ(test::run_processes(run_dir).size(), 5u) << test::slurp(dir.path() / "train.out");
  // Training, not just starting: shard 0 reports its inserts.
  const fs::path shard_metrics = fs::path(run_dir) / "replay-0.csv";
  while (test::read_csv(shard_metrics).size() < 2 && std::chrono::steady_clock::now() < until) {
    std::this_thread::sleep_for(20ms);
  }
  ASSERT_GE(test::read_csv(shard_metrics).size(), 2u) << test::slurp(dir.path() / "train.out");

  launcher.signal(SIGKILL);
  ASSERT_TRUE(launcher.wait_for(5s));
  EXPECT_EQ(describe_exit(*launcher.wait_status()), "killed by signal Killed");
  const auto deadline = std::chrono::steady_clock::now() + 5s;
  auto left = test::run_processes(run_dir);
  while (!left.empty() && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(20ms);
    left = test::run_processes(run_dir);
  }
  for (const auto& p : left) ADD_FAILURE() << p.program << " (pid " << p.pid << ") outlived its launcher by 5 s";
}

}  // namespace
}  // namespace polyak
