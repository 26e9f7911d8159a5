#include "deploy/node.h"

#include <arpa/inet.h>
#include <netdb.h>
#include <unistd.h>

#include <chrono>
#include <cstdlib>
#include <fstream>
#include <iostream>
#include <sstream>
#include <thread>
#include <toml++/toml.h>

#include "common/affinity.h"
#include "common/atomic_file.h"
#include "common/clock.h"
#include "common/config.h"
#include "common/signals.h"
#include "deploy/launcher.h"
#include "deploy/port_check.h"
#include "deploy/run_lock.h"
#include "deploy/supervisor.h"

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

// "tcp://HOST:PORT" with a port in 1..65535, and nothing else.
bool is_tcp_endpoint(const std::string& e) {
  if (e.rfind("tcp://", 0) != 0) return false;
  const size_t colon = e.rfind(':');
  if (colon <= 6 || colon + 1 >= e.size() || e.size() - colon > 6) return false;
  int port = 0;
  for (size_t i = colon + 1; i < e.size(); ++i) {
    if (e[i] < '0' || e[i] > '9') return false;
    port = port * 10 + (e[i] - '0');
  }
  return port >= 1 && port <= 65535;
}

// " on node2" in a Slurm step (SLURMD_NODENAME), else "".
std::string on_node() {
  const char* name = std::getenv("SLURMD_NODENAME");
  return name == nullptr ? "" : " on " + clip_for_message(name);
}

int endpoint_port(const std::string& e) { return std::stoi(e.substr(e.rfind(':') + 1)); }

std::string endpoint_host(const std::string& e) { return e.substr(6, e.rfind(':') - 6); }

// The run's config.toml, which must exist and ask for TCP, naming `run_dir` as its directory
// wherever this host mounts it. Throws ConfigError.
RunConfig load_node_config(const fs::path& run_dir) {
  const fs::path path = run_dir / "config.toml";
  if (!fs::exists(path)) {
    throw ConfigError(path.string() + " does not exist: `polyak node` takes a run directory laid out by `polyak slurm` "
                      "(or by `polyak train`), on a file system this host shares");
  }
  RunConfig config = load_config(path.string());
  if (config.network.transport != Transport::kTcp) {
    throw ConfigError(path.string() + ": network.transport is ipc; a run spread over hosts needs tcp");
  }
  config.run.runs_dir = run_dir.parent_path().string();
  config.run.name = run_dir.filename().string();
  return config;
}

// The serving host's endpoints: the rendezvous's ports when it names `host` and they are
// free here (a restart keeps its place), else network.base_port's or free ports.
std::optional<Endpoints> reusable_endpoints(const fs::path& run_dir, const RunConfig& config, const std::string& host) {
  std::optional<Rendezvous> old;
  try {
    old = read_rendezvous(run_dir, config.topology.shards);
  } catch (const ConfigError& e) {
    std::cerr << "polyak node: warning: " << e.what() << "; writing a new one\n";
  }
  if (!old || endpoint_host(old->endpoints.weights) != host) return std::nullopt;
  std::vector<int> ports{endpoint_port(old->endpoints.weights), endpoint_port(old->endpoints.episodes)};
  for (const auto& s : old->endpoints.shards) {
    if (endpoint_host(s) != host) return std::nullopt;
    ports.push_back(endpoint_port(s));
  }
  if (first_busy_port(host, ports)) return std::nullopt;
  return old->endpoints;
}

int serve(const NodeOptions& options) {
  (void)install_stop_signals();
  const double start = now_seconds();
  const fs::path run_dir = fs::absolute(options.run_dir).lexically_normal();
  std::optional<RunLock> lock;
  std::optional<RunLayout> layout;
  try {
    RunConfig config = load_node_config(run_dir);
    config.network.host = options.host.empty() ? this_host_address() : options.host;
    lock.emplace(RunLock::acquire(run_dir));
    LayoutOptions lo;
    lo.resume = true;  // the learner resumes when there is a checkpoint; the CSV files continue
    lo.join = true;
    lo.command_line = options.command_line;
    lo.bin_dir = executable_dir();
    lo.start_unix = std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
    lo.endpoints = reusable_endpoints(run_dir, config, config.network.host);
    layout.emplace(config, lo, place_cpus(allowed_cpus(), config.topology.share_learner_cpu, default_cpu_lock_dir()));
    write_rendezvous(run_dir, {options.job, layout->endpoints()});
  } catch (const ConfigError& e) {
    std::cerr << "polyak node: " << e.what() << "\n";
    return 2;
  }
  std::cout << "polyak node: serving " << run_dir.string() << on_node() << " for job " << options.job << " at " << layout->endpoints().weights
            << " (weights), " << layout->endpoints().shard_list() << " (shards)" << std::endl;
  TrainOptions to;
  to.progress = options.progress;
  return run_roles(*layout, lock->fd(), false, to, start);
}

