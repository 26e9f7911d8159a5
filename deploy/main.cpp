// polyak: the command line. Subcommands:
//   train CONFIG.toml|ENV_ID [--algo A] [--variant V] [--seed N] [--actors N] [--shards S] [--set key=value ...]
//   config CONFIG.toml|ENV_ID [--algo A] [--variant V] [--set ...] | config --reference
//   keygen PATH            (writes PATH.key and PATH.pub: a CURVE key pair)
//   replay-stats ENDPOINT [--config RUN.toml]
//   rollout --env ID [--seed N] [--state v,...] (--actions F | --random | --policy DIR | --policy-cmd CMD)
//           [--episodes N] [--max-steps N] [--frames DIR] --out FILE.csv
//   export RUN_DIR --out POLICY.onnx   (the trained actor as ONNX: observation -> action)
//   bench CONFIG.toml|ENV_ID [--algo A] [--seconds S] [--cpu N]
//   eval RUN_DIR [--episodes N] [--seed S | --seeds S1,S2,...] [--max-steps N]
//        [--video FILE.gif [--video-every K]]
//   plot RUN_DIR... [--out FILE.png] [--x env_steps|wall_s]
// Exit codes: 0 success, 1 a component or the command failed, 2 bad usage or config,
// 130 interrupted.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdlib>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iostream>

#include "actor/envs/registry.h"
#include "polyak_version.h"
#include "actor/envs/rollout.h"
#include "actor/rollout_policies.h"
#include "common/rng.h"
#include "common/security.h"
#include "deploy/bench.h"
#include "deploy/launcher.h"
#include "deploy/plot.h"
#include "learner/checkpoint.h"
#include "learner/onnx_export.h"
#include "learner/run_eval.h"
#include "replay/stats_query.h"

