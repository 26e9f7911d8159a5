#include "common/csv.h"
#include "deploy/launcher.h"

#include "deploy/progress.h"

#include <fcntl.h>
#include <sched.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <cstdio>
#include <ctime>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>
#include <zmq.hpp>

#include "common/affinity.h"
#include "common/clock.h"
#include "common/security.h"
#include "common/signals.h"
#include "learner/checkpoint.h"

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

struct Child {
  std::string role;  // "learner", "replay-0", "actor-1"
  pid_t pid = -1;
  bool exited = false;
  int status = 0;
  std::vector<std::string> argv;  // to restart it
  std::vector<int> cpus;
  int restarts = 0;
  double restart_at = 0;  // > 0: died, to be started again at this time
};

std::string describe_exit(int status) {
  if (WIFEXITED(status)) return "exit code " + std::to_string(WEXITSTATUS(status));
  if (WIFSIGNALED(status)) return std::string("killed by signal ") + strsignal(WTERMSIG(status));
  return "status " + std::to_string(status);
}

// Starts `argv` with stdout and stderr appended to `log`, pinned to `cpus` (if any).
pid_t spawn(const std::vector<std::string>& argv, const std::string& log, const std::vector<int>& cpus) {
  std::vector<char*> args;
  for (const auto& a : argv) args.push_back(const_cast<char*>(a.c_str()));
  args.push_back(nullptr);
  const pid_t pid = fork();
  if (pid < 0) throw std::runtime_error("fork failed for " + argv[0]);
  if (pid == 0) {
    const int fd = open(log.c_str(), O_WRONLY | O_CREAT | O_APPEND, 0644);
    if (fd >= 0) {
      dup2(fd, 1);
      dup2(fd, 2);
      close(fd);
    }
    // Children get default signal handling; the launcher forwards signals itself.
    signal(SIGINT, SIG_IGN);  // Ctrl-C reaches the whole foreground group: ignore, we forward
    signal(SIGTERM, SIG_DFL);
    signal(SIGPIPE, SIG_DFL);
    if (!cpus.empty()) pin_to_cpus(cpus);
    execv(args[0], args.data());
    std::perror(("exec " + argv[0]).c_str());
    _exit(127);
  }
  return pid;
}

// A TCP port that is free right now on `host` (the OS picks; small race until bound).
int free_port(const std::string& host) {
  zmq::context_t ctx(1);
  zmq::socket_t s(ctx, zmq::socket_type::pair);
  s.set(zmq::sockopt::linger, 0);
  s.bind("tcp://" + host + ":*");
  const std::string ep = s.get(zmq::sockopt::last_endpoint);
  return std::stoi(ep.substr(ep.rfind(':') + 1));
}

std::string timestamp() {
  const std::time_t t = std::time(nullptr);
  char buf[32];
  std::strftime(buf, sizeof buf, "%Y%m%d-%H%M%S", std::localtime(&t));
  return buf;
}

// Reads lines appended to a file since the last call.
class Tail {
 public:
  explicit Tail(std::string path) : path_(std::move(path)) {}
  std::vector<std::string> new_lines() {
    std::vector<std::string> out;
    std::ifstream in(path_);
    if (!in) return out;
    in.seekg(offset_);
    std::string line;
    while (std::getline(in, line)) {
      if (in.eof()) break;  // a partial line: read it next time
      offset_ += std::streamoff(line.size() + 1);
      out.push_back(line);
    }
    return out;
  }

 private:
  std::string path_;
  std::streamoff offset_ = 0;
};


}  // namespace

std::string executable_dir() {
  return fs::read_symlink("/proc/self/exe").parent_path().string();
}

