#include "deploy/run_lock.h"

#include <fcntl.h>
#include <signal.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <fstream>
#include <iterator>
#include <string>
#include <system_error>
#include <thread>

#include "common/config.h"

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

// A process that exists and is not a zombie (a launcher killed by SIGKILL stays a zombie
// until its parent reaps it, but no longer runs anything).
bool alive(pid_t pid) {
  if (pid <= 0 || (::kill(pid, 0) != 0 && errno != EPERM)) return false;
  std::ifstream stat("/proc/" + std::to_string(pid) + "/stat");
  std::string text((std::istreambuf_iterator<char>(stat)), std::istreambuf_iterator<char>());
  const auto paren = text.rfind(')');  // the command name may hold spaces and parentheses
  return paren == std::string::npos || paren + 2 >= text.size() || text[paren + 2] != 'Z';
}

bool try_flock(int fd, const fs::path& path) {
  if (::flock(fd, LOCK_EX | LOCK_NB) == 0) return true;
  if (errno == EWOULDBLOCK) return false;
  throw std::system_error(errno, std::generic_category(), "cannot lock " + path.string());
}

}  // namespace

pid_t RunLock::recorded_holder(const fs::path& run_dir) {
  // The holder writes its pid just after taking the lock: give it a moment to do so.
  for (int attempt = 0; attempt < 20; ++attempt) {
    std::ifstream in(run_dir / "lock");
    long pid = -1;
    if (in >> pid && pid > 0) return pid_t(pid);
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  return -1;
}

RunLock RunLock::acquire(const fs::path& run_dir, std::chrono::milliseconds settle) {
  const fs::path path = run_dir / "lock";
  // Mode 0600: another user who could open it could flock it and keep every --resume out.
  const int fd = ::open(path.c_str(), O_RDWR | O_CREAT | O_CLOEXEC | O_NOFOLLOW, 0600);
  if (fd < 0) throw std::system_error(errno, std::generic_category(), "cannot open the run lock " + path.string());
  RunLock lock(fd);  // closes fd on every throw below
  if (::fchmod(fd, 0600) != 0) {
    throw std::system_error(errno, std::generic_category(), "cannot make the run lock " + path.string() + " private");
  }
  const auto deadline = std::chrono::steady_clock::now() + settle;
  while (!try_flock(fd, path)) {
    const pid_t holder = recorded_holder(run_dir);
    const std::string who = holder > 0 ? "pid " + std::to_string(holder) : "a process that wrote no pid";
    if (holder > 0 && alive(holder)) {
      throw ConfigError("run directory " + run_dir.string() + " is in use by polyak train " + who + " (it holds " +
                        path.string() + "); wait for that run to end or stop it, or choose another run.name");
    }
    if (std::chrono::steady_clock::now() >= deadline) {
      throw ConfigError("run directory " + run_dir.string() + " is still locked (" + path.string() + ") by the processes of " +
                        "polyak train " + who + ", which is gone; stop what is left of that run (its polyak-learner, " +
                        "polyak-actor and polyak-replay processes) and try again");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const std::string text = std::to_string(::getpid()) + "\n";
  if (::ftruncate(fd, 0) != 0 || ::pwrite(fd, text.data(), text.size(), 0) != ssize_t(text.size())) {
    throw std::system_error(errno, std::generic_category(), "cannot write this launcher's pid to " + path.string());
  }
  return lock;
}

RunLock::~RunLock() {
  if (fd_ >= 0) ::close(fd_);
}

}  // namespace polyak::deploy
