#include "deploy/launcher.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <optional>
#include <stdexcept>
#include <thread>

#include "actor/envs/spec.h"
#include "common/affinity.h"
#include "common/clock.h"
#include "common/csv.h"
#include "common/security.h"
#include "common/signals.h"
#include "deploy/port_check.h"
#include "deploy/progress_feed.h"
#include "deploy/run_layout.h"
#include "deploy/supervisor.h"
#include "learner/checkpoint.h"

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

// The run's configuration: the file's (or the resumed run's) with the overrides, key files
// as absolute paths (the run's config.toml then works from anywhere), security checked
// before any process starts. Throws ConfigError.
RunConfig load_train_config(const TrainOptions& options) {
  const bool resume = !options.resume_dir.empty();
  if (resume && learner::newest_checkpoint(options.resume_dir).empty()) {
    throw ConfigError("--resume " + options.resume_dir +
                      ": no run to resume there (no complete checkpoint in checkpoints/; is it a run directory, and did its learner write a checkpoint?)");
  }
  const std::string origin = resume ? (fs::path(options.resume_dir) / "config.toml").string() : options.config_path;
  RunConfig config = load_config(origin, options.overrides);
  try {
    (void)env_spec(config.run.env);  // the registry's ids (actor/envs/spec.h), before anything starts
  } catch (const std::invalid_argument& e) {
    throw ConfigError(origin + ": run.env: " + e.what());
  }
  for (std::string* path : {&config.security.server_key, &config.security.server_public_key,
                            &config.security.client_key, &config.security.allowed_clients}) {
    if (!path->empty()) *path = fs::absolute(*path).lexically_normal().string();
  }
  // Without CURVE every run gets its own secret, made by RunLayout in its directory: a
  // secret_file from the config (say, another run's config.toml) is not this run's.
  if (!config.security.curve) config.security.secret_file.clear();
  bus::Security::check_config(config, bus::Role::kBoth);
  if (config.network.transport == Transport::kTcp && !config.security.curve && config.network.host != "127.0.0.1" &&
      config.network.host != "localhost") {
    std::cerr << "polyak train: warning: network.host is " << config.network.host
              << " and security.curve is false: anyone who can reach it can insert, sample and subscribe\n";
  }
  if (resume) {  // the run directory is the one given, whatever run.name and run.runs_dir say
    fs::path dir = fs::absolute(options.resume_dir).lexically_normal();
    if (dir.filename().empty()) dir = dir.parent_path();
    config.run.name = dir.filename().string();
    config.run.runs_dir = dir.parent_path().string();
  }
  return config;
}

// Refuses (ConfigError) a tcp run whose fixed ports another process holds, before its run
// directory exists: two runs on one network.base_port must not meet.
void check_ports(const RunConfig& config) {
  if (config.network.transport != Transport::kTcp || config.network.base_port <= 0) return;
  std::vector<int> ports;  // weights, episodes, one per shard (RunLayout's make_endpoints)
  for (int i = 0; i < 2 + config.topology.shards; ++i) ports.push_back(config.network.base_port + i);
  if (const auto busy = first_busy_port(config.network.host, ports)) {
    throw ConfigError("network.base_port " + std::to_string(config.network.base_port) + ": " + *busy +
                      "; this run needs ports " + std::to_string(ports.front()) + " to " + std::to_string(ports.back()) +
                      " free (another run on the same base_port? choose another, or 0 for free ports)");
  }
}

// The CPUs of the run (--cpus, checked against the allowed set: ConfigError) and the
// learner's core in them.
CpuPlacement place_run(const TrainOptions& options, const RunConfig& config) {
  std::vector<int> cpus = allowed_cpus();
  if (!options.cpus.empty()) {
    try {
      cpus = restrict_cpus(options.cpus, cpus);
    } catch (const std::invalid_argument& e) {
      throw ConfigError("--cpus " + options.cpus + ": " + e.what());
    }
  }
  CpuPlacement placement = place_cpus(cpus, config.topology.share_learner_cpu, default_cpu_lock_dir());
  if (placement.learner >= 0 && !placement.learner_lock) {
    std::cerr << "polyak train: warning: every CPU of " << format_cpu_list(cpus)
              << " already runs a Polyak learner; this run's learner shares CPU " << placement.learner << "\n";
  }
  return placement;
}

