// polyak-learner: the learner process. Started by `polyak train`, or by hand:
//   polyak-learner --config run.toml --run-dir runs/x --replay tcp://127.0.0.1:5600
//       --weights-bind tcp://127.0.0.1:5500 --episodes-bind tcp://127.0.0.1:5501
#include <CLI/CLI.hpp>
#include <cstdio>

#include "common/bus.h"
#include "common/config.h"
#include "common/log.h"
#include "common/signals.h"
#include "learner/learner.h"

int main(int argc, char** argv) {
  CLI::App app{"polyak-learner: TD3/DDPG learner"};
  std::string config_path, run_dir, replay, log_file;
  polyak::learner::LearnerEndpoints endpoints;
  std::vector<std::string> overrides;
  double start_time = 0;
  int cpu = -1;
  app.add_option("--config", config_path, "run configuration (TOML)")->required();
  app.add_option("--run-dir", run_dir, "directory for eval.csv, metrics.csv, episodes.csv, checkpoint/")->required();
  app.add_option("--replay", replay, "comma-separated replay shard endpoints, shard 0 first")->required();
  app.add_option("--weights-bind", endpoints.weights, "endpoint to bind for publishing weights (PUB)")->required();
  app.add_option("--episodes-bind", endpoints.episodes, "endpoint to bind for episode reports (PULL)")->required();
  app.add_option("--start-time", start_time, "Unix time (s) the run started; wall_s counts from it (default: now)");
  app.add_option("--cpu", cpu, "pin the learner to this CPU (-1: no pinning)");
  app.add_option("--set", overrides, "override a config key: section.key=value");
  app.add_option("--log", log_file, "also write the log to this file");
  CLI11_PARSE(app, argc, argv);

  const auto& stop = polyak::install_stop_signals();
  polyak::init_logging("learner", log_file);
  try {
    const auto config = polyak::load_config(config_path, overrides);
    endpoints.replay = polyak::bus::split_endpoints(replay);
    const auto r = polyak::learner::run_learner(config, endpoints, run_dir,
                                                start_time > 0 ? start_time : polyak::learner::unix_seconds(), cpu, stop);
    std::printf("final eval return: %.1f ± %.1f (%d episodes) after %llu env steps, %llu updates, %.1f s\n",
                r.return_mean, r.return_std, r.episodes, (unsigned long long)r.env_steps,
                (unsigned long long)r.updates, r.wall_s);
  } catch (const std::exception& e) {
    spdlog::error("{}", e.what());
    return 1;
  }
  return 0;
}
