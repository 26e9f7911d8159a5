// polyak: the command line. Subcommands:
//   train CONFIG.toml|ENV_ID [--algo A] [--variant V] [--seed N] [--actors N] [--shards S] [--cpus LIST] [--set key=value ...]
//   config CONFIG.toml|ENV_ID [--algo A] [--variant V] [--set ...] | config --reference
//   keygen PATH            (writes PATH.key and PATH.pub: a CURVE key pair)
//   replay-stats ENDPOINT [--config RUN.toml]
//   rollout --env ID [--seed N] [--state v,...] (--actions F | --random | --policy DIR | --policy-cmd CMD)
//           [--episodes N] [--max-steps N] [--frames DIR] [--no-obs] [--obs-png DIR] --out FILE.csv
//   export RUN_DIR --out POLICY.onnx   (the trained actor as ONNX: observation -> action)
//   bench CONFIG.toml|ENV_ID [--algo A] [--seconds S] [--cpu N]
//   eval RUN_DIR [--episodes N] [--seed S | --seeds S1,S2,...] [--max-steps N] [--checkpoint latest|best]
//        [--video FILE.gif [--video-every K]]
//   plot RUN_DIR... [--out FILE.png] [--x env_steps|wall_s]
// Exit codes: 0 success, 1 a component or the command failed, 2 bad usage or config,
// 130 interrupted.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdlib>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <iostream>
#include <memory>
#include <string_view>

#include "actor/envs/registry.h"
#include "polyak_version.h"
#include "actor/envs/rollout.h"
#include "actor/envs/wrappers.h"
#include "actor/rollout_policies.h"
#include "common/config.h"
#include "common/rng.h"
#include "common/security.h"
#include "deploy/bench.h"
#include "deploy/launcher.h"
#include "deploy/node.h"
#include "deploy/plot.h"
#include "deploy/slurm/slurm.h"
#include "learner/checkpoint.h"
#include "learner/onnx_export.h"
#include "learner/run_eval.h"
#include "replay/stats_query.h"

