// Supervisor: today's restart rules, the shutdown order, and no child left behind. The
// children are small shell scripts standing in for learner, actors and shards.
#include "deploy/supervisor.h"

#include <gtest/gtest.h>
#include <signal.h>

#include <chrono>
#include <fstream>
#include <string>
#include <thread>
#include <vector>

#include "common/clock.h"
#include "tests/support/files.h"

namespace polyak::deploy {
namespace {

class SupervisorTest : public ::testing::Test {
 protected:
  ChildSpec child(const std::string& role, const std::string& script, int restart_limit = 0) const {
    return {{role, {"/bin/sh", "-c", script}, {}}, log(role), restart_limit, "", {}};
  }
  std::string log(const std::string& role) const { return (dir_.path() / (role + ".log")).string(); }
  std::string file(const std::string& name) const { return (dir_.path() / name).string(); }

  // Checks until the state is no longer kRunning, for at most `deadline_s`.
  Supervisor::State run(Supervisor& s, double deadline_s = 10) {
    const double until = now_seconds() + deadline_s;
    auto state = s.check(now_seconds());
    while (state == Supervisor::State::kRunning && now_seconds() < until) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      state = s.check(now_seconds());
    }
    return state;
  }

  TempDir dir_;
  std::vector<std::string> said_;
  ShutdownTimeouts quick_{5, 0.05, 2, 2};
};

TEST_F(SupervisorTest, AChildKilledBySignalIsRestartedUpToItsLimitThenTheRunFails) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  s.start_learner(child("learner", "exec sleep 60"));
  s.start(child("actor-0", "kill -KILL $$", 2));
  EXPECT_EQ(run(s), Supervisor::State::kFailed);
  ASSERT_EQ(said_.size(), 2u);
  EXPECT_EQ(said_[0], "polyak train: actor-0 died (killed by signal Killed); restarting it (1 of 2, in 0.25 s)");
  EXPECT_EQ(said_[1], "polyak train: actor-0 died (killed by signal Killed); restarting it (2 of 2, in 0.50 s)");
  EXPECT_EQ(s.failure(), "actor-0 failed (killed by signal Killed); restarted 2 times already; see " + log("actor-0"));
  s.shutdown(false);
}

TEST_F(SupervisorTest, AnExitCodeOtherThanOneCountsAsADeathAndTheNoteIsAppended) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  auto learner = child("learner", "exit 3", 1);
  learner.restart_note = ", from its last checkpoint";
  s.start_learner(learner);
  EXPECT_EQ(run(s), Supervisor::State::kFailed);
  ASSERT_EQ(said_.size(), 1u);
  EXPECT_EQ(said_[0], "polyak train: learner died (exit code 3); restarting it (1 of 1, in 0.25 s), from its last checkpoint");
  EXPECT_EQ(s.failure(), "learner failed (exit code 3); restarted 1 times already; see " + log("learner"));
}

TEST_F(SupervisorTest, ExitCodeOneIsAVerdictAndNeverRetried) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  s.start_learner(child("learner", "exec sleep 60"));
  s.start(child("replay-0", "exit 1", 3));
  EXPECT_EQ(run(s), Supervisor::State::kFailed);
  EXPECT_TRUE(said_.empty());
  EXPECT_EQ(s.failure(), "replay-0 failed (exit code 1); see " + log("replay-0"));
  s.shutdown(false);
}

TEST_F(SupervisorTest, AVerdictNamesTheLastErrorLineOfTheChildsLog) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  s.start_learner(child("learner", "exec sleep 60"));
  // The child's stdout is its log: an info line, two errors, then exit 1 (a shard refusing
  // a corrupt journal).
  s.start(child("replay-0",
                "echo '[12:00:00.000] [replay-0] [info] starting'; "
                "echo '[12:00:00.001] [replay-0] [error] first'; "
                "echo '[12:00:00.002] [replay-0] [error] log-0000000000000001.bin: corrupt journal'; exit 1",
                3));
  EXPECT_EQ(run(s), Supervisor::State::kFailed);
  EXPECT_TRUE(said_.empty());  // not restarted
  EXPECT_EQ(s.failure(),
            "replay-0 failed (exit code 1); see " + log("replay-0") + ": log-0000000000000001.bin: corrupt journal");
  s.shutdown(false);
}

TEST_F(SupervisorTest, ALimitOfZeroNeverRestarts) {  // a shard with durability "none"
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  s.start_learner(child("learner", "exec sleep 60"));
  s.start(child("replay-0", "kill -KILL $$", 0));
  EXPECT_EQ(run(s), Supervisor::State::kFailed);
  EXPECT_TRUE(said_.empty());
  EXPECT_EQ(s.failure(), "replay-0 failed (killed by signal Killed); restarted 0 times already; see " + log("replay-0"));
  s.shutdown(false);
}

