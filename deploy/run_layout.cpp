#include "deploy/run_layout.h"

#include <stdlib.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <ctime>
#include <fstream>
#include <sstream>
#include <system_error>
#include <zmq.hpp>

#include "common/atomic_file.h"
#include "common/csv.h"
#include "common/security.h"

namespace polyak::deploy {
namespace fs = std::filesystem;
namespace {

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

// ipc sockets in a private directory, or tcp ports on network.host.
Endpoints make_endpoints(const RunConfig& config, const IpcDirectory* ipc) {
  Endpoints e;
  if (ipc != nullptr) {
    e.weights = "ipc://" + (ipc->path() / "weights").string();
    e.episodes = "ipc://" + (ipc->path() / "episodes").string();
    for (int s = 0; s < config.topology.shards; ++s) e.shards.push_back("ipc://" + (ipc->path() / ("replay-" + std::to_string(s))).string());
    return e;
  }
  const std::string& h = config.network.host;
  auto port = [&](int i) { return config.network.base_port > 0 ? config.network.base_port + i : free_port(h); };
  e.weights = "tcp://" + h + ":" + std::to_string(port(0));
  e.episodes = "tcp://" + h + ":" + std::to_string(port(1));
  for (int s = 0; s < config.topology.shards; ++s) e.shards.push_back("tcp://" + h + ":" + std::to_string(port(2 + s)));
  return e;
}

// The largest wall_s in column `column` of a run's CSV file (nullopt without one). Throws
// ConfigError naming the file, line and column of a wall_s that is not a number.
std::optional<double> last_wall_s(const fs::path& path, std::size_t column) {
  std::ifstream in(path);
  if (!in) return std::nullopt;
  CsvReader reader(in, path.string());
  std::vector<std::string_view> cells;
  std::optional<double> last;
  while (reader.next_row(cells)) {
    if (cells.size() <= column || cells[column] == "wall_s") continue;  // the header
    const std::optional<double> wall = parse_finite_double(cells[column]);
    if (!wall) {
      throw ConfigError(path.string() + ":" + std::to_string(reader.line_number()) + ":" + std::to_string(column + 1) +
                        ": wall_s '" + clip_for_message(cells[column]) + "' is not a number; the run's " +
                        path.filename().string() + " is damaged there: remove or repair that line to resume");
    }
    last = std::max(last.value_or(*wall), *wall);
  }
  return last;
}

// wall_s continues on resume: the run's clock starts as far back as any of its records had
// got (metrics.csv, and eval.csv, whose final evaluation an interrupt can write after the
// last metrics row).
double resumed_start(const fs::path& run_dir, double start_unix) {
  std::optional<double> last = last_wall_s(run_dir / "metrics.csv", 0);
  if (const auto eval = last_wall_s(run_dir / "eval.csv", 2)) last = std::max(last.value_or(*eval), *eval);
  return last ? start_unix - *last : start_unix;
}

// The run's secret file, as an absolute path for config.toml: a new one for a new run (one
// left by a start that never got to run is replaced), the same on resume after checking its
// owner and mode (made if a run from before secrets has none). Throws ConfigError.
std::string run_secret(const fs::path& run_dir, bool resume) {
  const std::string path = (fs::absolute(run_dir) / "secret").lexically_normal().string();
  try {
    std::error_code ec;
    if (!resume) fs::remove(path, ec);  // a symlink is removed, never followed
    if (!fs::exists(fs::symlink_status(path, ec))) bus::write_run_secret(path);
    (void)bus::read_run_secret(path);
  } catch (const std::runtime_error& e) {
    throw ConfigError(std::string("security.secret_file: ") + e.what());
  }
  return path;
}

}  // namespace

IpcDirectory::IpcDirectory() {
  std::string pattern = (fs::temp_directory_path() / "polyak-XXXXXX").string();
  if (::mkdtemp(pattern.data()) == nullptr) {
    throw std::system_error(errno, std::generic_category(), "cannot create a directory for the ipc sockets (" + pattern + ")");
  }
  path_ = pattern;
}

IpcDirectory::~IpcDirectory() {
  std::error_code ignored;
  if (!path_.empty()) fs::remove_all(path_, ignored);
}

std::string Endpoints::shard_list() const {
  std::string list;
  for (const auto& s : shards) list += (list.empty() ? "" : ",") + s;
  return list;
}

fs::path run_directory(const RunConfig& config) {
  const std::string name = config.run.name.empty()
      ? config.run.env + "-" + name_of(config.run.algo) + "-s" + std::to_string(config.run.seed) + "-" + timestamp() + "-" + std::to_string(getpid())
      : config.run.name;
  return fs::path(config.run.runs_dir) / name;
}

RunLayout::RunLayout(const RunConfig& config, const LayoutOptions& options, CpuPlacement cpus)
    : config_(config), bin_dir_(options.bin_dir), run_dir_(run_directory(config)), cpus_(std::move(cpus)),
      accept_loss_(options.accept_loss) {
  start_unix_ = options.resume ? resumed_start(run_dir_, options.start_unix) : options.start_unix;
  if (options.join) {
    std::ofstream(run_dir_ / "command.txt", std::ios::app) << options.command_line << "\n";
    endpoints_ = options.endpoints ? *options.endpoints : make_endpoints(config_, nullptr);
    return;
  }
  if (!options.resume && fs::exists(run_dir_ / "eval.csv")) {
    throw ConfigError("run directory " + run_dir_.string() +
                      " already holds a run; choose another run.name (--set run.name=NAME) or remove it");
  }
  fs::create_directories(run_dir_ / "logs");
  if (!config_.security.curve) config_.security.secret_file = run_secret(run_dir_, options.resume);
  const auto mode = options.resume ? std::ios::app : std::ios::trunc;
  write_file_atomically(config_path(), to_toml(config_));
  std::ofstream(run_dir_ / "command.txt", mode) << options.command_line << "\n";
  std::ofstream(run_dir_ / "version.txt", mode) << options.code_version << "\n";
  if (config_.network.transport == Transport::kIpc) ipc_dir_.emplace();
  endpoints_ = make_endpoints(config_, ipc_dir_ ? &*ipc_dir_ : nullptr);
}

RoleCommand RunLayout::replay_command(int shard) const {
  const std::string role = "replay-" + std::to_string(shard);
  RoleCommand c{role,
                {bin_dir_ + "/polyak-replay", "--config", config_path(), "--shard", std::to_string(shard), "--bind",
                 endpoints_.shards.at(size_t(shard)), "--metrics", csv_path(role)},
                cpus_.others};
  if (config_.replay.durability != Durability::kNone) {
    c.argv.push_back("--data-dir");
    c.argv.push_back((run_dir_ / role).string());
    if (accept_loss_) c.argv.push_back("--accept-loss");
  }
  return c;
}

// The learner process may use the whole set: it pins its update thread to its core itself
// (--cpu) and keeps its replay I/O thread off that core.
RoleCommand RunLayout::learner_command() const {
  std::ostringstream t0;
  t0.precision(17);
  t0 << start_unix_;
  return {"learner",
          {bin_dir_ + "/polyak-learner", "--config", config_path(), "--run-dir", run_dir_.string(), "--replay",
           endpoints_.shard_list(), "--weights-bind", endpoints_.weights, "--episodes-bind", endpoints_.episodes,
           "--start-time", t0.str(), "--cpu", std::to_string(cpus_.learner)},
          cpus_.allowed};
}

RoleCommand RunLayout::actor_command(int actor) const {
  RoleCommand c{"actor-" + std::to_string(actor),
                {bin_dir_ + "/polyak-actor", "--config", config_path(), "--id", std::to_string(actor), "--replay",
                 endpoints_.shard_list(), "--weights", endpoints_.weights, "--episodes", endpoints_.episodes},
                cpus_.others};
  if (config_.actor.ack_ledger) {
    c.argv.push_back("--ack-ledger");
    c.argv.push_back(csv_path("acks-" + std::to_string(actor)));
  }
  return c;
}

}  // namespace polyak::deploy
