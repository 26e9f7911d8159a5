#include "deploy/launcher.h"

#include <netdb.h>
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

#include "actor/envs/wrappers.h"
#include "common/affinity.h"
#include "common/clock.h"
#include "common/csv.h"
#include "common/security.h"
#include "common/signals.h"
#include "deploy/port_check.h"
#include "deploy/progress_feed.h"
#include "deploy/run_layout.h"
#include "deploy/run_lock.h"
#include "deploy/supervisor.h"
#include "learner/algorithm.h"
#include "learner/checkpoint.h"
#include "replay/table.h"

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

// The settings a run keeps for life: its checkpoints and its shards' data directories
// (SETTINGS) were made for them, so a resume that changed one would fail in a child after
// config.toml had been rewritten. Throws ConfigError naming each key that differs.
void check_resume_keeps(const RunConfig& run, const RunConfig& next, const std::string& origin) {
  const auto hidden = [](const RunConfig& c) {
    std::string list;
    for (int h : c.learner.hidden) list += (list.empty() ? "" : ", ") + std::to_string(h);
    return "[" + list + "]";
  };
  const auto wrappers = [](const RunConfig& c) {
    const auto& w = c.wrappers;
    std::string size = w.resize.empty() ? "none" : std::to_string(w.resize[0]) + "x" + std::to_string(w.resize[1]);
    std::string car;  // the CarRacing document's changes, named when there are any
    if (w.car_stall_frames > 0 || w.car_grass_penalty > 0 || w.car_pedal) car = ", CarRacing " + run_env_spec(c).id;
    return "action_repeat " + std::to_string(w.action_repeat) + ", grayscale " + (w.grayscale ? "true" : "false") +
           ", resize " + size + ", frame_stack " + std::to_string(w.frame_stack) + car;
  };
  const auto layers = [](const RunConfig& c) {
    std::string list;
    for (const auto* chain : {&c.learner.actor_layers, &c.learner.critic_observation_layers, &c.learner.critic_action_layers,
                              &c.learner.critic_layers}) {
      list += "[";
      for (const std::string& l : *chain) list += l + (&l == &chain->back() ? "" : ", ");
      list += "]";
    }
    return list;
  };
  const std::pair<const char*, std::pair<std::string, std::string>> fixed[] = {
      {"run.env", {run.run.env, next.run.env}},
      {"wrappers", {wrappers(run), wrappers(next)}},
      {"run.algo", {name_of(run.run.algo), name_of(next.run.algo)}},
      {"learner.hidden", {hidden(run), hidden(next)}},
      {"learner layers (actor, critic observation, action, joint)", {layers(run), layers(next)}},
      {"topology.shards", {std::to_string(run.topology.shards), std::to_string(next.topology.shards)}},
      {"replay.capacity", {std::to_string(run.replay.capacity), std::to_string(next.replay.capacity)}},
      {"replay.selector", {name_of(run.replay.selector), name_of(next.replay.selector)}}};
  std::string changed;
  for (const auto& [key, values] : fixed) {
    if (values.first != values.second) {
      changed += std::string(changed.empty() ? "" : "; ") + key + " is " + values.first + " there, --set makes it " + values.second;
    }
  }
  if (!changed.empty()) {
    throw ConfigError(origin + ": a resumed run keeps the settings its checkpoints and replay data were made with (run.env, "
                      "wrappers, run.algo, learner.hidden and layers, topology.shards, replay.capacity, replay.selector): " + changed +
                      "; nothing was changed (start a new run for other settings)");
  }
}

// tcp: network.host must resolve, before anything is written (the servers would fail to
// bind with a confusing "No such device" later). Throws ConfigError naming the host.
void check_host(const RunConfig& config, const std::string& origin) {
  if (config.network.transport != Transport::kTcp) return;
  addrinfo hints{};
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const int rc = ::getaddrinfo(config.network.host.c_str(), nullptr, &hints, &found);
  if (found != nullptr) ::freeaddrinfo(found);
  if (rc != 0) {
    throw ConfigError(origin + ": network.host \"" + clip_for_message(config.network.host) + "\" cannot be resolved (" +
                      ::gai_strerror(rc) + "); give an address of this machine, e.g. 127.0.0.1");
  }
}