TEST_F(SupervisorTest, TheLearnersExitZeroFinishesTheRunAndOthersExitingZeroIsNoFailure) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  s.start_learner(child("learner", "sleep 0.3"));
  s.start(child("actor-0", "exit 0", 0));
  EXPECT_EQ(run(s), Supervisor::State::kFinished);
  s.shutdown(true);
  EXPECT_EQ(s.failure(), "");
}

TEST_F(SupervisorTest, ShutdownStopsTheLearnerFirstWithSigintThenTheOthersWithSigterm) {
  const std::string order = file("order");
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  s.start_learner(child("learner", "trap 'echo learner SIGINT >> " + order + "; exit 0' INT; touch " + file("l") +
                                       "; while :; do sleep 0.02; done"));
  s.start(child("actor-0", "trap 'echo actor SIGTERM >> " + order + "; exit 0' TERM; touch " + file("a") +
                               "; while :; do sleep 0.02; done"));
  for (int i = 0; i < 500 && !(std::filesystem::exists(file("l")) && std::filesystem::exists(file("a"))); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));  // both traps are set
  }
  EXPECT_EQ(s.check(now_seconds()), Supervisor::State::kRunning);
  s.shutdown(false);
  EXPECT_EQ(test::slurp(order), "learner SIGINT\nactor SIGTERM\n");
}

TEST_F(SupervisorTest, ALearnerThatIgnoresSigintIsKilledAfterItsTimeout) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, {0.3, 0.05, 2, 2});
  s.start_learner(child("learner", "trap '' INT; touch " + file("l") + "; while :; do sleep 0.02; done"));
  for (int i = 0; i < 500 && !std::filesystem::exists(file("l")); ++i) std::this_thread::sleep_for(std::chrono::milliseconds(10));
  const double start = now_seconds();
  s.shutdown(true);
  EXPECT_LT(now_seconds() - start, 5.0);
  EXPECT_EQ(s.failure(), "learner failed (killed by signal Killed); see " + log("learner"));
}

TEST_F(SupervisorTest, ADestroyedSupervisorLeavesNoChildRunning) {
  std::vector<pid_t> pids;
  {
    Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
    // Each pid is written whole, then renamed into place: the file never exists empty.
    const std::string l = file("pid-l"), a = file("pid-a");
    s.start_learner(child("learner", "echo $$ > " + l + ".tmp; mv " + l + ".tmp " + l + "; exec sleep 60"));
    s.start(child("actor-0", "trap '' TERM; echo $$ > " + a + ".tmp; mv " + a + ".tmp " + a + "; while :; do sleep 0.02; done"));
    for (int i = 0; i < 500 && !(std::filesystem::exists(file("pid-l")) && std::filesystem::exists(file("pid-a"))); ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
    }
    pids = {std::stoi(test::slurp(file("pid-l"))), std::stoi(test::slurp(file("pid-a")))};
  }  // as if an exception left train(): SIGTERM, then SIGKILL for the one that ignores it
  for (pid_t pid : pids) EXPECT_NE(::kill(pid, 0), 0) << pid << " still runs";
}


// A host that runs only actors (deploy/node.h): no learner; done once every child exited 0.
TEST_F(SupervisorTest, WithoutALearnerTheRunIsFinishedWhenEveryChildHasExitedZero) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  s.start(child("actor-0", "exit 0"));
  s.start(child("actor-1", "sleep 0.3; exit 0"));
  const double start = now_seconds();
  EXPECT_EQ(run(s), Supervisor::State::kFinished);
  EXPECT_GE(now_seconds() - start, 0.25);  // not before the second is done
  s.shutdown(true);
  EXPECT_TRUE(s.failure().empty()) << s.failure();
}

TEST_F(SupervisorTest, WithoutALearnerAnInterruptSendsSigtermToEveryChild) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  for (const std::string role : {"actor-0", "actor-1"}) {
    s.start(child(role, "trap 'echo term > " + file(role + ".sig") + "; exit 0' TERM; while :; do sleep 0.05; done"));
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(200));  // the traps are set
  s.interrupt();
  s.shutdown(false);
  for (const std::string role : {"actor-0", "actor-1"}) EXPECT_EQ(test::slurp(file(role + ".sig")), "term\n") << role;
}

// srun (a Slurm job's steps) takes one SIGINT as a request for its status: its stop signal is SIGTERM.
TEST_F(SupervisorTest, TheLearnersStopSignalIsWhatInterruptSends) {
  Supervisor s([&](const std::string& line) { said_.push_back(line); }, quick_);
  auto learner = child("serving step", "trap 'echo term > " + file("sig") + "; exit 130' TERM; trap 'echo int > " + file("sig") +
                                           "; exit 130' INT; while :; do sleep 0.05; done");
  learner.stop_signal = SIGTERM;
  s.start_learner(learner);
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  s.interrupt();
  s.shutdown(false);
  EXPECT_EQ(test::slurp(file("sig")), "term\n");
}

}  // namespace
}  // namespace polyak::deploy
