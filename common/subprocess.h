// Subprocess: the one way Polyak starts another program (the launcher's roles, `rollout
// --policy-cmd`'s controller, `plot`'s gnuplot).
//
// fork + exec of an argv (no shell: argv[0] is the program's path; `find_on_path` looks a
// bare name up on PATH before the fork). Between fork and exec the child makes only
// async-signal-safe calls, on data prepared before the fork: it becomes the leader of a
// process group of its own, asks the kernel for SIGKILL when its parent dies
// (PR_SET_PDEATHSIG; then checks getppid(), so a parent that died before that call is
// noticed too), resets SIGPIPE/SIGINT/SIGTERM to their defaults and unblocks every signal,
// optionally pins itself to CPUs, redirects stdout and stderr (appended to a log file) or
// stdin and stdout (pipes back to this process), keeps the listed file descriptors open, and
// execs. A failure before or at exec is reported back through a close-on-exec pipe: the
// constructor throws std::system_error naming the program and the step, so a program that
// cannot start is an error here, not a mysterious exit code 127 later.
//
// PR_SET_PDEATHSIG fires when the *thread* that forked exits: start children from a thread
// that outlives them (main(), normally). It covers the child itself, not processes the
// child forks (`sh -c` running a pipeline): stop() and the destructor reach those through
// the process group, a SIGKILL of this process does not.
//
// The object owns the child: movable, not copyable. Its destructor closes the pipes and, if
// the child still runs, stops it (SIGTERM to its group, a grace of one second, SIGKILL) and
// reaps it, so an exception anywhere never leaves a child behind.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <optional>
#include <string>
#include <vector>

namespace polyak {

class Subprocess {
 public:
  struct Options {
    std::vector<std::string> argv;  // argv[0]: the program (a path, or a name with find_on_path)
    bool find_on_path = false;      // look argv[0] up on PATH (in the parent, before the fork)
    std::string log_path;           // if set: stdout and stderr appended here (created 0644)
    bool pipe_stdin = false;        // stdin from a pipe: write to stdin_fd()
    bool pipe_stdout = false;       // stdout to a pipe: read from stdout_fd()
    std::vector<int> cpus;          // if set: the child pins itself to these (never fails for it)
    std::vector<int> keep_fds;      // file descriptors of this process the child keeps across exec
  };

  // Starts the child. Blocks until it has exec'd (or failed to). Throws std::system_error
  // (ENOENT when the program is not found) with the program's name and the failed step.
  explicit Subprocess(Options options);
  Subprocess() = default;  // no child
  ~Subprocess();
  Subprocess(Subprocess&& other) noexcept;
  Subprocess& operator=(Subprocess&& other) noexcept;  // stops and reaps the child it held
  Subprocess(const Subprocess&) = delete;
  Subprocess& operator=(const Subprocess&) = delete;

  // The child's pid (and process group id); stays readable after it was reaped. -1: none.
  pid_t pid() const { return pid_; }
  // Reaps without blocking (waitpid WNOHANG): true once the child has exited.
  bool poll();
  // Blocks until the child exits; its waitpid status (nothing if someone else reaped it).
  std::optional<int> wait();
  // Waits up to `timeout` for the exit: true once reaped.
  bool wait_for(std::chrono::milliseconds timeout);
  // The waitpid status once reaped; nothing while it runs, or if someone else reaped it.
  std::optional<int> wait_status() const { return status_; }
  bool running() const { return pid_ > 0 && !reaped_; }

  // Sends `sig` to the child, or to its whole process group; nothing once it was reaped
  // (its pid may belong to another process by then).
  void signal(int sig) const;
  void signal_group(int sig) const;
  // SIGTERM to the group, up to `grace` for the exit, then SIGKILL to the group and reaps.
  // Blocks up to grace + 10 s (a process in uninterruptible sleep may outlast even SIGKILL:
  // then it is left as it is).
  void stop(std::chrono::milliseconds grace);

  int stdin_fd() const { return stdin_; }    // -1 unless pipe_stdin (and until close_stdin)
  int stdout_fd() const { return stdout_; }  // -1 unless pipe_stdout (and until close_stdout)
  void close_stdin();
  void close_stdout();

 private:
  void release() noexcept;  // closes the pipes, stops and reaps a running child

  std::string program_;
  pid_t pid_ = -1;
  bool reaped_ = false;
  std::optional<int> status_;
  int stdin_ = -1;
  int stdout_ = -1;
};

// "exit code 3", "killed by signal Killed": a waitpid status in words.
std::string describe_exit(int status);

// The full path of an executable `name` on PATH, or "" (a name with a '/' is returned as is).
std::string find_program(const std::string& name);

}  // namespace polyak
