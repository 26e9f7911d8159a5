#include "learner/learner_loop.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <cmath>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>

#include "actor/envs/registry.h"
#include "common/affinity.h"
#include "common/bus.h"
#include "common/security.h"
#include "common/clock.h"
#include "common/csv.h"
#include "common/denormals.h"
#include "common/nn/tensor_io.h"
#include "common/rng.h"
#include "common/tensorboard.h"
#include "learner/batch_pipeline.h"
#include "learner/checkpoint.h"
#include "learner/evaluator.h"
#include "learner/td3.h"
#include "polyak/proto/control.capnp.h"
#include "polyak/proto/episodes.capnp.h"

namespace polyak::learner {

namespace {
constexpr uint64_t kLearnerStream = 4;
}  // namespace

Td3Options algorithm_options(const RunConfig& c, int obs_dim, int action_dim) {
  Td3Options o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = c.learner.hidden;
  o.batch_size = c.learner.batch_size;
  o.gamma = c.learner.gamma;
  o.tau = c.learner.tau;
  o.actor_lr = c.learner.actor_lr;
  o.critic_lr = c.learner.critic_lr;
  o.policy_delay = c.learner.policy_delay;
  o.target_noise = c.learner.target_noise;
  o.target_noise_clip = c.learner.target_noise_clip;
  o.seed = derive_seed(c.run.seed, kLearnerStream, 0);
  return c.run.algo == "ddpg" ? ddpg_options(o) : o;
}

double unix_seconds() {
  using namespace std::chrono;
  return duration<double>(system_clock::now().time_since_epoch()).count();
}

namespace {



// Publishes weights (or another broadcast) on an XPUB socket, which also tells who
// subscribes: a new subscriber (an actor that started, restarted or reconnected) gets the
// newest weights at once rather than at the next publication.
class Broadcaster {
 public:
  Broadcaster(zmq::context_t& context, const std::string& endpoint, bus::Security& security)
      : socket_(context, zmq::socket_type::xpub) {
    // Latest wins: a slow subscriber loses old weights rather than queueing them.
    bus::configure_socket(socket_, 4, 4, 200);
    socket_.set(zmq::sockopt::xpub_verbose, 1);  // every subscription, also repeated ones
    endpoint_ = bus::bind(socket_, endpoint, &security);
  }
  const std::string& endpoint() const { return endpoint_; }

  // Whether a subscription arrived since the last call (reads them all; never blocks).
  bool new_subscriber() {
    bool any = false;
    for (zmq::message_t m; socket_.recv(m, zmq::recv_flags::dontwait);) {
      any = any || (m.size() > 0 && static_cast<const uint8_t*>(m.data())[0] == 1);  // 1: subscribe
    }
    return any;
  }

  void weights(const nn::Mlp& actor, uint64_t version, uint64_t updates, uint64_t env_steps) {
    capnp::MallocMessageBuilder message;
    auto w = message.initRoot<proto::Broadcast>().initWeights();
    w.setVersion(version);
    w.setUpdates(updates);
    w.setEnvSteps(env_steps);
    nn::write_tensors(actor, "actor", w.initLayers(nn::tensor_count(actor)));
    send(message);
  }
  void shutdown(const std::string& reason) {
    capnp::MallocMessageBuilder message;
    message.initRoot<proto::Broadcast>().initShutdown().setReason(reason);
    send(message);
  }