int train(const TrainOptions& options) {
  RunConfig config;
  const bool resume = !options.resume_dir.empty();
  const std::string config_path = resume ? (fs::path(options.resume_dir) / "config.toml").string() : options.config_path;
  if (resume && learner::newest_checkpoint(options.resume_dir).empty()) {
    std::cerr << "polyak train: --resume " << options.resume_dir
              << ": no run to resume there (no complete checkpoint in checkpoints/; is it a run directory, and did its learner write a checkpoint?)\n";
    return 2;
  }
  try {
    config = load_config(config_path, options.overrides);
    // Key files as absolute paths: the run's config.toml then works from anywhere (resume).
    for (std::string* path : {&config.security.server_key, &config.security.server_public_key,
                              &config.security.client_key, &config.security.allowed_clients}) {
      if (!path->empty()) *path = fs::absolute(*path).lexically_normal().string();
    }
    bus::Security::check_config(config, bus::Role::kBoth);  // before any process starts
  } catch (const ConfigError& e) {
    std::cerr << "polyak train: " << e.what() << "\n";
    return 2;
  }
  if (config.network.transport == "tcp" && !config.security.curve && config.network.host != "127.0.0.1" &&
      config.network.host != "localhost") {
    std::cerr << "polyak train: warning: network.host is " << config.network.host
              << " and security.curve is false: anyone who can reach it can insert, sample and subscribe\n";
  }
  if (resume) {
    // The run directory is the one given, whatever run.name and run.runs_dir say.
    const fs::path dir = fs::absolute(options.resume_dir).lexically_normal();
    config.run.name = (dir.filename().empty() ? dir.parent_path() : dir).filename().string();
    config.run.runs_dir = (dir.filename().empty() ? dir.parent_path() : dir).parent_path().string();
  }
  const auto& stop = install_stop_signals();
  double start_unix = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
  const double start = now_seconds();

  const std::string name = config.run.name.empty()
      ? config.run.env + "-" + config.run.algo + "-s" + std::to_string(config.run.seed) + "-" + timestamp() + "-" + std::to_string(getpid())
      : config.run.name;
  const fs::path run_dir = fs::path(config.run.runs_dir) / name;
  if (resume) {
    // wall_s continues too: the run's clock starts as far back as its metrics had got.
    std::ifstream metrics(run_dir / "metrics.csv");
    std::string line, last;
    while (std::getline(metrics, line)) {
      if (!line.empty() && line.rfind("wall_s", 0) != 0) last = line;
    }
    if (!last.empty()) start_unix -= std::stod(split_csv_line(last)[0]);
  }
  if (!resume && fs::exists(run_dir / "eval.csv")) {
    std::cerr << "polyak train: run directory " << run_dir.string()
              << " already holds a run; choose another run.name (--set run.name=NAME) or remove it\n";
    return 2;
  }
  fs::create_directories(run_dir / "logs");
  const std::string resolved = (run_dir / "config.toml").string();
  {
    std::ofstream(resolved) << to_toml(config);
    std::ofstream(run_dir / "command.txt", resume ? std::ios::app : std::ios::trunc) << options.command_line << "\n";
    std::ofstream(run_dir / "version.txt", resume ? std::ios::app : std::ios::trunc) << options.code_version << "\n";
  }

  // Endpoints: ipc sockets in a private temporary directory, or tcp ports on network.host.
  std::string weights, episodes;
  std::vector<std::string> shards;
  fs::path ipc_dir;
  if (config.network.transport == "ipc") {
    ipc_dir = fs::temp_directory_path() / ("polyak-" + std::to_string(getpid()) + "-" + std::to_string(std::rand() % 100000));
    fs::create_directories(ipc_dir);
    weights = "ipc://" + (ipc_dir / "weights").string();
    episodes = "ipc://" + (ipc_dir / "episodes").string();
    for (int s = 0; s < config.topology.shards; ++s) shards.push_back("ipc://" + (ipc_dir / ("replay-" + std::to_string(s))).string());
  } else {
    const std::string& h = config.network.host;
    auto port = [&](int i) { return config.network.base_port > 0 ? config.network.base_port + i : free_port(h); };
    weights = "tcp://" + h + ":" + std::to_string(port(0));
    episodes = "tcp://" + h + ":" + std::to_string(port(1));
    for (int s = 0; s < config.topology.shards; ++s) shards.push_back("tcp://" + h + ":" + std::to_string(port(2 + s)));
  }
  std::string shard_list;
  for (const auto& s : shards) shard_list += (shard_list.empty() ? "" : ",") + s;

  // The learner owns CPU 0; everything else shares the remaining CPUs (or all of them with
  // topology.share_learner_cpu).
  const int ncpu = cpu_count();
  std::vector<int> others;
  for (int c = config.topology.share_learner_cpu ? 0 : 1; c < ncpu; ++c) others.push_back(c);
  const std::string bin = executable_dir();
  const std::string logs = (run_dir / "logs").string();

  std::vector<Child> children;
  auto start_child = [&](const std::string& role, std::vector<std::string> argv, const std::vector<int>& cpus) {
    const pid_t pid = spawn(argv, logs + "/" + role + ".log", cpus);
    children.push_back({role, pid, false, 0, std::move(argv), cpus});
  };
  for (int s = 0; s < config.topology.shards; ++s) {
    const std::string role = "replay-" + std::to_string(s);
    std::vector<std::string> argv = {bin + "/polyak-replay", "--config", resolved, "--shard", std::to_string(s),
                                     "--bind", shards[size_t(s)], "--metrics", (run_dir / (role + ".csv")).string()};
    if (config.replay.durability != "none") {
      argv.push_back("--data-dir");
      argv.push_back((run_dir / role).string());
    }
    start_child(role, argv, others);
  }
  std::ostringstream t0;
  t0.precision(17);
  t0 << start_unix;
  start_child("learner",
              {bin + "/polyak-learner", "--config", resolved, "--run-dir", run_dir.string(), "--replay", shard_list,
               "--weights-bind", weights, "--episodes-bind", episodes, "--start-time", t0.str(), "--cpu",
               ncpu > 1 ? "0" : "-1"},
              {});
  for (int a = 0; a < config.topology.actors; ++a) {
    std::vector<std::string> argv = {bin + "/polyak-actor", "--config", resolved, "--id", std::to_string(a),
                                     "--replay", shard_list, "--weights", weights, "--episodes", episodes};
    if (config.actor.ack_ledger) {
      argv.push_back("--ack-ledger");
      argv.push_back((run_dir / ("acks-" + std::to_string(a) + ".csv")).string());
    }
    start_child("actor-" + std::to_string(a), argv, others);
  }
  if (!options.quiet) {
    std::cout << "polyak train: " << config.run.env << " " << config.run.algo << ", seed " << config.run.seed << ", "
              << config.topology.actors << " actors, " << config.topology.shards << " shards, "
              << config.run.total_env_steps << " env steps -> " << run_dir.string() << std::endl;
  }

  auto reap = [&](Child& c, int flags) {
    if (c.exited) return true;
    int status = 0;
    const pid_t r = waitpid(c.pid, &status, flags);
    if (r == c.pid) {
      c.exited = true;
      c.status = status;
    }
    return c.exited;
  };
  auto signal_all = [&](int sig, bool include_learner) {
    for (auto& c : children) {
      if (!c.exited && (include_learner || c.role != "learner")) kill(c.pid, sig);
    }
  };
  auto wait_all = [&](double timeout_s) {
    const double until = now_seconds() + timeout_s;
    for (;;) {
      bool all = true;
      for (auto& c : children) all = reap(c, WNOHANG) && all;
      if (all || now_seconds() > until) return all;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  };
  Child* learner = nullptr;
  for (auto& c : children) {
    if (c.role == "learner") learner = &c;
  }

  Progress progress(options.quiet ? ProgressMode::kNever : options.progress, isatty(STDOUT_FILENO) == 1, std::cout,
                    config.run.total_env_steps, config.replay.capacity);
  Tail eval_tail((run_dir / "eval.csv").string());
  Tail metrics_tail((run_dir / "metrics.csv").string());
  Tail episodes_tail((run_dir / "episodes.csv").string());
  auto print_new_evals = [&] {
    for (const auto& line : eval_tail.new_lines()) {
      const auto f = split_csv_line(line);
      if (f.size() >= 7 && f[0] != "env_steps") {
        progress.eval_row(line);
        progress.line("eval  env_steps " + f[0] + "  updates " + f[1] + "  return " + f[4] + " ± " + f[5] + "  (" +
                      f[6] + " episodes, " + f[2] + " s)");
      }
    }
  };
  std::string failed;
  double last_progress = now_seconds();
  int code = 0;
  for (;;) {
    if (stop.load()) {
      std::cout << "polyak train: interrupted; stopping (the learner writes its checkpoint)" << std::endl;
      if (!learner->exited) kill(learner->pid, SIGINT);
      code = 130;
      break;
    }
    for (auto& c : children) {
      if (c.restart_at > 0) {  // waiting out its backoff
        if (now_seconds() >= c.restart_at) {
          c.pid = spawn(c.argv, logs + "/" + c.role + ".log", c.cpus);
          c.exited = false;
          c.restart_at = 0;
        }
        continue;
      }
      // The learner exits 0 when training is done, actors and shards only after its
      // Shutdown. Anything else is a failure, except a process that died (killed or
      // crashed; exit code 1 is a process's own verdict — bad config, corrupt journal, data
      // a shard refused — and is not retried): it is restarted after a backoff. A shard
      // recovers its journal and the actors resend what it had not acknowledged; an actor
      // continues its streams and its budget; the learner resumes from its last checkpoint.
      if (c.exited || !reap(c, WNOHANG) || (WIFEXITED(c.status) && WEXITSTATUS(c.status) == 0)) continue;
      const bool is_learner = &c == learner;
      const bool shard = c.role.rfind("replay-", 0) == 0;
      // A shard without a journal cannot come back with its data: its death ends the run.
      const int shard_limit = config.replay.durability == "none" ? 0 : config.replay.shard_restarts;
      const int limit = is_learner ? config.learner.restarts : shard ? shard_limit : config.actor.restarts;
      const bool crashed = WIFSIGNALED(c.status) || WEXITSTATUS(c.status) != 1;
      if (crashed && c.restarts < limit) {
        const double backoff = std::min(5.0, 0.25 * double(1 << std::min(c.restarts, 8)));
        ++c.restarts;
        char text[512];
        std::snprintf(text, sizeof text, "polyak train: %s died (%s); restarting it (%d of %d, in %.2f s)%s", c.role.c_str(),
                      describe_exit(c.status).c_str(), c.restarts, limit, backoff,
                      is_learner ? ", from its last checkpoint" : "");
        progress.line(text);
        c.restart_at = now_seconds() + backoff;
        continue;
      }
      if (failed.empty()) {
        failed = c.role + " failed (" + describe_exit(c.status) + ")" +
                 (crashed ? "; restarted " + std::to_string(c.restarts) + " times already" : "") + "; see " + logs +
                 "/" + c.role + ".log";
      }
    }
    if (!failed.empty()) {
      code = 1;
      break;
    }
    if (learner->exited && learner->restart_at == 0) break;
    if (!options.quiet && now_seconds() - last_progress > 0.2) {
      for (const auto& line : metrics_tail.new_lines()) progress.metrics_row(line);
      const auto episodes = episodes_tail.new_lines();
      if (!episodes.empty()) progress.episode_row(episodes.back());
      print_new_evals();
      progress.tick(now_seconds());
      last_progress = now_seconds();
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }

  // Shutdown: the learner first (it checkpoints and tells the actors), then the rest.
  if (code != 0 && !learner->exited) kill(learner->pid, SIGINT);
  const double learner_deadline = now_seconds() + 60;
  while (!reap(*learner, WNOHANG) && now_seconds() < learner_deadline) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  if (!learner->exited) {
    kill(learner->pid, SIGKILL);
    reap(*learner, 0);
  }
  if (code == 0 && (!WIFEXITED(learner->status) || WEXITSTATUS(learner->status) != 0)) {
    failed = "learner failed (" + describe_exit(learner->status) + "); see " + logs + "/learner.log";
    code = 1;
  }
  // Actors got the learner's Shutdown and shards are idle: stop them now.
  wait_all(0.2);
  signal_all(SIGTERM, false);
  if (!wait_all(10.0)) {
    signal_all(SIGKILL, true);
    wait_all(5.0);
  }
  if (!ipc_dir.empty()) fs::remove_all(ipc_dir);
  if (!options.quiet) print_new_evals();
  progress.finish();
  if (!failed.empty()) {
    std::cout << "polyak train: " << failed << std::endl;
    return code;
  }
  // The final evaluation is the last row of eval.csv.
  std::ifstream eval(run_dir / "eval.csv");
  std::string line, last;
  while (std::getline(eval, line)) {
    if (!line.empty()) last = line;
  }
  const auto f = split_csv_line(last);
  if (f.size() < 7 || f[0] == "env_steps") {
    std::cout << "polyak train: the learner wrote no evaluation; see " << logs << "/learner.log" << std::endl;
    return code == 0 ? 1 : code;
  }
  std::printf("final eval return: %.1f ± %.1f (%s episodes) after %s env steps, %s updates, %.1f s\n", std::stod(f[4]),
              std::stod(f[5]), f[6].c_str(), f[0].c_str(), f[1].c_str(), now_seconds() - start);
  std::fflush(stdout);
  return code;
}

}  // namespace polyak::deploy