namespace {

int rollout(const std::string& env_id, uint64_t seed, const std::string& state, const std::string& actions, bool random,
            const std::string& policy_dir, const std::string& policy_cmd, int episodes, int max_steps, const std::string& out_path,
            const std::string& frames_dir) {
  auto env = polyak::make_env(env_id);
  const int od = env->observation_space().size();
  const int ad = env->action_space().size();
  std::unique_ptr<polyak::Policy> policy;
  if (!actions.empty()) {
    policy = std::make_unique<polyak::ActionsFilePolicy>(actions, ad);
  } else if (random) {
    policy = std::make_unique<polyak::RandomPolicy>(env->action_space(), polyak::Rng(polyak::derive_seed(seed, 7, 0)));
  } else if (!policy_dir.empty()) {
    auto p = polyak::learner::load_policy(policy_dir);
    if (p->network().input_size() != od || p->network().output_size() != ad) {
      throw std::invalid_argument("checkpoint " + policy_dir + " is for another environment (observation " +
                                  std::to_string(p->network().input_size()) + ", action " +
                                  std::to_string(p->network().output_size()) + ")");
    }
    policy = std::move(p);
  } else {
    policy = std::make_unique<polyak::CommandPolicy>(policy_cmd, od, ad);
  }
  polyak::RolloutOptions o;
  o.env_id = env_id;
  o.seed = seed;
  o.episodes = episodes;
  o.out_path = out_path;
  o.frames_dir = frames_dir;
  if (max_steps > 0) o.max_steps = max_steps;
  if (!state.empty()) {
    std::vector<double> values;
    std::stringstream ss(state);
    for (std::string cell; std::getline(ss, cell, ',');) {
      try {
        size_t used = 0;
        values.push_back(std::stod(cell, &used));
        if (used != cell.size()) throw std::invalid_argument(cell);
      } catch (const std::exception&) {
        throw std::invalid_argument("--state: '" + cell + "' is not a number");
      }
    }
    o.state = values;
  }
  std::ofstream out(out_path);
  if (!out) throw std::runtime_error("cannot write " + out_path);
  const auto summaries = polyak::run_rollout(o, *env, *policy, out);
  for (size_t i = 0; i < summaries.size(); ++i) {
    std::cout << "episode " << i << ": return " << summaries[i].episode_return << ", " << summaries[i].steps << " steps"
              << (summaries[i].terminated ? ", terminated" : summaries[i].truncated ? ", truncated" : "") << "\n";
  }
  return 0;
}

// The zoo: deploy/configs of the source tree this binary was built from, or $POLYAK_CONFIGS.
std::string zoo_dir() {
  if (const char* dir = std::getenv("POLYAK_CONFIGS"); dir != nullptr && *dir != '\0') return dir;
  return POLYAK_ZOO_DIR;
}

// A config argument is a TOML file, or an environment id whose zoo entry for `algo` (and
// `variant`) is taken. Throws ConfigError naming what exists.
std::string resolve_config(const std::string& arg, const std::string& algo, const std::string& variant) {
  const auto ids = polyak::env_ids();
  if (std::find(ids.begin(), ids.end(), arg) == ids.end()) {
    if (!variant.empty()) throw polyak::ConfigError("--variant picks a zoo entry: give an environment id, not " + arg);
    if (!std::filesystem::exists(arg)) {
      std::string known;
      for (const auto& id : ids) known += (known.empty() ? "" : ", ") + id;
      throw polyak::ConfigError(arg + " is neither a config file nor an environment id; environment ids: " + known);
    }
    return arg;
  }
  const std::filesystem::path path = std::filesystem::path(zoo_dir()) / polyak::zoo_file_name(arg, algo, variant);
  if (std::filesystem::exists(path)) return path.string();
  std::string have;
  const std::string prefix = polyak::zoo_file_name(arg, "", "");  // "pendulum-.toml"
  const std::string stem = prefix.substr(0, prefix.size() - 5);
  for (const auto& entry : std::filesystem::directory_iterator(zoo_dir())) {
    const std::string file = entry.path().filename().string();
    if (file.rfind(stem, 0) == 0) have += (have.empty() ? "" : ", ") + file;
  }
  throw polyak::ConfigError("the zoo (" + zoo_dir() + ") has no " + path.filename().string() + " for " + arg +
                            " with --algo " + algo + (variant.empty() ? "" : " --variant " + variant) +
                            (have.empty() ? "; it has nothing for this environment" : "; it has: " + have));
}

// `run_dir` is a run (its newest complete checkpoint is exported) or, as rollout --policy
// takes, a checkpoint directory itself.
int export_policy(const std::string& run_dir, const std::string& out_path) {
  namespace fs = std::filesystem;
  if (!fs::is_directory(run_dir)) throw std::invalid_argument("export: " + run_dir + " is not a directory");
  const std::string checkpoint =
      fs::exists(fs::path(run_dir) / "MANIFEST") ? run_dir : polyak::learner::newest_checkpoint(run_dir);
  if (checkpoint.empty()) throw std::runtime_error("export: " + run_dir + " holds no complete checkpoint");
  const auto policy = polyak::learner::load_policy(checkpoint);
  polyak::learner::export_onnx(*policy, out_path);
  std::cout << "wrote " << out_path << " from " << checkpoint << ": observation (batch x "
            << policy->network().input_size() << ") -> action (batch x " << policy->network().output_size() << ")\n";
  return 0;
}

int eval(const polyak::learner::RunEvalOptions& options) {
  const auto result = polyak::learner::evaluate_run(options);
  std::cout << "checkpoint " << result.checkpoint << " (" << result.env_id << ")\n";
  char line[160];
  for (const auto& e : result.episodes) {
    std::snprintf(line, sizeof line, "seed %llu episode %d: return %.3f, %d steps\n", static_cast<unsigned long long>(e.seed),
                  e.index, e.summary.episode_return, e.summary.steps);
    std::cout << line;
  }
  // Population std, as the learner's evaluator writes it to eval.csv.
  std::snprintf(line, sizeof line, "eval return: %.3f ± %.3f over %d episode%s (population std)\n", result.returns.mean,
                result.returns.std, result.returns.episodes, result.returns.episodes == 1 ? "" : "s");
  std::cout << line;
  if (!options.video_path.empty()) {
    std::snprintf(line, sizeof line, "video: %d frames of the first episode, one every %d steps, at %.3g frames per second\n",
                  result.video_frames, options.video_every, double(result.video_fps) / options.video_every);
    std::cout << "wrote " << options.video_path << "\n" << line;
  }
  return 0;
}

int plot(const std::vector<std::string>& run_dirs, std::string out, const std::string& x) {
  if (out.empty()) {
    if (run_dirs.size() > 1) {
      std::cerr << "polyak plot: with several runs, say where the plot goes: --out FILE.png\n";
      return 2;
    }
    out = (std::filesystem::path(run_dirs[0]) / "learning_curve.png").string();
  }
  std::vector<polyak::deploy::LearningCurve> runs;
  for (const auto& dir : run_dirs) runs.push_back(polyak::deploy::read_learning_curve(dir));
  const auto axis = x == "wall_s" ? polyak::deploy::XAxis::kWallSeconds : polyak::deploy::XAxis::kEnvSteps;
  polyak::deploy::plot_learning_curves(runs, axis, out);
  std::cout << "wrote " << out << " (" << runs.size() << (runs.size() == 1 ? " run" : " runs") << ")\n";
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"polyak: distributed DDPG/TD3 training"};
  app.set_version_flag("--version", std::string("polyak ") + POLYAK_VERSION);
  app.require_subcommand(1);