// Memory this machine can give right now: MemAvailable of /proc/meminfo, else the free pages.
uint64_t available_memory_bytes() {
  std::ifstream meminfo("/proc/meminfo");
  std::string name;
  uint64_t kib = 0;
  while (meminfo >> name >> kib) {
    if (name == "MemAvailable:") return kib * 1024;
    meminfo.ignore(64, '\n');
  }
  return uint64_t(::sysconf(_SC_AVPHYS_PAGES)) * uint64_t(::sysconf(_SC_PAGESIZE));
}

// The shards allocate and zero-fill their whole tables at start: a capacity this machine
// cannot hold is refused here, with the bytes, rather than as a shard's std::bad_alloc or the
// OOM killer's later. Throws ConfigError.
void check_replay_memory(const RunConfig& config, const EnvSpec& env, const std::string& origin) {
  const int64_t capacity = config.shard_capacity();
  const replay::FrameLayout frames = replay::frame_layout(env.observation, capacity, config.shard_frame_capacity(),
                                                          config.actor.send_batch, config.replay.n_step);
  const int64_t one_message = 2 * int64_t(frames.stack) * config.actor.send_batch;
  if (frames.images() && frames.frame_capacity < one_message) {
    throw ConfigError(origin + ": replay.frame_capacity " + std::to_string(config.replay.frame_capacity) + " keeps " +
                      std::to_string(frames.frame_capacity) + " frames a shard, fewer than one insert message may bring (2 x " +
                      std::to_string(frames.stack) + " frames x actor.send_batch " + std::to_string(config.actor.send_batch) +
                      " = " + std::to_string(one_message) + "); raise it, or set 0 to derive it from replay.capacity");
  }
  const uint64_t needed = uint64_t(config.topology.shards) *
      replay::Table::storage_bytes(capacity, env.observation.size(), env.action.size(), frames);
  const uint64_t available = available_memory_bytes();
  if (needed <= available) return;
  const auto gib = [](uint64_t bytes) {
    char text[32];
    std::snprintf(text, sizeof text, "%.1f GiB", double(bytes) / double(uint64_t(1) << 30));
    return std::string(text);
  };
  throw ConfigError(origin + ": replay.capacity " + std::to_string(config.replay.capacity) + " of " + env.id +
                    " transitions needs " + std::to_string(needed) + " bytes (" + gib(needed) + ") of replay tables, but this " +
                    "machine has " + std::to_string(available) + " bytes (" + gib(available) + ") available (MemAvailable); " +
                    "lower replay.capacity");
}

}  // namespace

