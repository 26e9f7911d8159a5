// Subprocess: exit statuses in words, no child outlives its owner (destructor) or its parent
// process (PR_SET_PDEATHSIG), logs, pipes, pinning, and start failures as exceptions.
#include "common/subprocess.h"

#include <fcntl.h>
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/prctl.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cerrno>
#include <chrono>
#include <fstream>
#include <string>
#include <system_error>
#include <thread>

#include "tests/support/files.h"

namespace polyak {
namespace {

using namespace std::chrono_literals;

Subprocess shell(const std::string& script) {
  Subprocess::Options o;
  o.argv = {"/bin/sh", "-c", script};
  return Subprocess(std::move(o));
}

// True once `pid` is no process of ours any more (waitpid: ECHILD) within `deadline`.
bool gone_within(pid_t pid, std::chrono::milliseconds deadline) {
  const auto until = std::chrono::steady_clock::now() + deadline;
  while (std::chrono::steady_clock::now() < until) {
    if (::waitpid(pid, nullptr, WNOHANG) < 0 && errno == ECHILD && ::kill(pid, 0) != 0) return true;
    std::this_thread::sleep_for(5ms);
  }
  return false;
}

TEST(SubprocessTest, DescribesExitCodesAndSignals) {
  auto exits = shell("exit 3");
  ASSERT_TRUE(exits.wait_for(5s));
  EXPECT_EQ(describe_exit(*exits.wait_status()), "exit code 3");
  auto killed = shell("kill -KILL $$");
  ASSERT_TRUE(killed.wait_for(5s));
  EXPECT_EQ(describe_exit(*killed.wait_status()), "killed by signal Killed");
}

TEST(SubprocessTest, PollDoesNotBlockWhileTheChildRuns) {
  auto child = shell("sleep 60");
  const auto start = std::chrono::steady_clock::now();
  EXPECT_FALSE(child.poll());
  EXPECT_TRUE(child.running());
  EXPECT_LT(std::chrono::steady_clock::now() - start, 100ms);
  EXPECT_FALSE(child.wait_status());  // no status while it runs
}

TEST(SubprocessTest, TheChildLeadsAProcessGroupOfItsOwn) {
  auto child = shell("sleep 60");
  EXPECT_EQ(::getpgid(child.pid()), child.pid());
}

TEST(SubprocessTest, TheDestructorKillsAndReapsARunningChild) {
  pid_t pid = -1;
  const auto start = std::chrono::steady_clock::now();
  {
    auto child = shell("trap '' TERM; sleep 60");  // ignores SIGTERM: needs the SIGKILL
    pid = child.pid();
    std::this_thread::sleep_for(50ms);  // the trap is set
  }
  EXPECT_LT(std::chrono::steady_clock::now() - start, 5s);  // grace of 1 s, then SIGKILL
  EXPECT_EQ(::waitpid(pid, nullptr, WNOHANG), -1);          // already reaped
  EXPECT_EQ(errno, ECHILD);
}

TEST(SubprocessTest, MovingHandsTheChildOverAndAssigningStopsTheOldOne) {
  auto first = shell("sleep 60");
  const pid_t pid = first.pid();
  Subprocess owner(std::move(first));
  EXPECT_EQ(first.pid(), -1);  // moved from: owns nothing
  EXPECT_EQ(owner.pid(), pid);
  EXPECT_TRUE(owner.running());
  owner = shell("sleep 60");  // the first child is stopped and reaped
  EXPECT_TRUE(gone_within(pid, 5s));
  EXPECT_NE(owner.pid(), pid);
}

TEST(SubprocessTest, AChildDiesWhenItsParentIsSigkilled) {
  // The orphaned grandchild is reparented to this test process, which can then reap it
  // and see how it died.
  ASSERT_EQ(::prctl(PR_SET_CHILD_SUBREAPER, 1), 0);
  int fds[2];
  ASSERT_EQ(::pipe2(fds, O_CLOEXEC), 0);
  const pid_t middle = ::fork();
  ASSERT_GE(middle, 0);
  if (middle == 0) {
    ::close(fds[0]);
    // sleep itself, not sh -c: PR_SET_PDEATHSIG covers the child, not processes it forks.
    Subprocess::Options o;
    o.argv = {"/bin/sleep", "60"};
    Subprocess grandchild(std::move(o));
    const pid_t pid = grandchild.pid();
    if (::write(fds[1], &pid, sizeof pid) != sizeof pid) ::_exit(1);
    ::pause();  // until SIGKILLed: the grandchild's destructor never runs
    ::_exit(0);
  }
  ::close(fds[1]);
  pid_t grandchild = -1;
  ASSERT_EQ(::read(fds[0], &grandchild, sizeof grandchild), ssize_t(sizeof grandchild));
  ::close(fds[0]);
  ASSERT_EQ(::kill(middle, SIGKILL), 0);
  ASSERT_EQ(::waitpid(middle, nullptr, 0), middle);

  int status = 0;
  pid_t reaped = 0;
  for (int i = 0; i < 500 && reaped == 0; ++i) {  // 5 s at most
    reaped = ::waitpid(grandchild, &status, WNOHANG);
    if (reaped == 0) std::this_thread::sleep_for(10ms);
  }
  ASSERT_EQ(reaped, grandchild) << "sleep 60 outlived its parent";
  EXPECT_TRUE(WIFSIGNALED(status) && WTERMSIG(status) == SIGKILL) << describe_exit(status);
}

TEST(SubprocessTest, StdoutAndStderrAreAppendedToTheLog) {
  TempDir dir;
  const std::string log = (dir.path() / "child.log").string();
  std::ofstream(log) << "before\n";
  Subprocess::Options o;
  o.argv = {"/bin/sh", "-c", "echo out; echo err >&2"};
  o.log_path = log;
  Subprocess child(std::move(o));
  ASSERT_TRUE(child.wait_for(5s));
  EXPECT_EQ(test::slurp(log), "before\nout\nerr\n");
}

TEST(SubprocessTest, PipesCarryStdinAndStdout) {
  Subprocess::Options o;
  o.argv = {"/bin/cat"};
  o.pipe_stdin = true;
  o.pipe_stdout = true;
  Subprocess cat(std::move(o));
  ASSERT_EQ(::write(cat.stdin_fd(), "hello\n", 6), 6);
  cat.close_stdin();  // end of input: cat exits after echoing
  char buf[16] = {};
  EXPECT_EQ(::read(cat.stdout_fd(), buf, sizeof buf), 6);
  EXPECT_EQ(std::string(buf), "hello\n");
  ASSERT_TRUE(cat.wait_for(5s));
  EXPECT_EQ(describe_exit(*cat.wait_status()), "exit code 0");
}

TEST(SubprocessTest, TheChildIsPinnedToTheGivenCpus) {
  cpu_set_t mine;
  ASSERT_EQ(::sched_getaffinity(0, sizeof mine, &mine), 0);
  int cpu = 0;
  while (!CPU_ISSET(cpu, &mine)) ++cpu;
  Subprocess::Options o;
  o.argv = {"/bin/sleep", "60"};
  o.cpus = {cpu};
  Subprocess child(std::move(o));
  const std::string status = test::slurp("/proc/" + std::to_string(child.pid()) + "/status");
  EXPECT_NE(status.find("Cpus_allowed_list:\t" + std::to_string(cpu) + "\n"), std::string::npos) << status;
}

TEST(SubprocessTest, AProgramThatCannotStartIsAnExceptionNamingIt) {
  Subprocess::Options missing;
  missing.argv = {"polyak-no-such-program"};
  missing.find_on_path = true;
  try {
    Subprocess child(std::move(missing));
    FAIL() << "started a program that does not exist";
  } catch (const std::system_error& e) {
    EXPECT_EQ(e.code().value(), ENOENT);
    EXPECT_NE(std::string(e.what()).find("polyak-no-such-program"), std::string::npos) << e.what();
  }
  TempDir dir;
  const std::string data = (dir.path() / "data.txt").string();
  std::ofstream(data) << "not a program\n";  // mode 0644
  Subprocess::Options not_executable;
  not_executable.argv = {data};
  try {
    Subprocess child(std::move(not_executable));
    FAIL() << "exec'd a file that is not executable";
  } catch (const std::system_error& e) {
    EXPECT_EQ(e.code().value(), EACCES);
    EXPECT_NE(std::string(e.what()).find("cannot start " + data + ": exec"), std::string::npos) << e.what();
  }
}

}  // namespace
}  // namespace polyak
