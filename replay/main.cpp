// polyak-replay: one replay shard server. Started by `polyak train`, or by hand:
//   polyak-replay --config run.toml --shard 0 --bind tcp://127.0.0.1:5600
#include <CLI/CLI.hpp>

#include "actor/envs/registry.h"
#include "common/config.h"
#include "common/log.h"
#include "common/rng.h"
#include "common/signals.h"
#include "replay/shard_server.h"

int main(int argc, char** argv) {
  CLI::App app{"polyak-replay: a replay shard server"};
  std::string config_path, bind, log_file;
  int shard = 0;
  std::vector<std::string> overrides;
  app.add_option("--config", config_path, "run configuration (TOML)")->required();
  app.add_option("--shard", shard, "shard index within the run (0-based)")->check(CLI::NonNegativeNumber);
  app.add_option("--bind", bind, "endpoint to bind: tcp://HOST:PORT, ipc://PATH or inproc://NAME")->required();
  app.add_option("--set", overrides, "override a config key: section.key=value");
  app.add_option("--log", log_file, "also write the log to this file");
  CLI11_PARSE(app, argc, argv);

  const auto& stop = polyak::install_stop_signals();
  polyak::init_logging("replay-" + std::to_string(shard), log_file);
  try {
    const auto config = polyak::load_config(config_path, overrides);
    if (shard >= config.topology.shards) {
      throw polyak::ConfigError("--shard " + std::to_string(shard) + " is out of range: topology.shards is " +
                                std::to_string(config.topology.shards));
    }
    const auto env = polyak::make_env(config.run.env);
    polyak::replay::ShardOptions o;
    o.index = shard;
    o.endpoint = bind;
    o.capacity = config.shard_capacity();
    o.obs_dim = env->observation_space().size();
    o.action_dim = env->action_space().size();
    o.min_size = config.shard_min_size();
    o.samples_per_insert = config.replay.samples_per_insert;
    o.error_buffer = config.effective_error_buffer();
    o.max_insert_batch = uint32_t(config.actor.send_batch);
    o.max_sample_batch = uint32_t(config.learner.batch_size);
    o.seed = polyak::derive_seed(config.run.seed, 2, uint64_t(shard));
    zmq::context_t context(1);
    polyak::replay::ShardServer server(context, o);
    spdlog::info("serving {} (capacity {}, min size {}, samples per insert {}, error buffer {})",
                 server.endpoint(), o.capacity, o.min_size, o.samples_per_insert, o.error_buffer);
    server.run(stop);
    const auto& c = server.counters();
    spdlog::info("stopping: {} transitions stored, {} inserted, {} sampled, {} rejected, {} duplicates",
                 server.table().size(), server.table().inserts(), c.samples, c.rejected, c.duplicates);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  return 0;
}
