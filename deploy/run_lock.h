// RunLock: one run directory, one owner. `polyak train` holds an exclusive flock on
// RUN_DIR/lock for the whole run, taken before it writes anything else there, with its pid
// written in the file for whoever is refused. The descriptor is close-on-exec; the launcher
// passes it to every role it starts (Subprocess keep_fds), so the kernel releases the lock
// only when the launcher and all its children are gone, however they die: a second
// launcher can never start a second learner beside a first one's survivors, and a lock
// left by a run that has ended is simply taken over (no stale lock files to clean).
#pragma once

#include <sys/types.h>

#include <chrono>
#include <filesystem>

namespace polyak::deploy {

class RunLock {
 public:
  // Takes the lock on run_dir/lock (the directory must exist), then writes this pid in it.
  // When another holder has it: if the pid it wrote is still alive, throws ConfigError
  // naming that pid at once; if that pid is gone (its children are still exiting, e.g.
  // just after a SIGKILL of their launcher), waits up to `settle` for them before throwing
  // ConfigError naming the dead launcher's pid. Throws std::system_error (with the errno)
  // when the file cannot be opened or locked.
  static RunLock acquire(const std::filesystem::path& run_dir,
                         std::chrono::milliseconds settle = std::chrono::milliseconds(3000));

  ~RunLock();
  RunLock(RunLock&& other) noexcept : fd_(other.fd_) { other.fd_ = -1; }
  RunLock& operator=(RunLock&&) = delete;
  RunLock(const RunLock&) = delete;
  RunLock& operator=(const RunLock&) = delete;

  // The locked descriptor, for the children that share the lock.
  int fd() const { return fd_; }

  // The pid written in run_dir/lock (-1 if none can be read), whoever holds it now.
  static pid_t recorded_holder(const std::filesystem::path& run_dir);

 private:
  explicit RunLock(int fd) : fd_(fd) {}
  int fd_ = -1;
};

}  // namespace polyak::deploy
