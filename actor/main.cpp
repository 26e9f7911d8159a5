// polyak-actor: one actor process. Started by `polyak train`, or by hand:
//   polyak-actor --config run.toml --id 0 --replay tcp://127.0.0.1:5600
//       --weights tcp://127.0.0.1:5500 --episodes tcp://127.0.0.1:5501
#include <CLI/CLI.hpp>

#include "actor/actor_loop.h"
#include "common/bus.h"
#include "common/config.h"
#include "common/log.h"
#include "common/signals.h"

int main(int argc, char** argv) {
  CLI::App app{"polyak-actor: steps environments with the current policy plus noise"};
  std::string config_path, replay, log_file;
  polyak::ActorEndpoints endpoints;
  int id = 0;
  std::vector<std::string> overrides;
  app.add_option("--config", config_path, "run configuration (TOML)")->required();
  app.add_option("--id", id, "actor index within the run (0-based)")->check(CLI::NonNegativeNumber);
  app.add_option("--replay", replay, "comma-separated replay shard endpoints, shard 0 first")->required();
  app.add_option("--weights", endpoints.weights, "the learner's weights endpoint (PUB)")->required();
  app.add_option("--episodes", endpoints.episodes, "the learner's episode-report endpoint (PULL)")->required();
  app.add_option("--ack-ledger", endpoints.ack_ledger, "write one CSV line per acknowledged insert batch to this file");
  app.add_option("--set", overrides, "override a config key: section.key=value");
  app.add_option("--log", log_file, "also write the log to this file");
  CLI11_PARSE(app, argc, argv);

  const auto& stop = polyak::install_stop_signals();
  polyak::init_logging("actor-" + std::to_string(id), log_file);
  try {
    const auto config = polyak::load_config(config_path, overrides);
    endpoints.replay = polyak::bus::split_endpoints(replay);
    polyak::bus::check_endpoint(endpoints.weights);
    polyak::bus::check_endpoint(endpoints.episodes);
    polyak::run_actor(config, id, endpoints, stop);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  return 0;
}