  auto* train = app.add_subcommand("train", "train a policy: starts replay shards, actors and the learner");
  polyak::deploy::TrainOptions t;
  int64_t seed = -1;
  int actors = 0, shards = 0;
  std::string algo = "td3", variant;
  auto* config_opt = train->add_option("config", t.config_path, "run configuration: a TOML file (e.g. deploy/configs/pendulum-td3.toml) or an environment id (e.g. Pendulum-v1), whose zoo entry deploy/configs/<task>-<algo>[-<variant>].toml is taken");
  auto* algo_opt = train->add_option("--algo", algo, "with an environment id: the zoo entry's algorithm")->check(CLI::IsMember({"td3", "ddpg"}))->capture_default_str();
  auto* variant_opt = train->add_option("--variant", variant, "with an environment id: a variant of the zoo entry (e.g. fast, per, zoo)");
  algo_opt->needs(config_opt);
  variant_opt->needs(config_opt);
  auto* resume_opt = train->add_option("--resume", t.resume_dir, "continue a stopped run from its directory (runs/NAME): replay, learner checkpoint, counters and CSV files")
                         ->check(CLI::ExistingDirectory);
  config_opt->excludes(resume_opt);
  train->add_option("--seed", seed, "run seed (overrides run.seed)")->check(CLI::NonNegativeNumber);
  train->add_option("--actors", actors, "actor processes (overrides topology.actors)")->check(CLI::PositiveNumber);
  train->add_option("--shards", shards, "replay shards (overrides topology.shards)")->check(CLI::PositiveNumber);
  train->add_option("--set", t.overrides, "override any config key: section.key=value (repeatable)");
  train->add_flag("--quiet", t.quiet, "print only the final line");
  std::string progress = "auto";
  train->add_option("--progress", progress, "auto: on a terminal one status line redrawn in place (env steps, rates, replay fill, policy lag, last eval, ETA), elsewhere that line every 5 s; always: the redrawn line even when not a terminal; never: no status, evaluations only")
      ->check(CLI::IsMember({"auto", "always", "never"}))->capture_default_str();

  auto* roll = app.add_subcommand("rollout", "run episodes and write every step to CSV");
  std::string env_id, state, actions, policy_dir, policy_cmd, out_path;
  uint64_t rseed = 0;
  bool random = false;
  int episodes = 1;
  roll->add_option("--env", env_id, "environment id")->required();
  roll->add_option("--seed", rseed, "seed of the first reset");
  roll->add_option("--state", state, "start every episode from this physical state (comma-separated)");
  auto* src_actions = roll->add_option("--actions", actions, "CSV of actions, one row per step (header row first)");
  auto* src_random = roll->add_flag("--random", random, "uniform random actions");
  auto* src_policy = roll->add_option("--policy", policy_dir, "checkpoint directory of a trained policy");
  auto* src_cmd = roll->add_option("--policy-cmd", policy_cmd, "external controller, run with sh -c (stdin: 'reset' and observations; stdout: actions)");
  src_actions->excludes(src_random, src_policy, src_cmd);
  src_random->excludes(src_policy, src_cmd);
  src_policy->excludes(src_cmd);
  roll->add_option("--episodes", episodes, "episodes to run")->check(CLI::PositiveNumber);
  int max_steps = 0;
  roll->add_option("--max-steps", max_steps, "end each episode after this many steps (default: the time limit)")->check(CLI::PositiveNumber);
  roll->add_option("--out", out_path, "output CSV")->required();
  std::string frames_dir;
  roll->add_option("--frames", frames_dir, "also write every step as a PNG frame: DIR/ep<episode>_t<step>.png (DIR is created)")
      ->option_text("DIR");