// This host's actor ids: the option's, or in a Slurm step those with id mod SLURM_NTASKS =
// SLURM_PROCID. Throws ConfigError.
std::vector<int> actor_ids(const NodeOptions& options, int count) {
  if (!options.actors.empty()) return options.actors;
  const char* procid = std::getenv("SLURM_PROCID");
  const char* ntasks = std::getenv("SLURM_NTASKS");
  if (procid == nullptr || ntasks == nullptr) {
    throw ConfigError("--actors: give the actor ids of this host (e.g. 0,1 or 2-3), or run in a Slurm step "
                      "(SLURM_PROCID and SLURM_NTASKS choose them)");
  }
  const int k = std::atoi(procid), n = std::atoi(ntasks);
  if (n < 1 || k < 0 || k >= n) {
    throw ConfigError("SLURM_PROCID " + clip_for_message(procid) + " of SLURM_NTASKS " + clip_for_message(ntasks) +
                      " names no task");
  }
  std::vector<int> ids;
  for (int i = k; i < count; i += n) ids.push_back(i);
  if (ids.empty()) {
    throw ConfigError("task " + std::to_string(k) + " of " + std::to_string(n) + " has no actor: topology.actors is " +
                      std::to_string(count) + "; give the step at most that many tasks");
  }
  return ids;
}

// Waits for a rendezvous of `job` (nullopt after wait_s or on a stop signal).
std::optional<Rendezvous> await_rendezvous(const fs::path& run_dir, const NodeOptions& options, int shards,
                                           const std::atomic<bool>& stop) {
  const double until = now_seconds() + options.wait_s;
  while (!stop.load() && now_seconds() < until) {
    if (auto r = read_rendezvous(run_dir, shards); r && r->job == options.job) return r;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  return std::nullopt;
}

void start_actors(const RunConfig& config, const fs::path& run_dir, const Endpoints& endpoints,
                  const std::vector<int>& ids, const NodeOptions& options, Supervisor& supervisor) {
  LayoutOptions lo;
  lo.resume = true;
  lo.join = true;
  lo.command_line = options.command_line;
  lo.bin_dir = executable_dir();
  lo.endpoints = endpoints;
  CpuPlacement cpus;
  cpus.allowed = cpus.others = allowed_cpus();
  const RunLayout layout(config, lo, std::move(cpus));
  for (int id : ids) {
    auto command = layout.actor_command(id);
    const std::string log = layout.log_path(command.role);
    supervisor.start({std::move(command), log, config.actor.restarts, "", {}});
  }
}

int actors(const NodeOptions& options) {
  const auto& stop = install_stop_signals();
  const fs::path run_dir = fs::absolute(options.run_dir).lexically_normal();
  RunConfig config;
  std::vector<int> ids;
  std::optional<Rendezvous> at;
  try {
    config = load_node_config(run_dir);
    ids = actor_ids(options, config.topology.actors);
    at = await_rendezvous(run_dir, options, config.topology.shards, stop);
  } catch (const ConfigError& e) {
    std::cerr << "polyak node: " << e.what() << "\n";
    return 2;
  }
  if (stop.load()) return 130;
  if (!at) {
    std::cerr << "polyak node: no rendezvous for job " << options.job << " in " << rendezvous_path(run_dir).string()
              << " within " << options.wait_s << " s: did the serving host start (its log: the job's output)?\n";
    return 1;
  }
  auto say = [](const std::string& line) { std::cout << line << std::endl; };
  for (;;) {
    std::cout << "polyak node: actors " << format_cpu_list(ids) << " of " << run_dir.string() << on_node() << " -> " << at->endpoints.weights
              << std::endl;
    Supervisor supervisor(say);
    start_actors(config, run_dir, at->endpoints, ids, options, supervisor);
    double next_look = now_seconds() + 1;
    for (;;) {
      if (stop.load()) {
        supervisor.interrupt();
        supervisor.shutdown(false);
        return 130;
      }
      const auto state = supervisor.check(now_seconds());
      if (state != Supervisor::State::kRunning) {
        supervisor.shutdown(state == Supervisor::State::kFinished);
        if (!supervisor.failure().empty()) std::cout << "polyak node: " << supervisor.failure() << std::endl;
        return state == Supervisor::State::kFinished ? 0 : 1;
      }
      if (now_seconds() >= next_look) {
        next_look = now_seconds() + 1;
        std::optional<Rendezvous> now;
        try {
          now = read_rendezvous(run_dir, config.topology.shards);
        } catch (const ConfigError& e) {
          std::cerr << "polyak node: warning: " << e.what() << "\n";
        }
        if (now && now->job == options.job && now->endpoints != at->endpoints) {
          std::cout << "polyak node: the serving host moved to " << now->endpoints.weights << "; restarting the actors"
                    << std::endl;
          at = now;
          supervisor.shutdown(false);
          break;
        }
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(50));
    }
  }
}

}  // namespace