RunConfig load_train_config(const TrainOptions& options) {
  const bool resume = !options.resume_dir.empty();
  if (resume) {
    std::vector<std::string> skipped;
    const std::string checkpoint = learner::newest_checkpoint(options.resume_dir, &skipped);
    if (checkpoint.empty()) {
      std::string why;
      for (const auto& reason : skipped) why += "; " + reason;
      throw ConfigError("--resume " + options.resume_dir +
                        ": no run to resume there (no complete checkpoint in checkpoints/; is it a run directory, and did its learner write a checkpoint?)" + why);
    }
    for (const auto& reason : skipped) {
      std::cerr << "polyak train: warning: " << reason << "; resuming from the older " << checkpoint
                << " (the updates since it are lost)\n";
    }
  }
  const std::string origin = resume ? (fs::path(options.resume_dir) / "config.toml").string() : options.config_path;
  RunConfig config = load_config(origin, options.overrides);
  if (resume) check_resume_keeps(load_config(origin), config, origin);
  try {
    (void)env_spec(config.run.env);  // the registry's ids (actor/envs/spec.h), before anything starts
  } catch (const std::invalid_argument& e) {
    throw ConfigError(origin + ": run.env: " + e.what());
  }
  std::optional<EnvSpec> env;  // run.env inside the run's wrappers
  try {
    env = run_env_spec(config);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(origin + ": wrappers: " + e.what());
  }
  // The learners act in Box actions (the discretised DQN discretises a Box itself): a
  // Discrete(n) space is refused before anything starts. Image observations (uint8 Boxes)
  // travel and are stored as float32 values 0-255 for now.
  if (env->action.is_discrete()) {
    throw ConfigError(origin + ": run.env: " + env->id + " acts in " + env->action.describe() +
                      "; training needs Box actions, as the other environments have; `polyak rollout --env " + env->id +
                      "` steps it");
  }
  const bool image = env->observation.shape.size() >= 2;
  if (config.learner.random_shift > 0 && !image) {
    throw ConfigError(origin + ": learner.random_shift: " + env->id + " observes " + env->observation.describe() +
                      ", no image: the random shift moves images (set it to 0)");
  }
  // The networks' layers fit the observation and the algorithm's outputs (the first refusal
  // here rather than in every process).
  try {
    learner::check_networks(config, *env);
  } catch (const std::invalid_argument& e) {
    throw ConfigError(origin + ": learner layers: " + e.what());
  }
  check_replay_memory(config, *env, origin);
  check_host(config, origin);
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

namespace {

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

// Shards, then the learner, then the actors, each with its role's restart limit. Every one
// shares the run lock (deploy/run_lock.h): the directory stays locked while any of them lives.
void start_roles(const RunLayout& layout, Supervisor& supervisor, int run_lock_fd, bool actors) {
  const RunConfig& config = layout.config();
  // A shard without a journal cannot come back with its data: its death ends the run.
  const int shard_limit = config.replay.durability == Durability::kNone ? 0 : config.replay.shard_restarts;
  for (int s = 0; s < config.topology.shards; ++s) {
    auto command = layout.replay_command(s);
    const std::string log = layout.log_path(command.role);
    supervisor.start({std::move(command), log, shard_limit, "", {run_lock_fd}});
  }
  std::vector<int> lock{run_lock_fd};  // the learner process also shares the mark on its core
  if (layout.cpus().learner_lock) lock.push_back(layout.cpus().learner_lock->fd());
  supervisor.start_learner({layout.learner_command(), layout.log_path("learner"), config.learner.restarts,
                            ", from its last checkpoint", lock});
  for (int a = 0; actors && a < config.topology.actors; ++a) {
    auto command = layout.actor_command(a);
    const std::string log = layout.log_path(command.role);
    supervisor.start({std::move(command), log, config.actor.restarts, "", {run_lock_fd}});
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
  CsvReader reader(eval, layout.csv_path("eval"));
  std::vector<std::string_view> cells;
  std::vector<std::string> last;
  size_t line = 0;
  while (reader.next_row(cells)) {
    if (cells[0] == "env_steps") continue;  // the header
    last.assign(cells.begin(), cells.end());
    line = reader.line_number();
  }
  if (last.size() < 7) {
    std::cout << "polyak train: the learner wrote no evaluation; see " << layout.logs_dir() << "/learner.log" << std::endl;
    return code == 0 ? 1 : code;
  }
  const auto mean = parse_finite_double(last[4]), spread = parse_finite_double(last[5]);
  if (!mean || !spread) {
    std::cout << "polyak train: " << layout.csv_path("eval") << ":" << line << ":" << (mean ? 6 : 5) << ": "
              << (mean ? "return_std '" + clip_for_message(last[5]) : "return_mean '" + clip_for_message(last[4]))
              << "' is not a number: the final evaluation cannot be reported" << std::endl;
    return code == 0 ? 1 : code;
  }
  std::printf("final eval return: %.1f ± %.1f (%s episodes) after %s env steps, %s updates, %.1f s\n", *mean, *spread,
              last[6].c_str(), last[0].c_str(), last[1].c_str(), now_seconds() - start);
  std::fflush(stdout);
  return code;
}

// Locks the run's directory (creating it if new), then lays the run out in it. Nothing is
// left behind for a run refused here: a directory this call made is removed again.
RunLayout lock_and_lay_out(const RunConfig& config, const LayoutOptions& lo, CpuPlacement cpus, std::optional<RunLock>& lock) {
  const fs::path dir = run_directory(config);
  const bool made = fs::create_directories(dir);
  const bool had_lock_file = fs::exists(dir / "lock");  // a --resume of a run from before run locks
  try {
    lock.emplace(RunLock::acquire(dir));
    // After the lock: a --resume of a run whose processes still hold its ports is told
    // who holds the run, not that its ports are busy.
    check_ports(config);
    return RunLayout(config, lo, std::move(cpus));
  } catch (...) {
    // Another launcher that made the same directory at the same moment and holds its lock
    // keeps it: only a directory this launcher made and locked is removed.
    // A refused --resume leaves the run's directory as it found it: no new lock file either.
    const bool ours = made && lock.has_value();
    std::error_code ignored;
    if (!made && !had_lock_file && lock.has_value()) fs::remove(dir / "lock", ignored);
    lock.reset();
    if (ours) fs::remove_all(dir, ignored);
    throw;
  }
}

}  // namespace

std::string executable_dir() {
  return fs::read_symlink("/proc/self/exe").parent_path().string();
}

int train(const TrainOptions& options) {
  std::optional<RunLock> lock;  // before the layout: released last
  std::optional<RunLayout> layout;
  (void)install_stop_signals();  // before anything: a Ctrl-C while starting is seen
  const double start = now_seconds();
  try {
    RunConfig config = load_train_config(options);
    // A derived name is fixed once: the lock and the layout name the same directory.
    if (config.run.name.empty()) config.run.name = run_directory(config).filename().string();
    LayoutOptions lo;
    lo.resume = !options.resume_dir.empty();
    lo.command_line = options.command_line;
    lo.code_version = options.code_version;
    lo.bin_dir = executable_dir();
    lo.accept_loss = options.accept_loss;
    lo.start_unix = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    layout.emplace(lock_and_lay_out(config, lo, place_run(options, config), lock));
  } catch (const ConfigError& e) {
    std::cerr << "polyak train: " << e.what() << "\n";
    return 2;
  }
  return run_roles(*layout, lock->fd(), true, options, start);
}

int run_roles(const RunLayout& layout, int lock_fd, bool actors, const TrainOptions& options, double start) {
  const auto& stop = install_stop_signals();
  const RunConfig& config = layout.config();
  Progress progress(options.quiet ? ProgressMode::kNever : options.progress, isatty(STDOUT_FILENO) == 1, std::cout,
                    config.run.total_env_steps, config.replay.capacity);
  Supervisor supervisor([&](const std::string& line) { progress.line(line); });
  start_roles(layout, supervisor, lock_fd, actors);
  if (!options.quiet) {
    std::cout << "polyak train: " << config.run.env << " " << name_of(config.run.algo) << ", seed " << config.run.seed << ", "
              << config.topology.actors << " actors" << (actors ? "" : " (on other hosts)") << ", "
              << config.topology.shards << " shards, " << config.run.total_env_steps << " env steps -> "
              << layout.run_dir().string() << std::endl;
  }
  ProgressFeed feed(progress, layout.csv_path("eval"), layout.csv_path("metrics"), layout.csv_path("episodes"));
  const int code = supervise(supervisor, options.quiet ? nullptr : &feed, stop);
  supervisor.shutdown(code == 0);
  if (!options.quiet) feed.print_new_evals();
  progress.finish();
  return report(layout, supervisor.failure(), supervisor.failure().empty() ? code : std::max(code, 1), start);
}

}  // namespace polyak::deploy
