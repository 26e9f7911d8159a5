#include "learner/learner.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <filesystem>
#include <limits>
#include <optional>

#include "actor/envs/wrappers.h"
#include "common/affinity.h"
#include "common/clock.h"
#include "common/denormals.h"
#include "common/rng.h"
#include "learner/divergence.h"

namespace polyak::learner {
namespace {


BatchPipelineOptions pipeline_options(const RunConfig& config, const EnvSpec& env, const LearnerEndpoints& endpoints,
                                      bus::Security* security, int cpu) {
  BatchPipelineOptions po;
  po.sampler.endpoints = endpoints.replay;
  po.sampler.batch_size = config.learner.batch_size;
  po.sampler.obs_dim = env.observation.size();
  po.sampler.action_dim = env.action.size();
  po.sampler.frame_bytes = replay::frame_layout(env.observation, 1).frame_bytes;
  po.sampler.prefetch = config.learner.prefetch;
  po.sampler.seed = derive_seed(config.run.seed, SeedStream::kLearner, 1);
  po.sampler.security = security;
  po.sampler.shard_timeout_s = config.learner.shard_timeout_s;
  // Prioritized replay (Schaul et al. 2016): importance exponent beta annealed linearly
  // from replay.importance_exponent to 1 over the run (by the pipeline); new priority
  // |TD error| + epsilon.
  po.prioritized = config.replay.selector == SelectorKind::kPrioritized;
  po.importance_exponent = config.replay.importance_exponent;
  po.total_env_steps = uint64_t(config.run.total_env_steps);
  po.compute_cpu = cpu;
  return po;
}

// The checkpoint to resume from, restored into `algorithm` (none: a fresh run).
std::optional<CheckpointInfo> resume(const RunConfig& config, const std::string& run_dir, Algorithm& algorithm) {
  std::vector<std::string> skipped;
  const std::string dir = newest_checkpoint(run_dir, &skipped);
  // Falling back loses the updates since the older checkpoint: never silently.
  for (const auto& reason : skipped) {
    spdlog::warn("passing over a newer checkpoint that does not verify: {}; {}", reason,
                 dir.empty() ? "no older checkpoint verifies either" : "falling back to " + dir);
  }
  if (dir.empty()) return std::nullopt;
  CheckpointInfo info = load_checkpoint(dir, algorithm);
  const std::string env_id = run_env_spec(config).id;  // with the run's wrappers
  if (info.env_id != env_id || info.algo != name_of(config.run.algo)) {
    throw std::runtime_error(dir + " holds a " + info.algo + " learner for " + info.env_id + "; this run is " +
                             name_of(config.run.algo) + " on " + env_id);
  }
  spdlog::info("resuming from {}: {} updates, {} env steps, policy version {}", dir, algorithm.updates(),
               info.env_steps, info.policy_version);
  // The rows written after that checkpoint belong to a timeline that was lost.
  truncate_after_updates(run_dir, algorithm.updates());
  return info;
}

}  // namespace

double unix_seconds() {
  using namespace std::chrono;
  return duration<double>(system_clock::now().time_since_epoch()).count();
}

Learner::Learner(const RunConfig& config, const LearnerEndpoints& endpoints, const std::string& run_dir,
                 double start_unix_s, int cpu)
    : config_(config), run_dir_(run_dir), env_(run_env_spec(config)), algorithm_(make_algorithm(config, env_)),
      prioritized_(config.replay.selector == SelectorKind::kPrioritized) {
  if (int(endpoints.replay.size()) != config.topology.shards) {
    throw std::invalid_argument("learner got " + std::to_string(endpoints.replay.size()) +
                                " replay endpoints but topology.shards is " + std::to_string(config.topology.shards));
  }
  if (config.learner.random_shift > 0) {
    // The learner's stream 1 (the algorithm draws from stream 0). Not checkpointed: a
    // resumed run shifts its batches by other offsets than the run would have.
    shift_.emplace(observation_shape(env_.observation), config.learner.random_shift, config.learner.batch_size,
                   derive_seed(config.run.seed, SeedStream::kLearner, 1));
  }
  std::filesystem::create_directories(run_dir);
  const std::optional<CheckpointInfo> resumed = resume(config, run_dir, *algorithm_);
  const bool resuming = resumed.has_value();
  if (resumed) resumed_ = *resumed;
  start_unix_s_ = start_unix_s;
  start_mono_ = now_seconds() - (unix_seconds() - start_unix_s);
  // Threads made before the pin below keep the whole CPU set: the evaluator, ZeroMQ's I/O
  // thread (with the first socket) and the pipeline's replay thread. The evaluator is left
  // to the scheduler: pinned to the actors' CPUs it slowed the fast Pendulum config by 6%
  // on two cores (the actors are the bottleneck there; the learner's CPU has slack).
  evaluator_ = std::make_unique<AsyncEvaluator>(env_.id, config.eval.episodes, policy_model_spec(config),
                                                config.run.seed, policy_head(config), config.eval.confirm_episodes);
  // The learner serves weights and takes episode reports, and is a client of the shards.
  security_ = bus::Security::from_config(context_, config, bus::Role::kBoth);
  publisher_ = std::make_unique<PolicyPublisher>(context_, endpoints.weights, *security_);
  reports_ = std::make_unique<EpisodeReports>(
      context_, endpoints.episodes, security_.get(),
      EpisodeLimits{uint32_t(config.topology.actors), uint32_t(env_.max_episode_steps), uint64_t(config.run.total_env_steps)});
  pipeline_ = std::make_unique<BatchPipeline>(context_, pipeline_options(config, env_, endpoints, security_.get(), cpu));
  if (cpu >= 0) {
    const std::string allowed = format_cpu_list(allowed_cpus());  // the process's set (a Slurm step's)
    if (pin_to_cpus({cpu})) {
      spdlog::info("updates run on CPU {} (of the allowed {})", cpu, allowed);
    } else {
      spdlog::warn("could not pin the learner to CPU {}", cpu);
    }
  }
  flush_denormals_to_zero();  // see common/denormals.h: Adam's decaying moments
  // Resuming appends: the curves continue where the checkpoint left them.
  metrics_ = std::make_unique<MetricsLog>(run_dir, resuming, config.learner.tensorboard, config.topology.actors,
                                          start_unix_s);
  version_ = resumed_.policy_version;
  publisher_->publish(algorithm_->policy(), version_, algorithm_->updates(), resumed_.env_steps);
  const uint64_t eval_every = uint64_t(config.eval.every_env_steps);
  next_eval_ = (resumed_.env_steps / eval_every + 1) * eval_every;
  try {
    if (auto best = best_checkpoint(run_dir)) best_return_ = best->return_mean;
  } catch (const std::exception& e) {
    spdlog::warn("the best checkpoint so far is unreadable ({}); the next evaluation replaces it", e.what());
  }
  interval_ = {now_seconds(), algorithm_->updates(), 0, pipeline_->waited_seconds()};
}

double Learner::wall() const { return now_seconds() - start_mono_; }

void Learner::take_reports() {
  reports_->drain([&](const ReportedEpisode& e) {
    metrics_->episode({e.actor, double(e.env_steps), e.episode_return, double(e.length), double(e.policy_version),
                       wall(), double(pipeline_->env_steps()), double(version_) - double(e.policy_version),
                       e.blocked_s});
  });
}

void Learner::update(BatchSlot& slot) {
  if (shift_) shift_->apply(slot.batch);
  const UpdateStats last = algorithm_->update(slot.batch);
  check_update(last, algorithm_->updates());  // before its TD errors go back as priorities
  if (prioritized_) {
    const auto& td = algorithm_->td_errors();
    for (size_t i = 0; i < slot.priorities.size(); ++i) {
      slot.priorities[i] = double(td[Eigen::Index(i)]) + config_.replay.priority_epsilon;
    }
  }
  pipeline_->done(&slot, prioritized_);
  interval_.loss_sum += last.critic_loss;
  interval_.q_sum += last.q_mean;
  if (last.actor_updated) interval_.actor_loss = last.actor_loss;
  if (last.actor_updated && last.has_temperature) {
    interval_.has_temperature = true;
    interval_.temperature = last.temperature;
    interval_.entropy = last.entropy;
  }
  ++interval_.losses;
  const uint64_t updates = algorithm_->updates();
  if (updates % uint64_t(config_.learner.publish_every) == 0) {
    check_policy(algorithm_->policy(), updates, "publishing it to the actors");
    publisher_->publish(algorithm_->policy(), ++version_, updates, pipeline_->env_steps());
  }
  const uint64_t checkpoint_every = uint64_t(config_.learner.checkpoint_every);
  if (checkpoint_every > 0 && updates % checkpoint_every == 0 && replay_confirmed()) checkpoint();
}

bool Learner::step() {
  take_reports();
  if (BatchSlot* slot = pipeline_->next(50)) update(*slot);
  publisher_->republish_if_due(algorithm_->policy(), version_, algorithm_->updates(), pipeline_->env_steps());
  if (auto finished = evaluator_->poll()) record(*finished);

  const uint64_t env_steps = pipeline_->env_steps();
  const uint64_t total = uint64_t(config_.run.total_env_steps);
  if (env_steps >= next_eval_ && env_steps < total) {
    evaluate(env_steps);
    while (next_eval_ <= env_steps) next_eval_ += uint64_t(config_.eval.every_env_steps);
    if (config_.learner.checkpoint_every > 0) checkpoint();  // every evaluated policy is a point to resume from
  }
  if (now_seconds() - interval_.since_s >= config_.learner.metrics_every_s) {
    if (replay_confirmed()) {
      log_metrics(env_steps);
    } else {
      interval_ = {now_seconds(), algorithm_->updates(), env_steps, pipeline_->waited_seconds()};
    }
  }
  return env_steps < total;
}

bool Learner::replay_confirmed() {
  if (!replay_confirmed_) {
    replay_confirmed_ = config_.replay.durability == Durability::kNone || pipeline_->env_steps() >= resumed_.env_steps;
  }
  return replay_confirmed_;
}

void Learner::evaluate(uint64_t env_steps) {
  check_policy(algorithm_->policy(), algorithm_->updates(), "evaluating it");
  // Confirmed when it might be the best (best_return_ may be one evaluation behind: then
  // a confirmation may be run that was not needed, never one missed).
  const double confirm_above = best_return_.value_or(-std::numeric_limits<double>::infinity());
  const auto previous =
      evaluator_->start(algorithm_->policy().params(), {env_steps, algorithm_->updates(), version_}, confirm_above,
                        algorithm_->policy().state());
  if (previous) record(*previous);
}

void Learner::record(const AsyncEvaluator::Finished& f) {
  const double wall_s = f.finished_s - start_mono_;
  const EvalResult& r = f.result;
  metrics_->evaluation({double(f.point.env_steps), double(f.point.updates), wall_s, double(f.point.policy_version),
                        r.mean, r.std, double(r.episodes)});
  spdlog::info("eval after {} env steps, {} updates: return {:.1f} ± {:.1f} ({} episodes), {:.1f} s",
               f.point.env_steps, f.point.updates, r.mean, r.std, r.episodes, wall_s);
  result_ = {r.mean, r.std, r.episodes, f.point.env_steps, f.point.updates, wall_s};
  if (f.confirmed) {
    spdlog::info("  confirmed on {} episodes: return {:.1f} ± {:.1f}", f.confirmed->episodes, f.confirmed->mean,
                 f.confirmed->std);
  }
  // The best evaluated policy is kept apart from the rotation of the last K checkpoints;
  // with eval.confirm_episodes, only a confirmed evaluation competes, with its confirmed mean.
  const std::optional<double> score =
      config_.eval.confirm_episodes > 0 ? (f.confirmed ? std::optional(f.confirmed->mean) : std::nullopt) : r.mean;
  if (config_.learner.checkpoint_every > 0 && score && (!best_return_ || *score > *best_return_)) {
    if (save_best_checkpoint(run_dir_, f.point.updates, *score, f.point.env_steps)) {
      best_return_ = *score;
    } else {
      spdlog::warn("evaluation {:.1f} after {} updates is the best so far, but its checkpoint is no longer there: "
                   "raise learner.keep_checkpoints to keep it as {}/best", *score, f.point.updates, run_dir_);
    }
  }
}

void Learner::log_metrics(uint64_t env_steps) {
  Interval& i = interval_;
  const double dt = now_seconds() - i.since_s;
  const double waited = pipeline_->waited_seconds() - i.waited_s;
  TrainingMetrics m;
  m.wall_s = wall();
  m.env_steps = double(env_steps);
  m.updates = double(algorithm_->updates());
  m.updates_per_s = double(algorithm_->updates() - i.updates) / dt;
  m.env_steps_per_s = double(env_steps - i.env_steps) / dt;
  m.has_losses = i.losses > 0;  // no update since the last row: no loss to plot (the CSV writes 0)
  m.critic_loss = m.has_losses ? i.loss_sum / double(i.losses) : 0.0;
  m.actor_loss = i.actor_loss;
  m.has_temperature = i.has_temperature;
  m.temperature = i.temperature;
  m.entropy = i.entropy;
  m.q_mean = m.has_losses ? i.q_sum / double(i.losses) : 0.0;
  m.replay_size = double(pipeline_->replay_size());
  m.sample_wait_frac = waited / dt;
  m.policy_version = double(version_);
  m.insert_rate = m.env_steps_per_s;  // one transition per env step
  m.sample_rate = m.updates_per_s * config_.learner.batch_size;
  m.refused_clients = double(security_->refused());
  metrics_->training(m);
  const Interval last = i;  // the last actor update's values are carried to the next row
  i = {now_seconds(), algorithm_->updates(), env_steps, pipeline_->waited_seconds()};
  i.actor_loss = last.actor_loss;
  i.has_temperature = last.has_temperature;
  i.temperature = last.temperature;
  i.entropy = last.entropy;
}

void Learner::checkpoint() {
  check_state(*algorithm_, "writing a checkpoint");
  save_run_checkpoint(run_dir_, *algorithm_,
                      {env_.id, name_of(config_.run.algo), pipeline_->env_steps(), version_, policy_head(config_).bins},
                      config_.learner.keep_checkpoints);
}

LearnerResult Learner::finish(bool interrupted) {
  const uint64_t env_steps = pipeline_->env_steps();
  if (replay_confirmed()) {
    evaluate(env_steps);
    checkpoint();  // before the evaluation is recorded: the best one is kept from its checkpoint
    if (auto last = evaluator_->wait()) record(*last);
  } else {
    spdlog::warn("stopping before the replay shards confirmed the resumed state ({} of the checkpoint's {} env steps): "
                 "no final evaluation, metrics row or checkpoint written",
                 env_steps, resumed_.env_steps);
  }
  publisher_->shutdown(interrupted ? "learner stopped by signal" : "training finished");
  if (reports_->rejected() > 0) spdlog::warn("rejected {} episode reports in all", reports_->rejected());
  if (security_->refused() > 0) {
    spdlog::warn("refused {} clients in all ({} with keys or secrets not the run's, {} failed handshakes)",
                 security_->refused(), security_->refused_keys(), security_->refused() - security_->refused_keys());
  }
  result_.rejected_reports = reports_->rejected();
  return result_;
}

LearnerResult run_learner(const RunConfig& config, const LearnerEndpoints& endpoints, const std::string& run_dir,
                          double start_unix_s, int cpu, const std::atomic<bool>& stop) {
  Learner learner(config, endpoints, run_dir, start_unix_s, cpu);
  while (!stop.load() && learner.step()) {
  }
  return learner.finish(stop.load());
}

}  // namespace polyak::learner
