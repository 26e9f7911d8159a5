// Policies for `polyak rollout` that need no trained network: replaying a file of actions,
// uniform random actions, and an external controller process.
#pragma once

#include <sys/types.h>

#include <chrono>
#include <cstddef>
#include <istream>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "actor/envs/env.h"
#include "common/policy.h"
#include "common/rng.h"
#include "common/subprocess.h"

namespace polyak {

// Replays actions from a CSV file such as tests/data/Pendulum-v1_actions.csv: a header row
// (e.g. `action_0`), then one row of action_dim comma-separated numbers per step. The rows
// are used in order across all episodes (the file is not restarted per episode). The whole
// file is read and checked by the constructor, which throws std::runtime_error naming the
// file and line of a wrong column count or a value that is not a number; act() throws
// std::runtime_error when the file has run out.
class ActionsFilePolicy final : public Policy {
 public:
  ActionsFilePolicy(const std::string& path, int action_dim);
  // `source` names the stream in error messages.
  ActionsFilePolicy(std::istream& in, int action_dim, std::string source);

  void act(std::span<const float> obs, std::span<float> action) override;

  std::size_t actions_total() const { return actions_.size() / action_dim_; }
  std::size_t actions_used() const { return next_; }

 private:
  std::string source_;
  std::size_t action_dim_;
  std::vector<float> actions_;  // row-major, actions_total() x action_dim
  std::size_t next_ = 0;
};

// Independent uniform actions over the action box [low, high] (Gymnasium's
// action_space.sample() for a bounded Box), or a uniform index of a Discrete(n), from its own
// seeded Rng.
class RandomPolicy final : public Policy {
 public:
  RandomPolicy(const Space& action_space, Rng rng);
  void act(std::span<const float> obs, std::span<float> action) override;

 private:
  Space action_space_;
  Rng rng_;
};

// An external controller: `sh -c command` as a child process, spoken to over pipes.
//
// Protocol, one line per message, values comma-separated in the shortest form that reads
// back exactly:
//   to the child's stdin:    `reset` at the start of every episode (no answer expected),
//                            then each observation, e.g. `0.9950042,0.09983342,-0.5`;
//   from the child's stdout: one line of action_dim numbers after each observation.
// The child's stderr is the caller's. A controller must flush its output after each answer
// (Python: print(..., flush=True); awk: fflush()) and must not wait for more input before
// answering (mawk does by default: run it as `mawk -W interactive`).
//
// Failures throw std::runtime_error naming the command: the child exited or closed its
// stdout / stdin (with its exit status when known), did not answer within reply_timeout,
// answered the wrong number of values (expected vs got), or values that are not finite
// numbers. SIGPIPE from writing to a dead child is blocked in the writing thread and
// consumed, so it neither kills the process nor changes its signal dispositions. After a
// failure every later call throws.
//
// The child is a common/subprocess.h Subprocess: in its own process group; the shell is
// killed if this process dies (or the thread that made the policy exits: make it on a thread
// that outlives it), though a process the shell forks rather than execs is not. The destructor closes the pipes (a well-behaved controller exits on end of
// input), waits up to one second, then sends SIGTERM and, a second later, SIGKILL to the
// group, and reaps the child. Neither copyable nor movable.
class CommandPolicy final : public Policy {
 public:
  CommandPolicy(std::string command, int obs_dim, int action_dim,
                std::chrono::milliseconds reply_timeout = std::chrono::seconds(30));
  ~CommandPolicy() override;
  CommandPolicy(const CommandPolicy&) = delete;
  CommandPolicy& operator=(const CommandPolicy&) = delete;

  void begin_episode() override;
  // Allocation-free: the line buffers are reserved by the constructor.
  void act(std::span<const float> obs, std::span<float> action) override;

  // The child's process id (also its process group id), -1 once it has been reaped.
  pid_t pid() const { return child_.running() ? child_.pid() : -1; }

 private:
  void check_usable() const;
  void write_all(std::string_view data);
  std::string_view read_line();  // valid until the next call
  [[noreturn]] void fail(const std::string& what);
  // Waits up to `wait` for the child to exit; true once it is reaped.
  bool reap(std::chrono::milliseconds wait);
  // " (it exited with status 3)" and the like, after waiting up to `wait` for the exit.
  std::string exit_description(std::chrono::milliseconds wait);

  std::string command_;
  std::size_t obs_dim_;
  std::size_t action_dim_;
  std::chrono::milliseconds reply_timeout_;
  Subprocess child_;  // `sh -c command_`, its stdin and stdout piped to us
  bool failed_ = false;
  std::string out_line_;      // the observation line being written
  std::string in_buffer_;     // bytes read from the child, possibly past the current line
  std::size_t consumed_ = 0;  // bytes of in_buffer_ returned by the last read_line
};

}  // namespace polyak
