// Where `polyak train` puts its processes: inside the CPUs it may use (taskset, --cpus), and
// with two runs side by side, each learner on a core of its own.
#include <gtest/gtest.h>
#include <stdlib.h>
#include <sys/wait.h>

#include <chrono>
#include <fstream>
#include <map>
#include <set>
#include <string>
#include <thread>

#include "common/affinity.h"
#include "common/subprocess.h"
#include "tests/support/fake_run.h"
#include "tests/support/files.h"
#include "tests/support/run_processes.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using namespace std::chrono_literals;

class CpuPlacementTest : public ::testing::Test {
 protected:
  // A Pendulum run of a few seconds: 1 actor, 1 shard, 16-16 networks.
  fs::path write_config(const std::string& name) const {
    const fs::path path = dir_.path() / (name + ".toml");
    std::ofstream(path) << "[run]\nname = \"" << name << "\"\nenv = \"Pendulum-v1\"\ntotal_env_steps = 3000\n"
                        << "runs_dir = \"" << (dir_.path() / "runs").string() << "\"\n"
                        << "[topology]\nactors = 1\nshards = 1\n"
                        << "[actor]\nrandom_steps = 500\n[replay]\nmin_size = 500\n"
                        << "[learner]\nhidden = [16, 16]\n[eval]\nevery_env_steps = 3000\nepisodes = 1\n";
    return path;
  }
  std::string run_dir(const std::string& name) const { return (dir_.path() / "runs" / name).string(); }

  // Starts `polyak train CONFIG --quiet`, behind `prefix` (e.g. taskset -c 1).
  Subprocess start(const std::string& name, std::vector<std::string> prefix = {}) const {
    Subprocess::Options o;
    o.argv = std::move(prefix);
    for (const std::string& arg : {std::string(POLYAK_BIN_DIR) + "/polyak", std::string("train"),
                                   write_config(name).string(), std::string("--quiet")}) {
      o.argv.push_back(arg);
    }
    o.log_path = (dir_.path() / (name + ".out")).string();
    return Subprocess(std::move(o));
  }
  std::string output(const std::string& name) const { return test::slurp(dir_.path() / (name + ".out")); }

  // Polls the runs' processes until every launcher has exited (at most 100 s) and returns
  // their exit statuses; `seen` is called with every process found meanwhile.
  template <typename Seen>
  std::vector<int> watch(std::vector<Subprocess*> launchers, const std::vector<std::string>& names, Seen seen) {
    const auto until = std::chrono::steady_clock::now() + 100s;
    auto all_done = [&] {
      bool done = true;
      for (auto* l : launchers) done = l->poll() && done;
      return done;
    };
    while (!all_done() && std::chrono::steady_clock::now() < until) {
      for (const auto& name : names) {
        for (const auto& p : test::run_processes(run_dir(name))) seen(name, p);
      }
      std::this_thread::sleep_for(10ms);
    }
    std::vector<int> codes;
    for (auto* l : launchers) {
      l->stop(std::chrono::seconds(10));  // if still running past the deadline
      const int status = l->wait_status().value_or(-1);
      codes.push_back(WIFEXITED(status) ? WEXITSTATUS(status) : -1);
    }
    return codes;
  }

  TempDir dir_;
  TempDir locks_;  // a private lock directory: other runs on this machine change nothing here
  void SetUp() override { ::setenv("POLYAK_CPU_LOCK_DIR", locks_.path().c_str(), 1); }
  void TearDown() override { ::unsetenv("POLYAK_CPU_LOCK_DIR"); }
};

TEST_F(CpuPlacementTest, UnderTasksetOfOneCpuNothingRunsOnAnotherCpu) {
  const auto allowed = allowed_cpus();
  if (allowed.size() < 2) GTEST_SKIP() << "needs 2 CPUs";
  const std::string only = std::to_string(allowed.back());
  auto launcher = start("taskset", {"/usr/bin/taskset", "-c", only});
  std::map<std::string, std::set<std::string>> cpus;  // program -> Cpus_allowed_list of its threads
  std::string learner_cpu;
  const auto codes = watch({&launcher}, {"taskset"}, [&](const std::string&, const test::RunProcess& p) {
    for (const auto& list : p.thread_cpus()) cpus[p.program].insert(list);
    if (p.program == "polyak-learner") learner_cpu = p.flag("--cpu");
  });
  ASSERT_EQ(codes[0], 0) << output("taskset");
  EXPECT_EQ(learner_cpu, "-1");  // one CPU: the learner has no core to itself
  ASSERT_EQ(cpus.size(), 3u) << "saw the learner, the actor and the shard";
  for (const auto& [program, lists] : cpus) {
    EXPECT_EQ(lists, std::set<std::string>{only}) << program << " has a thread allowed elsewhere";
  }
}

TEST_F(CpuPlacementTest, TwoRunsStartedTogetherPutTheirLearnersOnDifferentCpus) {
  if (allowed_cpus().size() < 2) GTEST_SKIP() << "needs 2 CPUs";
  auto first = start("first");
  auto second = start("second");
  std::map<std::string, std::string> learner_cpu;
  const auto codes = watch({&first, &second}, {"first", "second"}, [&](const std::string& name, const test::RunProcess& p) {
    if (p.program == "polyak-learner") learner_cpu[name] = p.flag("--cpu");
  });
  EXPECT_EQ(codes[0], 0) << output("first");
  EXPECT_EQ(codes[1], 0) << output("second");
  EXPECT_NE(output("first").find("final eval return"), std::string::npos) << output("first");
  ASSERT_EQ(learner_cpu.size(), 2u);
  EXPECT_NE(learner_cpu["first"], learner_cpu["second"]);
  for (const auto& [name, cpu] : learner_cpu) EXPECT_NE(cpu, "-1") << name;
}

TEST_F(CpuPlacementTest, CpusOutsideTheAllowedSetAreAUsageErrorNamingTheSet) {
  const auto out = test::run_polyak("train " + write_config("outside").string() + " --cpus 1000-1001");
  EXPECT_EQ(out.status, 2) << out.text;
  EXPECT_NE(out.text.find("polyak train: --cpus 1000-1001: CPU 1000 is not one this process may run on (" +
                          format_cpu_list(allowed_cpus()) + ")"),
            std::string::npos)
      << out.text;
  EXPECT_FALSE(fs::exists(run_dir("outside")));  // refused before anything was made
}

TEST_F(CpuPlacementTest, AnExplicitCpuListIsWhereTheRunGoes) {
  const auto allowed = allowed_cpus();
  if (allowed.size() < 2) GTEST_SKIP() << "needs 2 CPUs";
  const std::string only = std::to_string(allowed.front());
  Subprocess::Options o;
  o.argv = {std::string(POLYAK_BIN_DIR) + "/polyak", "train", write_config("listed").string(), "--quiet", "--cpus", only};
  o.log_path = (dir_.path() / "listed.out").string();
  Subprocess launcher(std::move(o));
  std::set<std::string> lists;
  const auto codes = watch({&launcher}, {"listed"}, [&](const std::string&, const test::RunProcess& p) {
    for (const auto& list : p.thread_cpus()) lists.insert(list);
  });
  ASSERT_EQ(codes[0], 0) << output("listed");
  EXPECT_EQ(lists, std::set<std::string>{only});
}

}  // namespace
}  // namespace polyak