fs::path rendezvous_path(const fs::path& run_dir) { return run_dir / "rendezvous"; }

void write_rendezvous(const fs::path& run_dir, const Rendezvous& r) {
  toml::array shards;
  for (const auto& s : r.endpoints.shards) shards.push_back(s);
  toml::table t{{"job", r.job}, {"weights", r.endpoints.weights}, {"episodes", r.endpoints.episodes}, {"shards", shards}};
  std::ostringstream text;
  text << "# where the serving host of this run listens (polyak node --serve); read by its actor hosts\n" << t << "\n";
  write_file_atomically(rendezvous_path(run_dir).string(), text.str());
}

std::optional<Rendezvous> read_rendezvous(const fs::path& run_dir, int shards) {
  const fs::path path = rendezvous_path(run_dir);
  std::ifstream in(path);
  if (!in) return std::nullopt;
  std::stringstream text;
  text << in.rdbuf();
  toml::table t;
  try {
    t = toml::parse(text.str(), path.string());
  } catch (const toml::parse_error& e) {
    throw ConfigError(path.string() + ": not a rendezvous file (" + std::string(e.description()) + ")");
  }
  Rendezvous r;
  const auto text_of = [&](const char* key) {
    const auto value = t[key].value<std::string>();
    if (!value || (std::string(key) != "job" && !is_tcp_endpoint(*value))) {
      throw ConfigError(path.string() + ": " + key + " must be " + (std::string(key) == "job" ? "a string" : "tcp://HOST:PORT"));
    }
    return *value;
  };
  r.job = text_of("job");
  r.endpoints.weights = text_of("weights");
  r.endpoints.episodes = text_of("episodes");
  const toml::array* list = t["shards"].as_array();
  if (list == nullptr || int(list->size()) != shards) {
    throw ConfigError(path.string() + ": shards must list the run's " + std::to_string(shards) + " shard endpoints");
  }
  for (const auto& s : *list) {
    const auto value = s.value<std::string>();
    if (!value || !is_tcp_endpoint(*value)) throw ConfigError(path.string() + ": shards: every entry must be tcp://HOST:PORT");
    r.endpoints.shards.push_back(*value);
  }
  return r;
}

std::string this_host_address() {
  char name[256] = {};
  if (::gethostname(name, sizeof name - 1) != 0) return "127.0.0.1";
  addrinfo hints{};
  hints.ai_family = AF_INET;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  if (::getaddrinfo(name, nullptr, &hints, &found) != 0) return "127.0.0.1";
  std::string address = "127.0.0.1";
  for (const addrinfo* a = found; a != nullptr; a = a->ai_next) {
    char text[INET_ADDRSTRLEN] = {};
    const auto* in = reinterpret_cast<const sockaddr_in*>(a->ai_addr);
    if (::inet_ntop(AF_INET, &in->sin_addr, text, sizeof text) == nullptr) continue;
    if (std::string(text).rfind("127.", 0) != 0) {
      address = text;
      break;
    }
  }
  ::freeaddrinfo(found);
  return address;
}

std::vector<int> parse_actor_ids(const std::string& text, int count) {
  std::vector<int> ids;
  try {
    ids = parse_cpu_list(text);
  } catch (const std::invalid_argument& e) {
    throw ConfigError("--actors " + clip_for_message(text) + ": " + e.what() + " (give ids such as 0,1 or 2-3)");
  }
  for (int id : ids) {
    if (id >= count) {
      throw ConfigError("--actors " + clip_for_message(text) + ": actor " + std::to_string(id) + " does not exist; the run has " +
                        std::to_string(count) + " (topology.actors), ids 0 to " + std::to_string(count - 1));
    }
  }
  return ids;
}

int run_node(const NodeOptions& options) { return options.serve ? serve(options) : actors(options); }

}  // namespace polyak::deploy
