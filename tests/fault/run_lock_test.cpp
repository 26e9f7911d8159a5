// One run, one owner (deploy/run_lock.h): a second `polyak train` on a live run's directory
// is refused naming the launcher that holds it, and a resume straight after a SIGKILL of
// the launcher either finds its children gone (PR_SET_PDEATHSIG) and finishes the run, or
// is refused naming the holder; never are two learners at work on one directory.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <thread>

#include "common/subprocess.h"
#include "learner/checkpoint.h"
#include "tests/support/fake_run.h"
#include "tests/support/files.h"
#include "tests/support/learning_run.h"
#include "tests/support/run_processes.h"

namespace polyak {
namespace {
namespace fs = std::filesystem;
using ::testing::HasSubstr;
using namespace std::chrono_literals;

class RunLockFaultTest : public ::testing::Test {
 protected:
  RunLockFaultTest() : scratch_("run-lock-fault") {}

  // A Pendulum run that learns in 8000 steps (tests/support/learning_run.h), with a
  // checkpoint every 100 updates.
  fs::path write_config(int64_t total_env_steps) const {
    const fs::path config = scratch_.path() / "run.toml";
    auto run = test::learning_pendulum("owned", scratch_.path() / "runs", total_env_steps);
    run["learner"]["checkpoint_every"] = "100";
    run.write(config);
    return config;
  }
  std::string run_dir() const { return (scratch_.path() / "runs" / "owned").string(); }

  Subprocess start(const std::vector<std::string>& arguments, const std::string& log) const {
    Subprocess::Options o;
    o.argv = {std::string(POLYAK_BIN_DIR) + "/polyak", "train", "--quiet"};
    o.argv.insert(o.argv.end(), arguments.begin(), arguments.end());
    o.log_path = (scratch_.path() / log).string();
    return Subprocess(std::move(o));
  }

  // Until the learner has written its first checkpoint (or 20 s, or the launcher ended).
  bool wait_for_checkpoint(Subprocess& launcher) const {
    const auto until = std::chrono::steady_clock::now() + 20s;
    while (learner::newest_checkpoint(run_dir()).empty() && std::chrono::steady_clock::now() < until && !launcher.poll()) {
      std::this_thread::sleep_for(50ms);
    }
    return !learner::newest_checkpoint(run_dir()).empty();
  }

  size_t learners() const {
    size_t n = 0;
    for (const auto& p : test::run_processes(run_dir())) n += p.program == "polyak-learner";
    return n;
  }

  test::ScratchDir scratch_;
};

TEST_F(RunLockFaultTest, ASecondLauncherOnALiveRunIsRefusedNamingTheHolder) {
  const fs::path config = write_config(200000);
  Subprocess first = start({config.string()}, "first.out");
  ASSERT_TRUE(wait_for_checkpoint(first)) << test::slurp(scratch_.path() / "first.out");
  const std::string holder = "pid " + std::to_string(first.pid());

  const auto resume = test::run_polyak("train --quiet --resume " + run_dir());
  EXPECT_EQ(resume.status, 2) << resume.text;
  EXPECT_THAT(resume.text, HasSubstr("in use by polyak train " + holder));
  const auto again = test::run_polyak("train --quiet " + config.string());  // the same run.name
  EXPECT_EQ(again.status, 2) << again.text;
  EXPECT_THAT(again.text, HasSubstr("in use by polyak train " + holder));
  EXPECT_EQ(learners(), 1u);

  first.signal(SIGTERM);
  EXPECT_TRUE(first.wait_for(15s));
}

// The launcher's children die with it (PR_SET_PDEATHSIG); until the last of them has gone
// they hold the run's lock, and a resume in that moment is refused naming the dead launcher.
// Then a resume finishes the run, which learns: its final evaluation is >= -200.
TEST_F(RunLockFaultTest, AResumeAfterASigkilledLauncherFinishesTheRunAndNeverRunsTwoLearners) {
  Subprocess first = start({write_config(8000).string()}, "first.out");
  ASSERT_TRUE(wait_for_checkpoint(first)) << test::slurp(scratch_.path() / "first.out");
  const pid_t killed = first.pid();
  first.signal(SIGKILL);
  ASSERT_TRUE(first.wait_for(5s));

  size_t most = 0;
  std::string out;
  int status = -1;
  for (int attempt = 0; attempt < 2; ++attempt) {
    const std::string log = "resume-" + std::to_string(attempt) + ".out";
    Subprocess resume = start({"--resume", run_dir()}, log);
    const auto deadline = std::chrono::steady_clock::now() + 60s;
    while (!resume.poll() && std::chrono::steady_clock::now() < deadline) {
      most = std::max(most, learners());
      std::this_thread::sleep_for(20ms);
    }
    ASSERT_FALSE(resume.running()) << "the resume did not end within 60 s:\n" << test::slurp(scratch_.path() / log);
    out = test::slurp(scratch_.path() / log);
    status = WEXITSTATUS(*resume.wait_status());
    if (status != 2) break;
    // Refused while the first run's children still lived: it must say whose lock it was.
    EXPECT_THAT(out, HasSubstr("pid " + std::to_string(killed)));
    const auto gone = std::chrono::steady_clock::now() + 10s;
    while (learners() > 0 && std::chrono::steady_clock::now() < gone) std::this_thread::sleep_for(20ms);
    ASSERT_EQ(learners(), 0u) << "the killed launcher's learner outlived it by 10 s";
  }
  EXPECT_LE(most, 1u);
  ASSERT_EQ(status, 0) << out;
  std::printf("resumed run: final evaluation %.1f (10 episodes)\n", test::final_eval_return(out));
  EXPECT_GE(test::final_eval_return(out), -200.0) << out;
  // The curve of the resumed run never goes backwards.
  const auto eval = test::read_csv(fs::path(run_dir()) / "eval.csv");
  ASSERT_GE(eval.size(), 2u);
  for (size_t r = 2; r < eval.size(); ++r) EXPECT_GE(std::stod(eval[r][0]), std::stod(eval[r - 1][0])) << "row " << r;
}

}  // namespace
}  // namespace polyak
