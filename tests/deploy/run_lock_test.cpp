// RunLock: one owner per run directory. Refused while the holder lives (naming its pid),
// taken over once the kernel has released it, and waited for briefly when the pid that
// took it is gone but the processes sharing it are still exiting.
#include "deploy/run_lock.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <fcntl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <fstream>

#include "common/config.h"
#include "tests/support/fake_run.h"

namespace polyak::deploy {
namespace {
namespace fs = std::filesystem;
using ::testing::AllOf;
using ::testing::HasSubstr;
using namespace std::chrono_literals;

std::string refusal(const fs::path& dir, std::chrono::milliseconds settle = 0ms) {
  try {
    RunLock::acquire(dir, settle);
  } catch (const ConfigError& e) {
    return e.what();
  }
  return "";
}

// A pid that no process has any more: a child that exited and was reaped.
pid_t dead_pid() {
  const pid_t pid = fork();
  if (pid == 0) _exit(0);
  waitpid(pid, nullptr, 0);
  return pid;
}

TEST(RunLockTest, TheHolderWritesItsPidAndASecondOwnerIsRefusedNamingIt) {
  test::ScratchDir dir("run-lock-held");
  const RunLock held = RunLock::acquire(dir.path());
  EXPECT_EQ(RunLock::recorded_holder(dir.path()), getpid());
  // flock conflicts between two opens even in one process: the second is another owner.
  const std::string e = refusal(dir.path());
  EXPECT_THAT(e, AllOf(HasSubstr("in use by polyak train pid " + std::to_string(getpid())), HasSubstr(dir.path().string())));
}

TEST(RunLockTest, ALockItsHolderReleasedIsTakenOverSilently) {
  test::ScratchDir dir("run-lock-free");
  { const RunLock first = RunLock::acquire(dir.path()); }
  std::ofstream(dir.path() / "lock") << dead_pid() << "\n";  // what a killed launcher leaves
  const RunLock second = RunLock::acquire(dir.path());
  EXPECT_EQ(RunLock::recorded_holder(dir.path()), getpid());
}

// The pid in the file is gone but its lock is still held (by its children, still exiting):
// waited for up to the settle time, then refused naming that pid.
TEST(RunLockTest, ALockStillHeldForAGoneLauncherIsWaitedForThenRefused) {
  test::ScratchDir dir("run-lock-orphans");
  const RunLock survivors = RunLock::acquire(dir.path());
  const pid_t gone = dead_pid();
  std::ofstream(dir.path() / "lock") << gone << "\n";
  const auto start = std::chrono::steady_clock::now();
  const std::string e = refusal(dir.path(), 300ms);
  EXPECT_GE(std::chrono::steady_clock::now() - start, 300ms);
  EXPECT_THAT(e, AllOf(HasSubstr("pid " + std::to_string(gone)), HasSubstr("which is gone")));
}

TEST(RunLockTest, TheDescriptorIsCloseOnExecSoOnlyChildrenGivenItShareTheLock) {
  test::ScratchDir dir("run-lock-cloexec");
  const RunLock held = RunLock::acquire(dir.path());
  EXPECT_NE(fcntl(held.fd(), F_GETFD) & FD_CLOEXEC, 0);
}

}  // namespace
}  // namespace polyak::deploy