// Shards, then the learner, then the actors, each with its role's restart limit.
void start_roles(const RunLayout& layout, Supervisor& supervisor) {
  const RunConfig& config = layout.config();
  // A shard without a journal cannot come back with its data: its death ends the run.
  const int shard_limit = config.replay.durability == Durability::kNone ? 0 : config.replay.shard_restarts;
  for (int s = 0; s < config.topology.shards; ++s) {
    auto command = layout.replay_command(s);
    const std::string log = layout.log_path(command.role);
    supervisor.start({std::move(command), log, shard_limit, "", {}});
  }
  std::vector<int> lock;  // the learner process shares the mark on its core
  if (layout.cpus().learner_lock) lock.push_back(layout.cpus().learner_lock->fd());
  supervisor.start_learner({layout.learner_command(), layout.log_path("learner"), config.learner.restarts,
                            ", from its last checkpoint", lock});
  for (int a = 0; a < config.topology.actors; ++a) {
    auto command = layout.actor_command(a);
    const std::string log = layout.log_path(command.role);
    supervisor.start({std::move(command), log, config.actor.restarts, "", {}});
  }
}

// Until the learner is done (0), a child failed (1) or Ctrl-C / SIGTERM (130).
int supervise(Supervisor& supervisor, ProgressFeed* feed, const std::atomic<bool>& stop) {
  for (;;) {
    if (stop.load()) {
      std::cout << "polyak train: interrupted; stopping (the learner writes its checkpoint)" << std::endl;
      supervisor.interrupt();
      return 130;
    }
    const auto state = supervisor.check(now_seconds());
    if (state == Supervisor::State::kFailed) return 1;
    if (state == Supervisor::State::kFinished) return 0;
    if (feed != nullptr) feed->update(now_seconds());
    std::this_thread::sleep_for(std::chrono::milliseconds(50));
  }
}

// The last line: the failure, or the final evaluation (the last row of eval.csv).
int report(const RunLayout& layout, const std::string& failure, int code, double start) {
  if (!failure.empty()) {
    std::cout << "polyak train: " << failure << std::endl;
    return code;
  }
  std::ifstream eval(layout.csv_path("eval"));
  std::string line, last;
  while (std::getline(eval, line)) {
    if (!line.empty()) last = line;
  }
  const auto f = split_csv_line(last);
  if (f.size() < 7 || f[0] == "env_steps") {
    std::cout << "polyak train: the learner wrote no evaluation; see " << layout.logs_dir() << "/learner.log" << std::endl;
    return code == 0 ? 1 : code;
  }
  std::printf("final eval return: %.1f ± %.1f (%s episodes) after %s env steps, %s updates, %.1f s\n", std::stod(f[4]),
              std::stod(f[5]), f[6].c_str(), f[0].c_str(), f[1].c_str(), now_seconds() - start);
  std::fflush(stdout);
  return code;
}

}  // namespace

std::string executable_dir() {
  return fs::read_symlink("/proc/self/exe").parent_path().string();
}

int train(const TrainOptions& options) {
  std::optional<RunLayout> layout;
  const auto& stop = install_stop_signals();
  const double start = now_seconds();
  try {
    const RunConfig config = load_train_config(options);
    check_ports(config);
    LayoutOptions lo;
    lo.resume = !options.resume_dir.empty();
    lo.command_line = options.command_line;
    lo.code_version = options.code_version;
    lo.bin_dir = executable_dir();
    lo.start_unix = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    layout.emplace(config, lo, place_run(options, config));
  } catch (const ConfigError& e) {
    std::cerr << "polyak train: " << e.what() << "\n";
    return 2;
  }
  const RunConfig& config = layout->config();
  Progress progress(options.quiet ? ProgressMode::kNever : options.progress, isatty(STDOUT_FILENO) == 1, std::cout,
                    config.run.total_env_steps, config.replay.capacity);
  Supervisor supervisor([&](const std::string& line) { progress.line(line); });
  start_roles(*layout, supervisor);
  if (!options.quiet) {
    std::cout << "polyak train: " << config.run.env << " " << name_of(config.run.algo) << ", seed " << config.run.seed << ", "
              << config.topology.actors << " actors, " << config.topology.shards << " shards, "
              << config.run.total_env_steps << " env steps -> " << layout->run_dir().string() << std::endl;
  }
  ProgressFeed feed(progress, layout->csv_path("eval"), layout->csv_path("metrics"), layout->csv_path("episodes"));
  const int code = supervise(supervisor, options.quiet ? nullptr : &feed, stop);
  supervisor.shutdown(code == 0);
  if (!options.quiet) feed.print_new_evals();
  progress.finish();
  return report(*layout, supervisor.failure(), supervisor.failure().empty() ? code : std::max(code, 1), start);
}

}  // namespace polyak::deploy
