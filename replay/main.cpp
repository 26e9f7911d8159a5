// polyak-replay: one replay shard server. Started by `polyak train`, or by hand:
//   polyak-replay --config run.toml --shard 0 --bind tcp://127.0.0.1:5600 --data-dir runs/x/replay-0
#include <CLI/CLI.hpp>

#include <atomic>
#include <cstdio>
#include <optional>

#include "actor/envs/wrappers.h"
#include "common/clock.h"
#include "common/config.h"
#include "common/csv.h"
#include "common/log.h"
#include "common/rng.h"
#include "common/security.h"
#include "common/signals.h"
#include "replay/shard_server.h"
#include "replay/value_bounds.h"

namespace {

// The shard's options from the run's configuration (sizes per shard, the environment's
// dimensions from its spec). Throws ConfigError naming what is missing.
polyak::replay::ShardOptions shard_options(const polyak::RunConfig& config, int shard, const std::string& bind,
                                           const std::string& data_dir) {
  if (shard >= config.topology.shards) {
    throw polyak::ConfigError("--shard " + std::to_string(shard) + " is out of range: topology.shards is " +
                              std::to_string(config.topology.shards));
  }
  const bool durable = config.replay.durability != polyak::Durability::kNone;
  if (durable && data_dir.empty()) {
    throw polyak::ConfigError("replay.durability is \"" + polyak::name_of(config.replay.durability) +
                              "\": give the journal's directory with --data-dir (or set replay.durability = \"none\")");
  }
  const polyak::EnvSpec env = polyak::run_env_spec(config);
  polyak::replay::ShardOptions o;
  o.index = shard;
  o.endpoint = bind;
  o.capacity = config.shard_capacity();
  o.obs_dim = env.observation.size();
  o.action_dim = env.action.size();
  o.frames = polyak::replay::frame_layout(env.observation, o.capacity, config.shard_frame_capacity(),
                                          config.actor.send_batch, config.replay.n_step);
  o.min_size = config.shard_min_size();
  o.samples_per_insert = config.replay.samples_per_insert;
  o.error_buffer = config.effective_error_buffer();
  o.rate_limit = config.replay.rate_limit;
  o.selector = config.replay.selector;
  o.priority_exponent = config.replay.priority_exponent;
  o.max_insert_batch = uint32_t(config.actor.send_batch);
  o.max_sample_batch = uint32_t(config.learner.batch_size);
  o.max_pending_inserts = uint32_t(std::max(4096, config.topology.actors * config.actor.max_in_flight * 2));
  o.max_actors = uint32_t(config.topology.actors);
  // The learner keeps `prefetch` requests in flight per shard and asks again for those a
  // shard it took for down still holds: 4x with a margin is never reached by one learner,
  // while one client flooding requests is held to it, and all clients to the total. A
  // parked request answered later is charged to the rate limiter like the learner's: the
  // total also bounds how much of the learner's budget a flood can take at once.
  o.sample_bounds.per_peer = uint32_t(4 * config.learner.prefetch + 8);
  o.sample_bounds.total = 16 * o.sample_bounds.per_peer;
  // Longer than a learner waits before it samples around a silent shard; a legitimate request
  // that expires anyway (actors slow to insert) is asked again by the sampler.
  o.sample_bounds.timeout_s = std::max(30.0, 4 * config.learner.shard_timeout_s);
  o.data_dir = durable ? data_dir : "";
  o.sync = config.replay.durability == polyak::Durability::kFsync;
  o.snapshot_every_s = config.replay.snapshot_every_s;
  o.seed = polyak::derive_seed(config.run.seed, polyak::SeedStream::kReplayShard, uint64_t(shard));
  o.bounds = polyak::replay::derive_value_bounds(env, config.replay.max_abs_reward, config.replay.max_abs_obs,
                                                 config.replay.n_step, config.learner.gamma);
  return o;
}

// Serves until stopped, appending a row of counters every second to `metrics_path` (if
// given; a restarted shard continues its predecessor's file).
void serve(polyak::replay::ShardServer& server, const std::atomic<bool>& stop, const std::string& metrics_path) {
  std::optional<polyak::CsvWriter> metrics;
  if (!metrics_path.empty()) {
    metrics.emplace(metrics_path,
                    std::initializer_list<const char*>{"uptime_s", "size", "inserts", "samples", "inserts_per_s",
                                                       "samples_per_s", "duplicates", "rejected", "insert_blocked_s",
                                                       "sample_blocked_s", "journal_bytes", "commits", "snapshots",
                                                       "memory_bytes", "refused_clients",
                                                       "resent_while_parked", "refused_samples", "expired_samples",
                                                       "pending_samples", "refused_takeovers", "rejected_values"},
                    true);
  }
  server.run(stop, [&, last_inserts = uint64_t(0), last_samples = uint64_t(0), last_t = polyak::now_seconds()](
                       const polyak::proto::ReplayStats::Reader& s) mutable {
    if (!metrics) return;
    const double t = polyak::now_seconds(), dt = std::max(1e-9, t - last_t);
    metrics->row({s.getUptimeSeconds(), double(s.getSize()), double(s.getInserts()), double(s.getSamples()),
                  double(s.getInserts() - last_inserts) / dt, double(s.getSamples() - last_samples) / dt,
                  double(s.getDuplicates()), double(s.getRejected()), s.getInsertBlockedSeconds(),
                  s.getSampleBlockedSeconds(), double(s.getJournalBytes()), double(s.getCommits()),
                  double(s.getSnapshots()), double(s.getMemoryBytes()), double(s.getRefusedClients()),
                  double(s.getResentWhileParked()), double(s.getRefusedSamples()), double(s.getExpiredSamples()),
                  double(s.getPendingSamples()), double(s.getRefusedTakeovers()),
                  double(s.getRejectedValues())});
    last_inserts = s.getInserts();
    last_samples = s.getSamples();
    last_t = t;
  });
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"polyak-replay: a replay shard server"};
  std::string config_path, bind, log_file, data_dir, metrics_path;
  int shard = 0;
  std::vector<std::string> overrides;
  app.add_option("--config", config_path, "run configuration (TOML)")->required();
  app.add_option("--shard", shard, "shard index within the run (0-based)")->check(CLI::NonNegativeNumber);
  app.add_option("--bind", bind, "endpoint to bind: tcp://HOST:PORT, ipc://PATH or inproc://NAME")->required();
  app.add_option("--data-dir", data_dir,
                 "journal and snapshots (needed unless replay.durability = \"none\"); an existing one is recovered");
  bool accept_loss = false;
  app.add_flag("--accept-loss", accept_loss,
               "start even if the journal in --data-dir is corrupt: cut it at the first bad record, keep the cut bytes "
               "as .lost files and log what was lost (without it such a shard refuses to start, naming the damage)");
  app.add_option("--metrics", metrics_path, "append a row of counters every second to this CSV file");
  app.add_option("--set", overrides, "override a config key: section.key=value");
  app.add_option("--log", log_file, "also write the log to this file");
  CLI11_PARSE(app, argc, argv);