namespace {

// Integer options say their own range: CLI11's PositiveNumber would print its bound, the
// largest double, as a 309-digit number. 2^31 - 1 is what an int option can hold.
const CLI::Range kPositive(1, 2147483647);
const CLI::Range kSeed(int64_t{0}, int64_t{9223372036854775807});

int rollout(const std::string& env_id, uint64_t seed, const std::string& state, const std::string& actions, bool random,
            const std::string& policy_dir, const std::string& policy_cmd, int episodes, int max_steps, const std::string& out_path,
            const std::string& frames_dir, bool no_obs, const std::string& obs_png_dir, const polyak::WrapperOptions& wrap) {
  // A wrapped id ("Pendulum-v1+stack4", as checkpoints record a run's environment) or the
  // flags, not both: the id's wrappers would end up inside the flags'.
  if (polyak::parse_wrapped_id(env_id).options.any() && wrap.any()) {
    throw std::invalid_argument("rollout: --env " + env_id + " names its wrappers already; give them there or as flags, not both");
  }
  auto env = wrap.any() ? polyak::wrap_env(polyak::make_env(env_id), wrap) : polyak::make_wrapped_env(env_id);
  const int od = env->observation_space().size();
  const int ad = env->action_space().size();
  std::unique_ptr<polyak::Policy> policy;
  if (!actions.empty()) {
    policy = std::make_unique<polyak::ActionsFilePolicy>(actions, ad);
  } else if (random) {
    policy = std::make_unique<polyak::RandomPolicy>(env->action_space(), polyak::Rng(polyak::derive_seed(seed, polyak::SeedStream::kRolloutRandomPolicy, 0)));
  } else if (!policy_dir.empty()) {
    auto p = polyak::learner::load_policy(policy_dir);
    if (p->network().input_size() != od || p->action_space().size() != ad) {
      throw std::invalid_argument("checkpoint " + policy_dir + " is for another environment (observation " +
                                  std::to_string(p->network().input_size()) + ", action " +
                                  std::to_string(p->action_space().size()) + ")");
    }
    policy = std::move(p);
  } else {
    policy = std::make_unique<polyak::CommandPolicy>(policy_cmd, od, ad);
  }
  polyak::RolloutOptions o;
  o.env_id = env->id();  // with wrappers, e.g. "CarRacing-v3+gray"
  o.seed = seed;
  o.episodes = episodes;
  o.out_path = out_path;
  o.frames_dir = frames_dir;
  o.write_observations = !no_obs;
  o.obs_png_dir = obs_png_dir;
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
  if (!out) throw std::runtime_error("cannot write " + out_path + ": " + std::strerror(errno));
  const auto summaries = polyak::run_rollout(o, *env, *policy, out);
  for (size_t i = 0; i < summaries.size(); ++i) {
    std::cout << "episode " << i << ": return " << summaries[i].episode_return << ", " << summaries[i].steps << " steps"
              << (summaries[i].terminated ? ", terminated" : summaries[i].truncated ? ", truncated" : "") << "\n";
  }
  return 0;
}

// Every run.algo name (common/config_enums.h), for --algo.
std::vector<std::string> algo_names() {
  const auto& names = polyak::EnumNames<polyak::Algo>::names;
  return {names.begin(), names.end()};
}

// The zoo: deploy/configs of the source tree this binary was built from, or $POLYAK_CONFIGS.
std::string zoo_dir() {
  if (const char* dir = std::getenv("POLYAK_CONFIGS"); dir != nullptr && *dir != '\0') return dir;
  return POLYAK_ZOO_DIR;
}

// A config argument is a TOML file, or an environment id whose zoo entry for `algo` (and
// `variant`) is taken. Without an algorithm: td3, or with a variant the one algorithm that
// has an entry with that variant (`polyak train BipedalWalker-v3 --variant fast` takes the
// task's fast entry, whichever algorithm it is). Throws ConfigError naming what exists.
std::string resolve_config(const std::string& arg, std::string algo, const std::string& variant) {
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
  if (algo.empty() && !variant.empty()) {
    std::vector<std::string> with_variant;
    for (const std::string& name : algo_names()) {
      if (std::filesystem::exists(std::filesystem::path(zoo_dir()) / polyak::zoo_file_name(arg, name, variant))) {
        with_variant.push_back(name);
      }
    }
    if (with_variant.size() == 1) algo = with_variant[0];
    if (with_variant.size() > 1) {
      std::string files;
      for (const auto& name : with_variant) files += (files.empty() ? "" : ", ") + polyak::zoo_file_name(arg, name, variant);
      throw polyak::ConfigError("the zoo has a --variant " + variant + " entry for " + arg + " for several algorithms (" +
                                files + "): choose one with --algo");
    }
  }
  if (algo.empty()) algo = "td3";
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
            << policy->network().input_size() << ") -> action (batch x " << policy->action_space().size() << ")\n";
  return 0;
}

int eval(const polyak::learner::RunEvalOptions& options) {
  const auto result = polyak::learner::evaluate_run(options);
  std::cout << "checkpoint " << result.checkpoint << " (" << result.env_id << ")\n";
  char line[160];
  for (const auto& e : result.episodes) {
    const std::string which = e.seed ? "seed " + std::to_string(*e.seed) : std::string("fresh");
    std::snprintf(line, sizeof line, "%s episode %d: return %.3f, %d steps\n", which.c_str(), e.index,
                  e.summary.episode_return, e.summary.steps);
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

int plot(const std::vector<std::string>& run_dirs, std::string out, const std::string& x, bool no_mean) {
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
  polyak::deploy::plot_learning_curves(runs, axis, out, !no_mean);
  std::cout << "wrote " << out << " (" << runs.size() << (runs.size() == 1 ? " run" : " runs") << ")\n";
  return 0;
}

// A subcommand: its CLI11 app, and what runs it once the command line is parsed. Each
// add_* function below declares one subcommand's options (kept alive by the runner).
struct Subcommand {
  CLI::App* app;
  std::function<int()> run;
};

Subcommand add_train(CLI::App& app, int argc, char** argv) {
  struct Args {
    polyak::deploy::TrainOptions t;
    int64_t seed = -1;
    int actors = 0, shards = 0;
    std::string algo, variant, progress = "auto";
  };
  auto a = std::make_shared<Args>();
  auto* train = app.add_subcommand("train", "train a policy: starts replay shards, actors and the learner");
  auto* config_opt = train->add_option("config", a->t.config_path, "run configuration: a TOML file (e.g. deploy/configs/pendulum-td3.toml) or an environment id (e.g. Pendulum-v1), whose zoo entry deploy/configs/<task>-<algo>[-<variant>].toml is taken");
  auto* algo_opt = train->add_option("--algo", a->algo, "with an environment id: the zoo entry's algorithm (default: td3, or with --variant the one algorithm whose entry has that variant)")->check(CLI::IsMember(algo_names()));
  auto* variant_opt = train->add_option("--variant", a->variant, "with an environment id: a variant of the zoo entry (e.g. fast, per, zoo)");
  algo_opt->needs(config_opt);
  variant_opt->needs(config_opt);
  auto* resume_opt = train->add_option("--resume", a->t.resume_dir, "continue a stopped run from its directory (runs/NAME): replay, learner checkpoint, counters and CSV files")
                         ->check(CLI::ExistingDirectory);
  config_opt->excludes(resume_opt);
  train->add_flag("--accept-loss", a->t.accept_loss, "with --resume: start the replay shards even if a journal is corrupt, cutting it at the first bad record (the cut bytes are kept as .lost files, the loss is logged); without it such a shard refuses to start and the run ends naming the damage")
      ->needs(resume_opt);
  train->add_option("--seed", a->seed, "run seed (overrides run.seed)")->check(kSeed);
  train->add_option("--actors", a->actors, "actor processes (overrides topology.actors)")->check(CLI::Range(1, 256));
  train->add_option("--shards", a->shards, "replay shards (overrides topology.shards)")->check(CLI::Range(1, 64));
  train->add_option("--cpus", a->t.cpus, "run inside these CPUs, e.g. 2,3 or 0-3 (default: all this process may use); the learner gets one of them to itself, the other processes the rest")
      ->option_text("LIST");
  train->add_option("--set", a->t.overrides, "override any config key: section.key=value (repeatable)");
  train->add_flag("--quiet", a->t.quiet, "print only the final line");
  train->add_option("--progress", a->progress, "auto: on a terminal one status line redrawn in place (env steps, rates, replay fill, policy lag, last eval, ETA), elsewhere that line every 5 s; always: the redrawn line even when not a terminal; never: no status, evaluations only")
      ->check(CLI::IsMember({"auto", "always", "never"}))->capture_default_str();
  std::string command_line;
  for (int i = 0; i < argc; ++i) command_line += (i ? " " : "") + std::string(argv[i]);
  return {train, [a, command_line] {
            auto& t = a->t;
            if (t.config_path.empty() && t.resume_dir.empty()) {
              std::cerr << "polyak train: give a CONFIG.toml to start a run, or --resume RUN_DIR to continue one\n";
              return 2;
            }
            if (!t.config_path.empty()) t.config_path = resolve_config(t.config_path, a->algo, a->variant);
            t.command_line = command_line;
            t.code_version = POLYAK_VERSION;
            t.progress = polyak::deploy::parse_progress_mode(a->progress);
            if (a->seed >= 0) t.overrides.push_back("run.seed=" + std::to_string(a->seed));
            if (a->actors > 0) t.overrides.push_back("topology.actors=" + std::to_string(a->actors));
            if (a->shards > 0) t.overrides.push_back("topology.shards=" + std::to_string(a->shards));
            return polyak::deploy::train(t);
          }};
}

Subcommand add_slurm(CLI::App& app, int argc, char** argv) {
  struct Args {
    polyak::deploy::SlurmOptions s;
    int64_t seed = -1;
    int actors = 0, shards = 0;
    bool no_curve = false, no_submit = false;
    std::string algo, variant;
  };
  auto a = std::make_shared<Args>();
  auto* slurm = app.add_subcommand("slurm", "train on a Slurm cluster: writes the run's sbatch script (a heterogeneous job: shards and learner on one node, actors on others) and submits it");
  auto* config_opt = slurm->add_option("config", a->s.train.config_path, "run configuration: a TOML file or an environment id (its zoo entry), as for `polyak train`");
  slurm->add_option("--algo", a->algo, "with an environment id: the zoo entry's algorithm")->check(CLI::IsMember(algo_names()))->needs(config_opt);
  slurm->add_option("--variant", a->variant, "with an environment id: a variant of the zoo entry")->needs(config_opt);
  auto* resume_opt = slurm->add_option("--resume", a->s.train.resume_dir, "submit a stopped Slurm run again (its RUN/slurm/job.sh): it continues from its checkpoint")
                         ->check(CLI::ExistingDirectory);
  config_opt->excludes(resume_opt);
  slurm->add_option("--actor-nodes", a->s.actor_nodes, "nodes for the actors (component 1 of the job; the shards and the learner get one node of their own)")
      ->check(CLI::Range(1, 1024))->capture_default_str()->excludes(resume_opt);
  slurm->add_option("--seed", a->seed, "run seed (overrides run.seed)")->check(kSeed)->excludes(resume_opt);
  slurm->add_option("--actors", a->actors, "actor processes in all (overrides topology.actors), spread over the actor nodes")->check(CLI::Range(1, 256))->excludes(resume_opt);
  slurm->add_option("--shards", a->shards, "replay shards (overrides topology.shards)")->check(CLI::Range(1, 64))->excludes(resume_opt);
  slurm->add_option("--server-cpus", a->s.server_cpus, "CPUs of the shards' and learner's task (default: shards + 1, at least 2)")->check(CLI::Range(1, 4096))->excludes(resume_opt);
  slurm->add_option("--actor-cpus", a->s.actor_cpus, "CPUs of each actor node's task (default: its share of the actors)")->check(CLI::Range(1, 4096))->excludes(resume_opt);
  slurm->add_option("--sbatch-arg", a->s.sbatch_args, "one more #SBATCH option for both components, as --name=value (repeatable), e.g. --sbatch-arg=--partition=cpu --sbatch-arg=--time=4:00:00")
      ->excludes(resume_opt);
  slurm->add_option("--host", a->s.host, "the address the actor nodes reach the serving node at (default: the one its host name resolves to)")->excludes(resume_opt);
  slurm->add_option("--set", a->s.train.overrides, "override any config key: section.key=value (repeatable)")->excludes(resume_opt);
  slurm->add_flag("--no-curve", a->no_curve, "no CURVE keys: connections carry the run secret (RUN/secret) in the clear; only on a network nobody else reaches")->excludes(resume_opt);
  slurm->add_flag("--no-submit", a->no_submit, "write RUN/slurm/job.sh and stop (submit it with sbatch)");
  slurm->add_flag("--wait", a->s.wait, "wait for the job to end (sbatch --wait) and exit with its status: 0 trained, 1 failed, 130 stopped");
  std::string command_line;
  for (int i = 0; i < argc; ++i) command_line += (i ? " " : "") + std::string(argv[i]);
  return {slurm, [a, command_line] {
            auto& s = a->s;
            if (s.train.config_path.empty() && s.train.resume_dir.empty()) {
              std::cerr << "polyak slurm: give a CONFIG.toml to start a run, or --resume RUN_DIR to continue one\n";
              return 2;
            }
            if (!s.train.config_path.empty()) s.train.config_path = resolve_config(s.train.config_path, a->algo, a->variant);
            s.train.command_line = command_line;
            s.train.code_version = POLYAK_VERSION;
            s.curve = !a->no_curve;
            s.submit = !a->no_submit;
            if (a->seed >= 0) s.train.overrides.push_back("run.seed=" + std::to_string(a->seed));
            if (a->actors > 0) s.train.overrides.push_back("topology.actors=" + std::to_string(a->actors));
            if (a->shards > 0) s.train.overrides.push_back("topology.shards=" + std::to_string(a->shards));
            return polyak::deploy::slurm_submit(s);
          }};
}

// The job's driver (RUN/slurm/job.sh runs it): not for users, so not listed.
Subcommand add_slurm_job(CLI::App& app) {
  auto o = std::make_shared<polyak::deploy::SlurmJobOptions>();
  auto* job = app.add_subcommand("slurm-job", "inside a job `polyak slurm` submitted: starts and supervises its steps")->group("");
  job->add_option("run_dir", o->run_dir, "the run directory")->required()->check(CLI::ExistingDirectory);
  job->add_option("--actor-nodes", o->actor_nodes, "nodes of component 1")->check(CLI::Range(1, 1024));
  job->add_option("--server-cpus", o->server_cpus, "CPUs of the serving task")->check(CLI::Range(1, 4096));
  job->add_option("--actor-cpus", o->actor_cpus, "CPUs of each actor task")->check(CLI::Range(1, 4096));
  job->add_option("--host", o->host, "the serving node's address");
  return {job, [o] { return polyak::deploy::slurm_job(*o); }};
}

Subcommand add_node(CLI::App& app, int argc, char** argv) {
  struct Args {
    polyak::deploy::NodeOptions n;
    std::string actors, progress = "auto";
  };
  auto a = std::make_shared<Args>();
  auto* node = app.add_subcommand("node", "one host's share of a run spread over hosts (what a Slurm job's steps run): --serve for the shards and the learner, else actors");
  node->add_option("run_dir", a->n.run_dir, "the run directory, laid out by `polyak slurm` on a file system every host shares")->required()->check(CLI::ExistingDirectory);
  auto* serve = node->add_flag("--serve", a->n.serve, "run the replay shards and the learner here, and write RUN/rendezvous for the actor hosts");
  node->add_option("--actors", a->actors, "the actor ids to run here, e.g. 0,1 or 2-3 (default in a Slurm step: ids i with i mod SLURM_NTASKS = SLURM_PROCID)")->excludes(serve);
  node->add_option("--host", a->n.host, "with --serve: the address to bind, which the actor hosts connect to (default: the one this host's name resolves to)")->needs(serve);
  node->add_option("--job", a->n.job, "the token of this start of the run, the same on every host (a Slurm job id); actor hosts wait for a rendezvous with it")->required();
  node->add_option("--wait", a->n.wait_s, "actor hosts: seconds to wait for the serving host's rendezvous")->check(CLI::Range(0.0, 86400.0))->capture_default_str();
  node->add_option("--progress", a->progress, "with --serve: as for `polyak train`")->check(CLI::IsMember({"auto", "always", "never"}))->capture_default_str();
  std::string command_line;
  for (int i = 0; i < argc; ++i) command_line += (i ? " " : "") + std::string(argv[i]);
  return {node, [a, command_line] {
            auto& n = a->n;
            n.command_line = command_line;
            n.progress = polyak::deploy::parse_progress_mode(a->progress);
            if (!a->actors.empty()) {
              const auto config = polyak::load_config((std::filesystem::path(n.run_dir) / "config.toml").string());
              n.actors = polyak::deploy::parse_actor_ids(a->actors, config.topology.actors);
            }
            return polyak::deploy::run_node(n);
          }};
}

Subcommand add_rollout(CLI::App& app) {
  struct Args {
    std::string env_id, state, actions, policy_dir, policy_cmd, out_path, frames_dir, obs_png_dir, resize;
    uint64_t seed = 0;
    bool random = false, no_obs = false;
    int episodes = 1, max_steps = 0;
    polyak::WrapperOptions wrap;
  };
  auto a = std::make_shared<Args>();
  auto* roll = app.add_subcommand("rollout", "run episodes and write every step to CSV");
  roll->add_option("--env", a->env_id, "environment id, plain or with its wrappers (as a checkpoint records it, e.g. Pendulum-v1+stack4)")->required();
  roll->add_option("--seed", a->seed, "seed of the first reset");
  roll->add_option("--state", a->state, "start every episode from this physical state (comma-separated)");
  auto* src_actions = roll->add_option("--actions", a->actions, "CSV of actions, one row per step (header row first)");
  auto* src_random = roll->add_flag("--random", a->random, "uniform random actions");
  auto* src_policy = roll->add_option("--policy", a->policy_dir, "checkpoint directory of a trained policy");
  auto* src_cmd = roll->add_option("--policy-cmd", a->policy_cmd, "external controller, run with sh -c (stdin: 'reset' and observations; stdout: actions)");
  src_actions->excludes(src_random, src_policy, src_cmd);
  src_random->excludes(src_policy, src_cmd);
  src_policy->excludes(src_cmd);
  roll->add_option("--episodes", a->episodes, "episodes to run")->check(kPositive);
  roll->add_option("--max-steps", a->max_steps, "end each episode after this many steps (default: the time limit)")->check(kPositive);
  roll->add_option("--out", a->out_path, "output CSV")->required();
  roll->add_option("--frames", a->frames_dir, "also write every step as a PNG frame: DIR/ep<episode>_t<step>.png (DIR is created)")
      ->option_text("DIR");
  roll->add_flag("--no-obs", a->no_obs, "leave the observation columns out of the CSV (an image's would make it gigabytes)");
  roll->add_option("--obs-png", a->obs_png_dir,
                   "also write every image observation as a PNG: DIR/ep<episode>_t<step>.png (DIR is created; image "
                   "environments only, e.g. CarRacing-v3)")
      ->option_text("DIR");
  // The observation wrappers (actor/envs/wrappers.h), applied in this order.
  roll->add_option("--action-repeat", a->wrap.action_repeat, "step each action K times, summing the rewards")
      ->check(kPositive)->option_text("K");
  roll->add_flag("--grayscale", a->wrap.grayscale, "observe an RGB image in grey (Gymnasium's GrayscaleObservation)");
  roll->add_option("--resize", a->resize, "resample an image observation to HEIGHTxWIDTH by area averaging, e.g. 84x84")
      ->option_text("HxW");
  roll->add_option("--frame-stack", a->wrap.frame_stack, "observe the last K observations, oldest first")
      ->check(kPositive)->option_text("K");
  return {roll, [a] {
            if (!a->resize.empty()) {
              int h = 0, w = 0;
              char x = 0, extra = 0;
              if (std::sscanf(a->resize.c_str(), "%d%c%d%c", &h, &x, &w, &extra) != 3 || x != 'x' || h < 1 || w < 1 ||
                  h > 4096 || w > 4096) {
                std::cerr << "polyak rollout: --resize " << a->resize << ": expected HEIGHTxWIDTH, e.g. 84x84, each in 1..4096\n";
                return 2;
              }
              a->wrap.resize = std::array<int, 2>{h, w};
            }
            if (a->actions.empty() && !a->random && a->policy_dir.empty() && a->policy_cmd.empty()) {
              std::cerr << "polyak rollout: choose one action source: --actions FILE.csv, --random, --policy DIR or --policy-cmd CMD\n";
              return 2;
            }
            return rollout(a->env_id, a->seed, a->state, a->actions, a->random, a->policy_dir, a->policy_cmd, a->episodes,
                           a->max_steps, a->out_path, a->frames_dir, a->no_obs, a->obs_png_dir, a->wrap);
          }};
}

Subcommand add_eval(CLI::App& app) {
  struct Args {
    polyak::learner::RunEvalOptions eo;
    uint64_t seed = 0;
    int max_steps = 0;
    std::string which = "latest";
    CLI::Option* seed_opt = nullptr;
  };
  auto a = std::make_shared<Args>();
  auto* ev = app.add_subcommand("eval", "evaluate a run's trained policy without exploration noise; optionally a GIF of the first episode");
  ev->add_option("run_dir", a->eo.run_dir, "the run directory (runs/NAME): its config.toml and checkpoint")->required();
  ev->add_option("--episodes", a->eo.episodes, "episodes per seed (default: the run's eval.episodes)")->check(kPositive);
  a->seed_opt = ev->add_option("--seed", a->seed, "evaluation seed: the episodes start as the evaluations of a run seeded S do (the run's own run.seed: where its learner's did); default: fresh starts no evaluation of the learner used");
  auto* seeds_opt = ev->add_option("--seeds", a->eo.seeds, "several evaluation seeds, comma-separated; N episodes each")->delimiter(',');
  a->seed_opt->excludes(seeds_opt);
  ev->add_option("--checkpoint", a->which, "which checkpoint: latest (the newest) or best (the best evaluation's, RUN/best)")
      ->check(CLI::IsMember({"latest", "best"}))
      ->capture_default_str();
  ev->add_option("--max-steps", a->max_steps, "end each episode after this many steps (default: the time limit)")->check(kPositive);
  ev->add_option("--video", a->eo.video_path, "write the first episode as an animated GIF (looping, at the environment's fps)")
      ->option_text("FILE.gif");
  ev->add_option("--video-every", a->eo.video_every, "keep every K-th frame of the video (smaller files; the delay grows K-fold)")
      ->check(kPositive);
  return {ev, [a] {
            if (a->seed_opt->count() > 0) a->eo.seeds = {a->seed};
            if (a->max_steps > 0) a->eo.max_steps = a->max_steps;
            a->eo.best = a->which == "best";
            return eval(a->eo);
          }};
}

Subcommand add_plot(CLI::App& app) {
  struct Args {
    std::vector<std::string> dirs;
    std::string out, x = "env_steps";
    bool no_mean = false;
  };
  auto a = std::make_shared<Args>();
  auto* pl = app.add_subcommand("plot", "learning curves (evaluation return) of runs from their eval.csv, as a PNG (needs gnuplot)");
  pl->add_option("run_dirs", a->dirs, "run directories; with 2 or more, also their mean and min-max band (unless --no-mean)")->required();
  pl->add_option("--out", a->out, "output PNG (default for one run: RUN_DIR/learning_curve.png)")->option_text("FILE.png");
  pl->add_option("--x", a->x, "x axis: env_steps or wall_s")->check(CLI::IsMember({"env_steps", "wall_s"}));
  pl->add_flag("--no-mean", a->no_mean, "runs of different configurations (e.g. an algorithm comparison): each its own line, no mean or band across them");
  return {pl, [a] { return plot(a->dirs, a->out, a->x, a->no_mean); }};
}

Subcommand add_replay_stats(CLI::App& app) {
  struct Args {
    std::string endpoint, config;
    int timeout_ms = 2000;
  };
  auto a = std::make_shared<Args>();
  auto* stats = app.add_subcommand("replay-stats", "print a running replay shard's counters");
  stats->add_option("endpoint", a->endpoint, "the shard's endpoint (tcp://HOST:PORT or ipc://PATH)")->required();
  stats->add_option("--timeout-ms", a->timeout_ms, "how long to wait for the answer")->check(kPositive);
  stats->add_option("--config", a->config, "the run's configuration: with security.curve, connect with its client key; else with its security.secret_file")
      ->check(CLI::ExistingFile);
  return {stats, [a] {
            if (a->config.empty()) {
              std::cout << polyak::replay::query_stats(a->endpoint, a->timeout_ms);
            } else {
              const auto config = polyak::load_config(a->config);
              std::cout << polyak::replay::query_stats(a->endpoint, a->timeout_ms, &config);
            }
            return 0;
          }};
}

Subcommand add_config(CLI::App& app) {
  struct Args {
    std::string path, algo, variant;
    std::vector<std::string> overrides;
    bool reference = false;
  };
  auto a = std::make_shared<Args>();
  auto* show = app.add_subcommand("config", "print a resolved configuration (every key, with its doc), or the reference of all keys");
  auto* path_opt = show->add_option("config", a->path, "a TOML file or an environment id (as for train)");
  show->add_option("--algo", a->algo, "with an environment id: the zoo entry's algorithm")->check(CLI::IsMember(algo_names()));
  show->add_option("--variant", a->variant, "with an environment id: a variant of the zoo entry");
  show->add_option("--set", a->overrides, "override a key: section.key=value (repeatable)");
  show->add_flag("--reference", a->reference, "print the reference of every key as Markdown instead")->excludes(path_opt);
  return {show, [a] {
            if (a->reference) {
              std::cout << polyak::config_reference();
              return 0;
            }
            if (a->path.empty()) {
              std::cerr << "polyak config: give a CONFIG.toml or an environment id, or --reference\n";
              return 2;
            }
            std::cout << polyak::to_toml(polyak::load_config(resolve_config(a->path, a->algo, a->variant), a->overrides));
            return 0;
          }};
}

Subcommand add_bench(CLI::App& app) {
  struct Args {
    std::string path, algo, variant;
    std::vector<std::string> overrides;
    double seconds = 2.0;
    int cpu = 0;
  };
  auto a = std::make_shared<Args>();
  auto* bench = app.add_subcommand("bench", "measure a configuration's learner update and actor step rates on this machine, and what they mean for the run's wall time");
  bench->add_option("config", a->path, "a TOML file or an environment id (as for train)")->required();
  bench->add_option("--algo", a->algo, "with an environment id: the zoo entry's algorithm")->check(CLI::IsMember(algo_names()));
  bench->add_option("--variant", a->variant, "with an environment id: a variant of the zoo entry");
  bench->add_option("--set", a->overrides, "override a key: section.key=value (repeatable)");
  bench->add_option("--seconds", a->seconds, "how long each measurement runs")->check(CLI::Range(0.05, 600.0))->capture_default_str();
  bench->add_option("--cpu", a->cpu, "CPU the update runs pinned to, as the learner's (-1: not pinned)")->check(CLI::Range(-1, 4095))->capture_default_str();
  return {bench, [a] {
            const auto config = polyak::load_config(resolve_config(a->path, a->algo, a->variant), a->overrides);
            std::cout << polyak::deploy::format_bench(config, polyak::deploy::bench_config(config, a->seconds, a->cpu));
            return 0;
          }};
}

Subcommand add_keygen(CLI::App& app) {
  auto path = std::make_shared<std::string>();
  auto* keygen = app.add_subcommand("keygen", "write a CURVE key pair: PATH.key (secret, mode 0600) and PATH.pub");
  keygen->add_option("path", *path, "where to write, without extension (e.g. keys/actor)")->required();
  return {keygen, [path] {
            polyak::bus::write_keypair(*path, polyak::bus::generate_keypair());
            std::cout << "wrote " << *path << ".key (secret: keep it private) and " << *path
                      << ".pub (public: copy it into the servers' security.allowed_clients directory)\n";
            return 0;
          }};
}

Subcommand add_export(CLI::App& app) {
  auto paths = std::make_shared<std::pair<std::string, std::string>>();  // run dir, out
  auto* exp = app.add_subcommand("export", "write a run's trained actor as an ONNX model: raw observation -> environment action");
  exp->add_option("run_dir", paths->first, "the run's directory (runs/NAME; its newest complete checkpoint) or a checkpoint directory")
      ->required();
  exp->add_option("--out", paths->second, "the ONNX file to write, e.g. policy.onnx")->required();
  return {exp, [paths] { return export_policy(paths->first, paths->second); }};
}

// `message` with every run of non-blank characters over 80 bytes clipped (a 300-digit
// --actors value is named by its start and length, not echoed whole).
std::string clip_long_words(std::string_view message) {
  std::string out;
  size_t i = 0;
  while (i < message.size()) {
    const size_t end = std::min(message.find_first_of(" \t\n", i), message.size());
    out += polyak::clip_for_message(message.substr(i, end - i));
    if (end < message.size()) out += message[end];
    i = end + 1;
  }
  return out;
}

// Runs a subcommand; its exceptions become the documented exit codes: 2 for bad usage or
// config, 1 for anything else that failed.
int run_reporting_errors(const std::function<int()>& run) {
  try {
    return run();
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
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"polyak: distributed DDPG/TD3 training"};
  app.set_version_flag("--version", std::string("polyak ") + POLYAK_VERSION);
  app.require_subcommand(1);
  // In the order --help lists them.
  const Subcommand commands[] = {add_train(app, argc, argv), add_rollout(app), add_eval(app),
                                 add_plot(app), add_replay_stats(app), add_config(app),
                                 add_bench(app), add_keygen(app), add_export(app),
                                 add_slurm(app, argc, argv), add_slurm_job(app), add_node(app, argc, argv)};
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    // --help and --version end here too (exit 0); every usage error exits 2, as documented,
    // not with CLI11's own codes (100 and up), and echoes no value longer than 80 bytes.
    if (e.get_exit_code() == 0) return app.exit(e);
    std::cerr << clip_long_words(e.what()) << "\nRun with --help for more information.\n";
    return 2;
  }
  for (const auto& command : commands) {
    if (command.app->parsed()) return run_reporting_errors(command.run);
  }
  return 0;
}