  auto* ev = app.add_subcommand("eval", "evaluate a run's trained policy without exploration noise; optionally a GIF of the first episode");
  polyak::learner::RunEvalOptions eo;
  ev->add_option("run_dir", eo.run_dir, "the run directory (runs/NAME): its config.toml and checkpoint")->required();
  ev->add_option("--episodes", eo.episodes, "episodes per seed (default: the run's eval.episodes)")->check(CLI::PositiveNumber);
  uint64_t eval_seed = 0;
  auto* eval_seed_opt = ev->add_option("--seed", eval_seed, "evaluation seed (default: the run's run.seed, so the episodes start where the learner's evaluations did)");
  auto* eval_seeds_opt = ev->add_option("--seeds", eo.seeds, "several evaluation seeds, comma-separated; N episodes each")->delimiter(',');
  eval_seed_opt->excludes(eval_seeds_opt);
  int eval_max_steps = 0;
  ev->add_option("--max-steps", eval_max_steps, "end each episode after this many steps (default: the time limit)")->check(CLI::PositiveNumber);
  ev->add_option("--video", eo.video_path, "write the first episode as an animated GIF (looping, at the environment's fps)")
      ->option_text("FILE.gif");
  ev->add_option("--video-every", eo.video_every, "keep every K-th frame of the video (smaller files; the delay grows K-fold)")
      ->check(CLI::PositiveNumber);

  auto* pl = app.add_subcommand("plot", "learning curves (evaluation return) of runs from their eval.csv, as a PNG (needs gnuplot)");
  std::vector<std::string> plot_dirs;
  std::string plot_out, plot_x = "env_steps";
  pl->add_option("run_dirs", plot_dirs, "run directories; with 2 or more, also their mean and min-max band")->required();
  pl->add_option("--out", plot_out, "output PNG (default for one run: RUN_DIR/learning_curve.png)")->option_text("FILE.png");
  pl->add_option("--x", plot_x, "x axis: env_steps or wall_s")->check(CLI::IsMember({"env_steps", "wall_s"}));

  auto* stats = app.add_subcommand("replay-stats", "print a running replay shard's counters");
  std::string stats_endpoint;
  int stats_timeout_ms = 2000;
  stats->add_option("endpoint", stats_endpoint, "the shard's endpoint (tcp://HOST:PORT or ipc://PATH)")->required();
  stats->add_option("--timeout-ms", stats_timeout_ms, "how long to wait for the answer")->check(CLI::PositiveNumber);
  std::string stats_config;
  stats->add_option("--config", stats_config, "the run's configuration: with security.curve, connect with its client key")
      ->check(CLI::ExistingFile);

  auto* show_config = app.add_subcommand("config", "print a resolved configuration (every key, with its doc), or the reference of all keys");
  std::string show_path, show_algo = "td3", show_variant;
  std::vector<std::string> show_overrides;
  bool reference = false;
  auto* show_path_opt = show_config->add_option("config", show_path, "a TOML file or an environment id (as for train)");
  show_config->add_option("--algo", show_algo, "with an environment id: the zoo entry's algorithm")->check(CLI::IsMember({"td3", "ddpg"}));
  show_config->add_option("--variant", show_variant, "with an environment id: a variant of the zoo entry");
  show_config->add_option("--set", show_overrides, "override a key: section.key=value (repeatable)");
  show_config->add_flag("--reference", reference, "print the reference of every key as Markdown instead")->excludes(show_path_opt);

  auto* bench = app.add_subcommand("bench", "measure a configuration's learner update and actor step rates on this machine, and what they mean for the run's wall time");
  std::string bench_path, bench_algo = "td3", bench_variant;
  std::vector<std::string> bench_overrides;
  double bench_seconds = 2.0;
  int bench_cpu = 0;
  bench->add_option("config", bench_path, "a TOML file or an environment id (as for train)")->required();
  bench->add_option("--algo", bench_algo, "with an environment id: the zoo entry's algorithm")->check(CLI::IsMember({"td3", "ddpg"}));
  bench->add_option("--variant", bench_variant, "with an environment id: a variant of the zoo entry");
  bench->add_option("--set", bench_overrides, "override a key: section.key=value (repeatable)");
  bench->add_option("--seconds", bench_seconds, "how long each measurement runs")->check(CLI::Range(0.05, 600.0))->capture_default_str();
  bench->add_option("--cpu", bench_cpu, "CPU the update runs pinned to, as the learner's (-1: not pinned)")->check(CLI::Range(-1, 4095))->capture_default_str();

