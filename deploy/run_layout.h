// RunLayout: the shape of one run with nothing started yet. Its directory and files
// (runs/<name>/: config.toml as resolved, secret (without CURVE: the run secret every role
// presents, mode 0600, common/security.h), command.txt, version.txt, logs/<role>.log, the
// CSV files its learner writes), the endpoints its processes bind and connect, the CPUs they
// run on, and each role's command line. The local launcher (deploy/launcher.h) starts these
// command lines as child processes on this host; another backend (a batch scheduler such as
// Slurm) can take the same layout and command lines and start them elsewhere: nothing here
// forks.
#pragma once

#include <filesystem>
#include <optional>
#include <string>
#include <vector>

#include "common/affinity.h"
#include "common/config.h"

namespace polyak::deploy {

// A private directory for ipc:// sockets: mkdtemp under the temporary directory (mode 0700,
// a name nobody had, never an existing directory). Removed with its sockets by the
// destructor. Movable, not copyable.
class IpcDirectory {
 public:
  IpcDirectory();  // throws std::system_error when mkdtemp fails
  ~IpcDirectory();
  IpcDirectory(IpcDirectory&& other) noexcept : path_(std::move(other.path_)) { other.path_.clear(); }
  IpcDirectory& operator=(IpcDirectory&&) = delete;
  IpcDirectory(const IpcDirectory&) = delete;
  IpcDirectory& operator=(const IpcDirectory&) = delete;
  const std::filesystem::path& path() const { return path_; }

 private:
  std::filesystem::path path_;
};

// Where the roles meet: the learner binds weights (PUB) and episodes (PULL), shard s binds shards[s].
struct Endpoints {
  std::string weights, episodes;
  std::vector<std::string> shards;
  std::string shard_list() const;  // comma-separated, shard 0 first
  bool operator==(const Endpoints&) const = default;
};

// One process of the run: its name, its command line, the CPUs it may run on.
struct RoleCommand {
  std::string role;  // "replay-0", "learner", "actor-1": also its log's name
  std::vector<std::string> argv;
  std::vector<int> cpus;
};

struct LayoutOptions {
  bool resume = false;        // the run directory exists: continue it (append to its files)
  std::string command_line;   // appended to command.txt
  std::string code_version;   // appended to version.txt
  std::string bin_dir;        // where polyak-replay, polyak-learner and polyak-actor are
  double start_unix = 0;      // when this launch began (Unix seconds)
  bool accept_loss = false;   // the shards start past a corrupt journal (polyak-replay --accept-loss)
  // A host's share of a run laid out before (deploy/node.h): the directory and its files
  // exist and are left alone (only command.txt is appended to), and the endpoints are these
  // when given, else free ports on network.host.
  bool join = false;
  std::optional<Endpoints> endpoints;
};

class RunLayout {
 public:
  // Makes runs_dir/<name>/ with logs/ and writes config.toml, command.txt and version.txt
  // (and, without CURVE, the run secret, reused on resume: config.toml names it);
  // makes the endpoints (a fresh IpcDirectory, or free TCP ports on network.host). Throws
  // ConfigError when a new run's directory already holds a run. With options.join, writes
  // nothing but a line of command.txt.
  RunLayout(const RunConfig& config, const LayoutOptions& options, CpuPlacement cpus);

  const RunConfig& config() const { return config_; }
  const std::filesystem::path& run_dir() const { return run_dir_; }
  std::string config_path() const { return (run_dir_ / "config.toml").string(); }
  std::string logs_dir() const { return (run_dir_ / "logs").string(); }
  std::string log_path(const std::string& role) const { return logs_dir() + "/" + role + ".log"; }
  std::string csv_path(const std::string& name) const { return (run_dir_ / (name + ".csv")).string(); }
  const Endpoints& endpoints() const { return endpoints_; }
  const CpuPlacement& cpus() const { return cpus_; }
  // The run's t = 0 in Unix seconds; on resume as far back as its metrics had got.
  double start_unix() const { return start_unix_; }

  RoleCommand replay_command(int shard) const;
  RoleCommand learner_command() const;
  RoleCommand actor_command(int actor) const;

 private:
  RunConfig config_;
  std::string bin_dir_;
  std::filesystem::path run_dir_;
  double start_unix_ = 0;
  std::optional<IpcDirectory> ipc_dir_;
  Endpoints endpoints_;
  CpuPlacement cpus_;
  bool accept_loss_ = false;
};

// The run directory a config names: runs_dir/name, or a name made of the environment,
// algorithm, seed, local time and pid when run.name is empty.
std::filesystem::path run_directory(const RunConfig& config);

}  // namespace polyak::deploy
