// Supervisor: the child processes of one run on this host, restarted when they die, stopped
// in order at the end.
//
// Restart rules (the run's config sets the limits): a child that died — killed by a signal,
// or an exit code other than 0 and 1 — is started again with the same command line after a
// backoff (0.25 s doubling per restart, at most 5 s), up to its limit. Exit code 1 is a
// process's own verdict (bad config, corrupt journal, data a shard refused) and is never
// retried; past the limit, or on exit 1, the run has failed and failure() names the child,
// how it ended and its log. Exit 0 is the learner's "training done"; actors and shards
// only exit 0 after the learner's Shutdown.
//
// Shutdown order: the learner first (SIGINT: it writes its checkpoint and tells the actors),
// up to 60 s, then SIGKILL; then SIGTERM to everyone else, up to 10 s, then SIGKILL.
//
// Everything here is non-blocking except shutdown() and the destructor. The children are
// Subprocesses: if the Supervisor is destroyed with children still running (an exception),
// they get SIGTERM, two seconds, then SIGKILL, and are reaped; if this process dies, the
// kernel kills them (PR_SET_PDEATHSIG).
#pragma once

#include <signal.h>

#include <functional>
#include <string>
#include <vector>

#include "common/subprocess.h"
#include "deploy/run_layout.h"

namespace polyak::deploy {

struct ChildSpec {
  RoleCommand command;
  std::string log;            // the child's stdout and stderr, appended
  int restart_limit = 0;      // restarts after deaths (see above); 0: never
  std::string restart_note;   // appended to the restart line: ", from its last checkpoint"
  std::vector<int> keep_fds;  // descriptors it inherits (the learner's CPU lock)
  int stop_signal = SIGINT;   // what interrupt() and shutdown() send it first (srun: SIGTERM)
};

struct ShutdownTimeouts {
  double learner_s = 60;  // for the learner's checkpoint after SIGINT
  double settle_s = 0.2;  // for actors and shards to follow the learner's Shutdown on their own
  double others_s = 10;   // after SIGTERM
  double kill_s = 5;      // after SIGKILL
};

class Supervisor {
 public:
  enum class State { kRunning, kFinished, kFailed };
  // `say` prints a line of its own (restarts); it must not throw.
  explicit Supervisor(std::function<void(const std::string&)> say, ShutdownTimeouts timeouts = {});
  ~Supervisor();
  Supervisor(const Supervisor&) = delete;
  Supervisor& operator=(const Supervisor&) = delete;

  // Starts a child now; throws std::system_error when it cannot be started. The learner's
  // exit 0 ends the run; it is stopped first. Without a learner (a host that runs only
  // actors, deploy/node.h) the run is finished once every child has exited 0.
  void start(ChildSpec spec);
  void start_learner(ChildSpec spec);

  // One pass, never blocking: reaps the children that exited, schedules restarts, starts
  // those whose backoff is over (at `now`, seconds of common/clock.h).
  State check(double now);
  // Why the run failed ("" while nothing has).
  const std::string& failure() const { return failure_; }

  // Ctrl-C: SIGINT (its stop_signal) to the learner, which checkpoints and stops the run;
  // without a learner, SIGTERM to every child.
  void interrupt();
  // The shutdown order (above). With `finished` (the learner said training is done), a
  // learner that did not exit 0 is a failure too.
  void shutdown(bool finished);

 private:
  struct Child {
    ChildSpec spec;
    Subprocess process;
    int restarts = 0;
    double restart_at = 0;  // > 0: died, to be started again at this time
  };
  static Subprocess spawn(const ChildSpec& spec);
  void handle_exit(Child& child, double now);
  bool has_learner() const { return learner_ != size_t(-1); }
  Child& learner() { return children_.at(learner_); }
  // shutdown()'s first part: the learner's stop signal (unless it finished or was
  // interrupted), up to learner_s for its checkpoint, then SIGKILL.
  void stop_learner(bool finished);
  // Polls every child until all have exited or `timeout_s` passed; true if all have.
  bool wait_all(double timeout_s);

  std::function<void(const std::string&)> say_;
  ShutdownTimeouts timeouts_;
  std::vector<Child> children_;
  size_t learner_ = size_t(-1);
  bool interrupted_ = false;
  std::string failure_;
};

}  // namespace polyak::deploy