  auto* keygen = app.add_subcommand("keygen", "write a CURVE key pair: PATH.key (secret, mode 0600) and PATH.pub");
  std::string key_path;
  keygen->add_option("path", key_path, "where to write, without extension (e.g. keys/actor)")->required();

  auto* exp = app.add_subcommand("export", "write a run's trained actor as an ONNX model: raw observation -> environment action");
  std::string export_dir, export_out;
  exp->add_option("run_dir", export_dir, "the run's directory (runs/NAME; its newest complete checkpoint) or a checkpoint directory")
      ->required();
  exp->add_option("--out", export_out, "the ONNX file to write, e.g. policy.onnx")->required();

  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version end here too (exit 0); every usage error exits 2, as documented,
    // not with CLI11's own codes (100 and up).
    return app.exit(e) == 0 ? 0 : 2;
  }

  try {
    if (train->parsed()) {
      if (t.config_path.empty() && t.resume_dir.empty()) {
        std::cerr << "polyak train: give a CONFIG.toml to start a run, or --resume RUN_DIR to continue one\n";
        return 2;
      }
      if (!t.config_path.empty()) t.config_path = resolve_config(t.config_path, algo, variant);
      for (int i = 0; i < argc; ++i) t.command_line += (i ? " " : "") + std::string(argv[i]);
      t.code_version = POLYAK_VERSION;
      t.progress = polyak::deploy::parse_progress_mode(progress);
      if (seed >= 0) t.overrides.push_back("run.seed=" + std::to_string(seed));
      if (actors > 0) t.overrides.push_back("topology.actors=" + std::to_string(actors));
      if (shards > 0) t.overrides.push_back("topology.shards=" + std::to_string(shards));
      return polyak::deploy::train(t);
    }
    if (stats->parsed()) {
      if (stats_config.empty()) {
        std::cout << polyak::replay::query_stats(stats_endpoint, stats_timeout_ms);
      } else {
        const auto config = polyak::load_config(stats_config);
        std::cout << polyak::replay::query_stats(stats_endpoint, stats_timeout_ms, &config);
      }
      return 0;
    }
    if (show_config->parsed()) {
      if (reference) {
        std::cout << polyak::config_reference();
        return 0;
      }
      if (show_path.empty()) {
        std::cerr << "polyak config: give a CONFIG.toml or an environment id, or --reference\n";
        return 2;
      }
      std::cout << polyak::to_toml(polyak::load_config(resolve_config(show_path, show_algo, show_variant), show_overrides));
      return 0;
    }
    if (bench->parsed()) {
      const auto config = polyak::load_config(resolve_config(bench_path, bench_algo, bench_variant), bench_overrides);
      std::cout << polyak::deploy::format_bench(config, polyak::deploy::bench_config(config, bench_seconds, bench_cpu));
      return 0;
    }
    if (keygen->parsed()) {
      polyak::bus::write_keypair(key_path, polyak::bus::generate_keypair());
      std::cout << "wrote " << key_path << ".key (secret: keep it private) and " << key_path
                << ".pub (public: copy it into the servers' security.allowed_clients directory)\n";
      return 0;
    }
    if (ev->parsed()) {
      if (eval_seed_opt->count() > 0) eo.seeds = {eval_seed};
      if (eval_max_steps > 0) eo.max_steps = eval_max_steps;
      return eval(eo);
    }
    if (pl->parsed()) return plot(plot_dirs, plot_out, plot_x);
    if (roll->parsed()) {
      if (actions.empty() && !random && policy_dir.empty() && policy_cmd.empty()) {
        std::cerr << "polyak rollout: choose one action source: --actions FILE.csv, --random, --policy DIR or --policy-cmd CMD\n";
        return 2;
      }
      return rollout(env_id, rseed, state, actions, random, policy_dir, policy_cmd, episodes, max_steps, out_path, frames_dir);
    }
    if (exp->parsed()) return export_policy(export_dir, export_out);
  } catch (const polyak::ConfigError& e) {
    std::cerr << "polyak: " << e.what() << "\n";
    return 2;
  } catch (const std::invalid_argument& e) {
    std::cerr << "polyak: " << e.what() << "\n";
    return 2;
  } catch (const std::exception& e) {
    std::cerr << "polyak: " << e.what() << "\n";
    return 1;
  }
  return 0;
}