 private:
  void send(capnp::MessageBuilder& message) {
    auto frame = bus::to_frame(message);
    (void)socket_.send(frame, zmq::send_flags::dontwait);
  }
  zmq::socket_t socket_;
  std::string endpoint_;
};

// Keeps the header and the rows of a CSV file whose `column` is at most `limit`: on resume,
// the rows a learner wrote after its last checkpoint belong to a timeline that was lost.
void drop_rows_after(const std::string& path, size_t column, double limit) {
  std::ifstream in(path);
  if (!in) return;
  std::string kept, line;
  for (bool header = true; std::getline(in, line); header = false) {
    if (line.empty()) continue;
    std::stringstream cells(line);
    std::string cell;
    for (size_t i = 0; i <= column && std::getline(cells, cell, ','); ++i) {
    }
    if (header || std::strtod(cell.c_str(), nullptr) <= limit) kept += line + "\n";
  }
  in.close();
  const std::string tmp = path + ".tmp";
  std::ofstream(tmp) << kept;
  std::filesystem::rename(tmp, path);
}

}  // namespace

ReportedEpisode read_episode_report(bus::InboundMessage& message, const EpisodeLimits& limits) {
  const ReportedEpisode e = bus::decode([&] {
    auto r = message.root<proto::EpisodeReport>();
    return ReportedEpisode{r.getActorId(), r.getEnvSteps(), r.getEpisodeReturn(), r.getLength(),
                           r.getPolicyVersion(), r.getTerminated(), r.getBlockedSeconds()};
  });
  const std::string of_actor = "episode report of actor " + std::to_string(e.actor);
  if (e.actor >= limits.actors) {
    throw bus::BadMessage(of_actor + ": actor id out of range; this run has actors 0 to " +
                          std::to_string(int64_t(limits.actors) - 1));
  }
  if (!std::isfinite(e.episode_return)) {
    throw bus::BadMessage(of_actor + ": return " + std::to_string(e.episode_return) + " is not finite");
  }
  if (!std::isfinite(e.blocked_s) || e.blocked_s < 0) {
    throw bus::BadMessage(of_actor + ": blocked time " + std::to_string(e.blocked_s) + " s is not a finite time >= 0");
  }
  if (e.length == 0 || e.length > limits.max_episode_steps) {
    throw bus::BadMessage(of_actor + ": length " + std::to_string(e.length) + " outside 1 to " +
                          std::to_string(limits.max_episode_steps) + " (the environment's time limit)");
  }
  if (e.env_steps < e.length || e.env_steps > limits.total_env_steps) {
    throw bus::BadMessage(of_actor + ": env steps " + std::to_string(e.env_steps) + " outside " +
                          std::to_string(e.length) + " (the episode's length) to " +
                          std::to_string(limits.total_env_steps) + " (the run's total)");
  }
  return e;
}

LearnerResult run_learner(const RunConfig& config, const LearnerEndpoints& endpoints,
                          const std::string& run_dir, double start_unix_s, int cpu,
                          const std::atomic<bool>& stop) {
  namespace fs = std::filesystem;
  fs::create_directories(run_dir);
  const auto env = make_env(config.run.env);
  const int od = env->observation_space().size();
  const int ad = env->action_space().size();
  if (int(endpoints.replay.size()) != config.topology.shards) {
    throw std::invalid_argument("learner got " + std::to_string(endpoints.replay.size()) +
                                " replay endpoints but topology.shards is " + std::to_string(config.topology.shards));
  }

  Td3 algorithm(algorithm_options(config, od, ad));
  // A checkpoint in the run directory means this run was under way: resume from it (a
  // learner restarted after a crash, or `polyak train --resume`).
  const std::string checkpoint_dir = newest_checkpoint(run_dir);
  const bool resuming = !checkpoint_dir.empty();
  CheckpointInfo resumed;
  if (resuming) {
    resumed = load_checkpoint(checkpoint_dir, algorithm);
    if (resumed.env_id != config.run.env || resumed.algo != config.run.algo) {
      throw std::runtime_error(checkpoint_dir + " holds a " + resumed.algo + " learner for " + resumed.env_id +
                               "; this run is " + config.run.algo + " on " + config.run.env);
    }
    spdlog::info("resuming from {}: {} updates, {} env steps, policy version {}", checkpoint_dir,
                 algorithm.updates(), resumed.env_steps, resumed.policy_version);
    drop_rows_after(run_dir + "/eval.csv", 1, double(algorithm.updates()));     // column updates
    drop_rows_after(run_dir + "/metrics.csv", 2, double(algorithm.updates()));  // column updates
  }
  Evaluator evaluator(config.run.env, config.eval.episodes, config.learner.hidden, config.run.seed);
  zmq::context_t context(1);
  // The learner serves weights and takes episode reports, and is a client of the shards.
  const auto security = bus::Security::from_config(context, config, bus::Role::kBoth);
  Broadcaster broadcast(context, endpoints.weights, *security);
  zmq::socket_t reports(context, zmq::socket_type::pull);
  bus::configure_socket(reports, 1000, 10000);
  bus::bind(reports, endpoints.episodes, security.get());

  BatchPipelineOptions po;
  po.sampler.endpoints = endpoints.replay;
  po.sampler.batch_size = config.learner.batch_size;
  po.sampler.obs_dim = od;
  po.sampler.action_dim = ad;
  po.sampler.prefetch = config.learner.prefetch;
  po.sampler.seed = derive_seed(config.run.seed, kLearnerStream, 1);
  po.sampler.security = security.get();
  po.sampler.shard_timeout_s = config.learner.shard_timeout_s;
  // Prioritized replay (Schaul et al. 2016): importance exponent beta annealed linearly
  // from replay.importance_exponent to 1 over the run (by the pipeline); new priority
  // |TD error| + epsilon.
  const bool prioritized = config.replay.selector == "prioritized";
  po.prioritized = prioritized;
  po.importance_exponent = config.replay.importance_exponent;
  po.total_env_steps = uint64_t(config.run.total_env_steps);
  po.compute_cpu = cpu;
  // Made before this thread is pinned, so that its I/O thread does not inherit the pin.
  BatchPipeline pipeline(context, po);
  // ZeroMQ started its I/O thread with the first socket, before this: only the update
  // loop's thread is pinned.
  if (cpu >= 0 && !pin_to_cpus({cpu})) spdlog::warn("could not pin the learner to CPU {}", cpu);
  flush_denormals_to_zero();  // see common/denormals.h: Adam's decaying moments

  // Resuming appends: the curves continue where the checkpoint left them.
  CsvWriter eval_csv(run_dir + "/eval.csv", {"env_steps", "updates", "wall_s", "policy_version", "return_mean", "return_std", "episodes"}, resuming);
  CsvWriter metrics_csv(run_dir + "/metrics.csv", {"wall_s", "env_steps", "updates", "updates_per_s", "env_steps_per_s", "critic_loss", "actor_loss", "q_mean", "replay_size", "sample_wait_frac", "policy_version"}, resuming);
  CsvWriter episodes_csv(run_dir + "/episodes.csv", {"actor", "env_steps", "return", "length", "policy_version", "wall_s"}, resuming);

  const EpisodeLimits episode_limits{uint32_t(config.topology.actors), uint32_t(env->max_episode_steps()),
                                     uint64_t(config.run.total_env_steps)};
  uint64_t rejected_reports = 0;

  const double start_mono = now_seconds() - (unix_seconds() - start_unix_s);
  auto wall = [&] { return now_seconds() - start_mono; };

  // The same values as TensorBoard curves in run_dir/tb under stable tags ("eval/...",
  // "train/...", "perf/..."), every one against the run's env steps. A resumed learner
  // starts a new events file beside the old ones: TensorBoard reads them all.
  std::optional<TensorBoardWriter> tb;
  if (config.learner.tensorboard) tb.emplace(run_dir + "/tb", unix_seconds());
  auto curve = [&](std::string_view tag, uint64_t env_steps, double value) {
    if (tb) tb->scalar(tag, int64_t(env_steps), float(value), start_unix_s + wall());
  };

  // Each actor's time waiting for replay so far, as its reports say: "actor/<id>/blocked_s".
  std::vector<std::string> blocked_tags;
  for (int a = 0; a < config.topology.actors; ++a) blocked_tags.push_back("actor/" + std::to_string(a) + "/blocked_s");

  uint64_t version = resumed.policy_version;
  broadcast.weights(algorithm.actor(), version, algorithm.updates(), resumed.env_steps);
  double last_publish = now_seconds();

  LearnerResult result;
  auto evaluate = [&](uint64_t env_steps) {
    const auto r = evaluator.run(algorithm.actor().params());
    eval_csv.row({double(env_steps), double(algorithm.updates()), wall(), double(version), r.mean, r.std, double(r.episodes)});
    curve("eval/return_mean", env_steps, r.mean);
    curve("eval/return_std", env_steps, r.std);
    if (tb) tb->flush();
    spdlog::info("eval after {} env steps, {} updates: return {:.1f} ± {:.1f} ({} episodes), {:.1f} s",
                 env_steps, algorithm.updates(), r.mean, r.std, r.episodes, wall());
    result = {r.mean, r.std, r.episodes, env_steps, algorithm.updates(), wall()};
  };

  const uint64_t total = uint64_t(config.run.total_env_steps);
  const uint64_t eval_every = uint64_t(config.eval.every_env_steps);
  uint64_t next_eval = (resumed.env_steps / eval_every + 1) * eval_every;
  const uint64_t checkpoint_every = uint64_t(config.learner.checkpoint_every);
  auto checkpoint = [&] {
    save_run_checkpoint(run_dir, algorithm, {config.run.env, config.run.algo, pipeline.env_steps(), version},
                        config.learner.keep_checkpoints);
  };
  UpdateStats last{};
  double loss_sum = 0, actor_loss = 0, q_sum = 0;
  uint64_t loss_n = 0;
  double metrics_t = now_seconds();
  uint64_t metrics_updates = 0, metrics_steps = 0;
  double metrics_wait = pipeline.waited_seconds();

  while (!stop.load()) {
    // Episode reports. One that cannot be decoded or claims the impossible is not written.
    for (zmq::message_t frame; reports.recv(frame, zmq::recv_flags::dontwait);) {
      try {
        bus::InboundMessage message(std::move(frame));
        const ReportedEpisode e = read_episode_report(message, episode_limits);
        episodes_csv.row({double(e.actor), double(e.env_steps), e.episode_return, double(e.length),
                          double(e.policy_version), wall()});
        // Against the run's env steps when the report arrived: e.env_steps counts one
        // actor's steps only, so curves of several actors would interleave.
        const uint64_t now_steps = pipeline.env_steps();
        curve("episode/return", now_steps, e.episode_return);
        curve("episode/length", now_steps, double(e.length));
        curve("episode/policy_lag", now_steps, double(version) - double(e.policy_version));
        curve(blocked_tags[e.actor], now_steps, e.blocked_s);
      } catch (const bus::BadMessage& e) {
        spdlog::warn("rejected an episode report ({} so far): {}", ++rejected_reports, e.what());
      }
    }

    if (BatchSlot* slot = pipeline.next(50)) {
      last = algorithm.update(slot->batch);
      if (prioritized) {
        const auto& td = algorithm.td_errors();
        for (size_t i = 0; i < slot->priorities.size(); ++i) {
          slot->priorities[i] = double(td[Eigen::Index(i)]) + config.replay.priority_epsilon;
        }
      }
      pipeline.done(slot, prioritized);
      loss_sum += last.critic_loss;
      q_sum += last.q_mean;
      if (last.actor_updated) actor_loss = last.actor_loss;
      ++loss_n;
      if (algorithm.updates() % uint64_t(config.learner.publish_every) == 0) {
        broadcast.weights(algorithm.actor(), ++version, algorithm.updates(), pipeline.env_steps());
        last_publish = now_seconds();
      }
      if (checkpoint_every > 0 && algorithm.updates() % checkpoint_every == 0) checkpoint();
    }
    if (now_seconds() - last_publish > 1.0 || broadcast.new_subscriber()) {
      broadcast.weights(algorithm.actor(), version, algorithm.updates(), pipeline.env_steps());
      last_publish = now_seconds();
    }

    const uint64_t env_steps = pipeline.env_steps();
    if (env_steps >= next_eval && env_steps < total) {
      evaluate(env_steps);
      while (next_eval <= env_steps) next_eval += eval_every;
      if (checkpoint_every > 0) checkpoint();  // every evaluated policy is a point to resume from
    }
    if (now_seconds() - metrics_t >= config.learner.metrics_every_s) {
      const double dt = now_seconds() - metrics_t;
      const double wait = pipeline.waited_seconds() - metrics_wait;
      const double updates_per_s = double(algorithm.updates() - metrics_updates) / dt;
      const double env_steps_per_s = double(env_steps - metrics_steps) / dt;
      const double critic_loss = loss_n ? loss_sum / double(loss_n) : 0.0;
      const double q_mean = loss_n ? q_sum / double(loss_n) : 0.0;
      const double replay_size = double(pipeline.replay_size());
      metrics_csv.row({wall(), double(env_steps), double(algorithm.updates()), updates_per_s, env_steps_per_s,
                       critic_loss, actor_loss, q_mean, replay_size, wait / dt, double(version)});
      // No update since the last row: no loss to plot (metrics.csv writes 0).
      if (loss_n > 0) {
        curve("train/critic_loss", env_steps, critic_loss);
        curve("train/actor_loss", env_steps, actor_loss);
        curve("train/q_mean", env_steps, q_mean);
      }
      curve("train/updates", env_steps, double(algorithm.updates()));
      curve("perf/updates_per_s", env_steps, updates_per_s);
      curve("perf/env_steps_per_s", env_steps, env_steps_per_s);
      curve("perf/sample_wait_frac", env_steps, wait / dt);
      curve("replay/size", env_steps, replay_size);
      curve("replay/insert_rate", env_steps, env_steps_per_s);  // one transition per env step
      curve("replay/sample_rate", env_steps, updates_per_s * config.learner.batch_size);
      curve("policy/version", env_steps, double(version));
      if (tb) tb->flush();  // a live TensorBoard sees the rows metrics.csv has
      metrics_t = now_seconds();
      metrics_updates = algorithm.updates();
      metrics_steps = env_steps;
      metrics_wait = pipeline.waited_seconds();
      loss_sum = q_sum = 0;
      loss_n = 0;
    }
    if (env_steps >= total) break;
  }

  const uint64_t env_steps = pipeline.env_steps();
  evaluate(env_steps);
  checkpoint();
  broadcast.shutdown(stop.load() ? "learner stopped by signal" : "training finished");
  if (rejected_reports > 0) spdlog::warn("rejected {} episode reports in all", rejected_reports);
  result.rejected_reports = rejected_reports;
  return result;
}

}  // namespace polyak::learner
