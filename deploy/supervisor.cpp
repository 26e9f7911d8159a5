#include "deploy/supervisor.h"

#include <signal.h>
#include <sys/wait.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <string>
#include <system_error>
#include <thread>

#include "common/clock.h"

namespace polyak::deploy {
namespace {

// The message of the last "[error]" line in the final 64 KB of a role's log ("" if none).
std::string last_error_line(const std::string& log) {
  std::ifstream in(log, std::ios::binary);
  if (!in) return "";
  in.seekg(0, std::ios::end);
  const std::streamoff size = in.tellg();
  const std::streamoff from = std::max<std::streamoff>(0, size - (64 << 10));
  in.seekg(from);
  std::string line, last;
  while (std::getline(in, line)) {
    if (const size_t at = line.find("[error] "); at != std::string::npos) last = line.substr(at + 8);
  }
  constexpr size_t kMaxShown = 2000;  // a message, not a dump
  return last.size() > kMaxShown ? last.substr(0, kMaxShown) + "..." : last;
}

}  // namespace

Supervisor::Supervisor(std::function<void(const std::string&)> say, ShutdownTimeouts timeouts)
    : say_(std::move(say)), timeouts_(timeouts) {}

// Only on an exception path are children still running here: stop them all at once (one
// grace period for all, not one each), then the Subprocesses reap them.
Supervisor::~Supervisor() {
  for (auto& c : children_) c.process.signal_group(SIGTERM);
  if (!wait_all(2.0)) {
    for (auto& c : children_) c.process.signal_group(SIGKILL);
    wait_all(timeouts_.kill_s);
  }
}

Subprocess Supervisor::spawn(const ChildSpec& spec) {
  Subprocess::Options o;
  o.argv = spec.command.argv;
  o.log_path = spec.log;
  o.cpus = spec.command.cpus;
  o.keep_fds = spec.keep_fds;
  return Subprocess(std::move(o));
}

void Supervisor::start(ChildSpec spec) {
  Subprocess process = spawn(spec);
  children_.push_back({std::move(spec), std::move(process)});
}

void Supervisor::start_learner(ChildSpec spec) {
  start(std::move(spec));
  learner_ = children_.size() - 1;
}

Supervisor::State Supervisor::check(double now) {
  for (auto& c : children_) {
    if (c.restart_at > 0) {  // waiting out its backoff
      if (now < c.restart_at) continue;
      c.restart_at = 0;
      try {
        c.process = spawn(c.spec);
      } catch (const std::system_error& e) {
        if (failure_.empty()) failure_ = c.spec.command.role + " failed (" + e.what() + "); see " + c.spec.log;
      }
      continue;
    }
    if (c.process.running() && c.process.poll()) handle_exit(c, now);
  }
  if (!failure_.empty()) return State::kFailed;
  if (!has_learner()) {
    const bool all_done = std::all_of(children_.begin(), children_.end(),
                                      [](const Child& c) { return !c.process.running() && c.restart_at == 0; });
    return all_done ? State::kFinished : State::kRunning;
  }
  const Child& l = learner();
  return !l.process.running() && l.restart_at == 0 ? State::kFinished : State::kRunning;
}

// A shard recovers its journal and the actors resend what it had not acknowledged; an actor
// continues its streams and its budget; the learner resumes from its last checkpoint.
void Supervisor::handle_exit(Child& c, double now) {
  const int status = c.process.wait_status().value_or(0);  // unknown: someone else reaped it
  if (WIFEXITED(status) && WEXITSTATUS(status) == 0) return;
  const bool crashed = WIFSIGNALED(status) || WEXITSTATUS(status) != 1;
  const int limit = c.spec.restart_limit;
  if (crashed && c.restarts < limit) {
    const double backoff = std::min(5.0, 0.25 * double(1 << std::min(c.restarts, 8)));
    ++c.restarts;
    char text[512];
    std::snprintf(text, sizeof text, "polyak train: %s died (%s); restarting it (%d of %d, in %.2f s)%s",
                  c.spec.command.role.c_str(), describe_exit(status).c_str(), c.restarts, limit, backoff,
                  c.spec.restart_note.c_str());
    say_(text);
    c.restart_at = now + backoff;
    return;
  }
  if (failure_.empty()) {
    failure_ = c.spec.command.role + " failed (" + describe_exit(status) + ")" +
               (crashed ? "; restarted " + std::to_string(c.restarts) + " times already" : "") + "; see " + c.spec.log;
    // Exit 1 is the process's own verdict: say it here, not only in a log few will open.
    if (!crashed) {
      if (const std::string why = last_error_line(c.spec.log); !why.empty()) failure_ += ": " + why;
    }
  }
}

void Supervisor::interrupt() {
  interrupted_ = true;
  if (!has_learner()) {
    for (auto& c : children_) c.process.signal(SIGTERM);
    return;
  }
  learner().process.signal(learner().spec.stop_signal);
}

bool Supervisor::wait_all(double timeout_s) {
  const double until = now_seconds() + timeout_s;
  for (;;) {
    bool all = true;
    for (auto& c : children_) all = c.process.poll() && all;
    if (all || now_seconds() > until) return all;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
}

void Supervisor::shutdown(bool finished) {
  if (has_learner()) stop_learner(finished);
  // Actors got the learner's Shutdown and shards are idle: stop them now.
  wait_all(timeouts_.settle_s);
  for (auto& c : children_) c.process.signal(SIGTERM);
  if (!wait_all(timeouts_.others_s)) {
    for (auto& c : children_) c.process.signal(SIGKILL);
    wait_all(timeouts_.kill_s);
  }
}

void Supervisor::stop_learner(bool finished) {
  Child& l = learner();
  if (!finished && !interrupted_) l.process.signal(l.spec.stop_signal);
  const auto learner_wait = std::chrono::milliseconds(int64_t(timeouts_.learner_s * 1000));
  if (!l.process.wait_for(learner_wait)) {
    l.process.signal(SIGKILL);
    l.process.wait();
  }
  const int status = l.process.wait_status().value_or(0);
  if (finished && failure_.empty() && (!WIFEXITED(status) || WEXITSTATUS(status) != 0)) {
    failure_ = l.spec.command.role + " failed (" + describe_exit(status) + "); see " + l.spec.log;
  }
}

}  // namespace polyak::deploy