  const auto& stop = polyak::install_stop_signals();
  polyak::init_logging("replay-" + std::to_string(shard), log_file);
  try {
    const auto config = polyak::load_config(config_path, overrides);
    polyak::replay::ShardOptions o = shard_options(config, shard, bind, data_dir);
    o.accept_loss = accept_loss;
    zmq::context_t context(1);
    const auto security = polyak::bus::Security::from_config(context, config, polyak::bus::Role::kServer);
    o.security = security.get();
    polyak::replay::ShardServer server(context, o);
    spdlog::info("serving {} (capacity {}, min size {}, samples per insert {}, error buffer {}, rate limit {}, {} selector, durability {}, |reward| <= {})",
                 server.endpoint(), o.capacity, o.min_size, o.samples_per_insert, o.error_buffer,
                 polyak::name_of(config.replay.rate_limit), polyak::name_of(o.selector),
                 polyak::name_of(config.replay.durability), o.bounds.max_abs_reward);
    serve(server, stop, metrics_path);
    const auto& c = server.counters();
    spdlog::info("stopping: {} transitions stored, {} inserted, {} sampled, {} rejected ({} for values beyond the "
                 "bounds), {} sample requests refused over the bounds, {} expired, {} duplicates, {} resent while "
                 "parked, {} snapshots, {} clients refused, {} stream takeovers refused, {} refusals unanswered",
                 server.table().size(), server.table().inserts(), c.samples, c.rejected, c.rejected_values,
                 c.refused_samples, c.expired_samples, c.duplicates, c.resent_while_parked, c.snapshots,
                 security->refused(), c.refused_takeovers, c.unanswered_refusals);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  return 0;
}
