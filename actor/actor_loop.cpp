#include "actor/actor_loop.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <memory>

#include "actor/envs/wrappers.h"
#include "actor/n_step.h"
#include "common/network_policy.h"
#include "actor/exploration.h"
#include "common/bus.h"
#include "common/policy_weights.h"
#include "common/security.h"
#include "common/rng.h"
#include "polyak/proto/episodes.capnp.h"
#include "replay/writer.h"

namespace polyak {

int64_t actor_share(int64_t total, int actors, int id) {
  return total / actors + (id < total % actors ? 1 : 0);
}

namespace {

// One of an actor's environments, with its own exploration (noise or policy sampling),
// n-step returns and episode. Environment k of actor i draws from the streams of index i | k << 32, so
// environment 0 has the streams a one-environment actor has (its index is the actor id).
struct EnvSlot {
  std::unique_ptr<Env> env;
  std::unique_ptr<Exploration> exploration;
  NStepAccumulator n_step;
  std::vector<float> obs, next_obs;
  std::vector<float> a, env_action;       // the action in [-1, 1], in env units
  int64_t left = 0;                       // steps of the budget this environment still takes
  double episode_return = 0;
  uint32_t episode_length = 0;
};

// Environment `k` of actor `actor_id`, reset from its seed, taking `steps` of the budget.
EnvSlot make_env_slot(const RunConfig& config, int actor_id, int k, int od, int ad, int64_t steps) {
  const uint64_t stream_index = uint64_t(actor_id) | (uint64_t(k) << 32);
  EnvSlot slot{make_run_env(config),
               make_exploration(config, actor_id, ad,
                                Rng(derive_seed(config.run.seed, SeedStream::kExplorationNoise, stream_index))),
               NStepAccumulator(config.replay.n_step, config.learner.gamma, od, ad),
               std::vector<float>(size_t(od)), std::vector<float>(size_t(od)), std::vector<float>(size_t(ad)),
               std::vector<float>(size_t(ad)), steps};
  slot.env->reset(derive_seed(config.run.seed, SeedStream::kEnvironment, stream_index), slot.obs);
  slot.exploration->reset();
  return slot;
}

void check_actor_arguments(const RunConfig& config, int actor_id, const ActorEndpoints& endpoints) {
  if (actor_id < 0 || actor_id >= config.topology.actors) {
    throw std::invalid_argument("actor id " + std::to_string(actor_id) + " out of range: topology.actors is " +
                                std::to_string(config.topology.actors));
  }
  if (int(endpoints.replay.size()) != config.topology.shards) {
    throw std::invalid_argument("actor got " + std::to_string(endpoints.replay.size()) +
                                " replay endpoints but topology.shards is " + std::to_string(config.topology.shards));
  }
}

replay::WriterOptions writer_options(const RunConfig& config, int actor_id, const ActorEndpoints& endpoints,
                                     const Space& observation, int ad, const bus::Security* security) {
  replay::WriterOptions wo;
  wo.endpoints = endpoints.replay;
  wo.actor_id = uint32_t(actor_id);
  wo.obs_dim = observation.size();
  wo.frame_bytes = replay::frame_layout(observation, 1).frame_bytes;
  wo.compress_frames = config.replay.compress_frames;
  wo.action_dim = ad;
  wo.send_batch = config.actor.send_batch;
  wo.max_in_flight = config.actor.max_in_flight;
  wo.routing = config.replay.routing;
  wo.resend_after_s = config.actor.resend_after_s;
  wo.ledger_path = endpoints.ack_ledger;
  wo.security = security;
  return wo;
}

// The sink of the n-step transitions: hands each to the writer, blocking while the writer's
// windows are full until they have room or `stop` is set (then the transition is dropped).
struct ReplayFeed {
  replay::ReplayWriter& writer;
  const std::atomic<bool>& stop;

  void operator()(const replay::TransitionView& t) const {
    while (writer.blocked() && !stop.load()) writer.wait(10);
    if (!writer.blocked()) writer.add(t);
  }
};

// Finished episodes, told to the learner over a PUSH socket. Never blocks: a report that
// cannot be queued at once (the learner gone, or 1000 reports behind) is dropped, as the
// reports are statistics. Allocates one small message per episode.
class EpisodeReporter {
 public:
  EpisodeReporter(zmq::context_t& context, const std::string& endpoint, const bus::Security* security, int actor_id)
      : socket_(context, zmq::socket_type::push), actor_id_(uint32_t(actor_id)) {
    bus::configure_socket(socket_, 1000, 1000, 1000);
    bus::connect(socket_, endpoint, security);
  }

  // The episode `slot` just finished, after `env_steps` of this actor.
  void report(const EnvSlot& slot, bool terminated, const ActorSummary& summary, double blocked_s) {
    capnp::MallocMessageBuilder message(128);
    auto e = message.initRoot<proto::EpisodeReport>();
    e.setActorId(actor_id_);
    e.setEnvSteps(summary.env_steps);
    e.setEpisodeReturn(slot.episode_return);
    e.setLength(slot.episode_length);
    e.setPolicyVersion(summary.policy_version);
    e.setTerminated(terminated);
    e.setBlockedSeconds(blocked_s);
    auto frame = bus::to_frame(message);
    (void)socket_.send(frame, zmq::send_flags::dontwait);
  }

 private:
  zmq::socket_t socket_;
  uint32_t actor_id_;
};

// One actor's run, role by role: the weights come in through the WeightsSubscriber, the
// environments (EnvSlot) step with the policy and their exploration (or at random in the random
// phase), their n-step transitions go out through the ReplayWriter and their episodes
// through the EpisodeReporter, until the actor's share of the budget is spent. The
// stepping loop allocates nothing but the reports of finished episodes. Blocks on the
// replay writer (full windows), on the learner's first weights, and at the end on the
// learner's shutdown order; every wait ends when `stop` is set.
class ActorLoop {
 public:
  ActorLoop(const RunConfig& config, int actor_id, const ActorEndpoints& endpoints, const std::atomic<bool>& stop,
            const Space& observation_space, const Space& action_space)
      : config_(config),
        actor_id_(actor_id),
        stop_(stop),
        action_space_(action_space),
        od_(observation_space.size()),
        ad_(action_space.size()),
        // One forward pass for all environments; the head comes with run.algo.
        policy_(observation_space, policy_model_spec(config), action_space, config.actor.envs, policy_head(config)),
        random_actions_(derive_seed(config.run.seed, SeedStream::kRandomActions, uint64_t(actor_id))),
        context_(1),
        security_(bus::Security::from_config(context_, config, bus::Role::kClient)),
        weights_(context_, endpoints.weights, *security_, policy_.network()),
        reporter_(context_, endpoints.episodes, security_.get(), actor_id),
        writer_(context_, writer_options(config, actor_id, endpoints, observation_space, ad_, security_.get())),
        budget_(actor_share(config.run.total_env_steps, config.topology.actors, actor_id)),
        random_budget_(actor_share(config.actor.random_steps, config.topology.actors, actor_id)),
        obs_batch_(od_, config.actor.envs) {}

  ActorSummary run() {
    start();
    step_until_spent();
    finish();
    return summary_;
  }

 private:
  void start();
  void step_until_spent();
  void finish();
  // Swaps in the weights that arrived; notes a shutdown order.
  void take_weights() {
    if (const auto version = weights_.take(policy_.network())) {
      summary_.policy_version = *version;
      ++summary_.weight_updates;
      have_weights_ = true;
    }
    shutdown_ = weights_.shutdown_ordered();
  }
  // The environments with budget left into acting_, in column order; false if none.
  bool gather_acting();
  void act_at_random();
  void act_with_policy();
  void step_acting();
  void end_episode(EnvSlot& slot, bool terminated);

  const RunConfig& config_;
  const int actor_id_;
  const std::atomic<bool>& stop_;
  const Space action_space_;
  const int od_, ad_;
  NetworkPolicy policy_;
  Rng random_actions_;
  zmq::context_t context_;
  std::unique_ptr<bus::Security> security_;
  WeightsSubscriber weights_;
  EpisodeReporter reporter_;
  replay::ReplayWriter writer_;
  const int64_t budget_, random_budget_;
  std::vector<EnvSlot> slots_;
  std::vector<EnvSlot*> acting_;  // the environments with budget left, in column order
  Eigen::MatrixXf obs_batch_;     // od x envs: their observations, for one forward pass
  ActorSummary summary_;
  bool have_weights_ = false;
  bool shutdown_ = false;
};

// Every shard tells where this actor id's streams stand: a restarted actor (or a resumed
// run) continues its budget, and its random phase, from what its predecessors stored. What
// is left of the budget is split over the environments.
void ActorLoop::start() {
  while (!stop_.load() && !writer_.welcomed()) writer_.wait(50);
  summary_.env_steps = writer_.previous_transitions();
  const int k_envs = config_.actor.envs;
  const int64_t remaining = std::max<int64_t>(0, budget_ - int64_t(summary_.env_steps));
  for (int k = 0; k < k_envs; ++k) {
    slots_.push_back(make_env_slot(config_, actor_id_, k, od_, ad_, actor_share(remaining, k_envs, k)));
  }
  acting_.reserve(size_t(k_envs));
  spdlog::info("actor {}: {} env steps ({} random) on {} x {}{}", actor_id_, budget_, random_budget_, k_envs,
               slots_.front().env->id(),
               summary_.env_steps ? fmt::format(", {} done by its predecessors", summary_.env_steps) : "");
}

void ActorLoop::step_until_spent() {
  while (!stop_.load() && !shutdown_ && int64_t(summary_.env_steps) < budget_) {
    take_weights();
    if (writer_.blocked()) {
      writer_.wait(10);
      continue;
    }
    if (!gather_acting()) break;
    if (int64_t(summary_.env_steps) < random_budget_) {
      act_at_random();
    } else if (have_weights_) {
      act_with_policy();
    } else {
      // The learner publishes its initial weights at once and every second after.
      weights_.wait(50);
      continue;
    }
    step_acting();
  }
}

bool ActorLoop::gather_acting() {
  acting_.clear();
  for (auto& slot : slots_) {
    if (slot.left > 0) acting_.push_back(&slot);
  }
  return !acting_.empty();
}

void ActorLoop::act_at_random() {
  for (EnvSlot* slot : acting_) {
    for (auto& x : slot->a) x = float(random_actions_.uniform(-1.0, 1.0));
  }
}

// One forward pass over the acting environments' observations, then each one's
// exploration reads its column of the output.
void ActorLoop::act_with_policy() {
  const auto n = Eigen::Index(acting_.size());
  for (Eigen::Index j = 0; j < n; ++j) std::ranges::copy(acting_[size_t(j)]->obs, obs_batch_.col(j).data());
  const auto out = policy_.forward(obs_batch_.leftCols(n));
  for (Eigen::Index j = 0; j < n; ++j) {
    EnvSlot& slot = *acting_[size_t(j)];
    slot.exploration->act({out.col(j).data(), size_t(out.rows())}, slot.a);
  }
}

void ActorLoop::step_acting() {
  const ReplayFeed to_replay{writer_, stop_};
  for (EnvSlot* slot_ptr : acting_) {
    EnvSlot& slot = *slot_ptr;
    scale_action(action_space_, slot.a, slot.env_action);
    const StepResult r = slot.env->step(slot.env_action, slot.next_obs);
    ++summary_.env_steps;
    --slot.left;
    slot.episode_return += r.reward;
    ++slot.episode_length;
    // The end of this environment's share of the budget cuts its episode like a time
    // limit: the pending n-step transitions bootstrap from the last state.
    slot.n_step.add(slot.obs, slot.a, r.reward, slot.next_obs, r.terminated, r.truncated || slot.left == 0, to_replay);
    if (r.terminated || r.truncated) {
      end_episode(slot, r.terminated);
    } else {
      std::swap(slot.obs, slot.next_obs);
    }
  }
}

void ActorLoop::end_episode(EnvSlot& slot, bool terminated) {
  reporter_.report(slot, terminated, summary_, writer_.blocked_seconds());
  ++summary_.episodes;
  slot.episode_return = 0;
  slot.episode_length = 0;
  slot.env->reset(std::nullopt, slot.obs);
  slot.exploration->reset();
}

// Flushes what the writer holds, then waits for the learner's order to stop (it may still
// be training on this actor's data).
void ActorLoop::finish() {
  writer_.flush(stop_);
  spdlog::info("actor {}: done: {} env steps, {} episodes, {} weight updates (version {}), {:.1f} s blocked, "
               "{} transitions acknowledged, {} batches resent",
               actor_id_, summary_.env_steps, summary_.episodes, summary_.weight_updates, summary_.policy_version,
               writer_.blocked_seconds(), writer_.acknowledged_transitions(), writer_.resent_batches());
  while (!stop_.load() && !shutdown_) {
    weights_.wait(100);
    take_weights();
  }
  summary_.blocked_s = writer_.blocked_seconds();
  summary_.transitions = summary_.env_steps;
  summary_.acknowledged = writer_.acknowledged_transitions();
  summary_.resent_batches = writer_.resent_batches();
}

}  // namespace

ActorSummary run_actor(const RunConfig& config, int actor_id, const ActorEndpoints& endpoints,
                       const std::atomic<bool>& stop) {
  check_actor_arguments(config, actor_id, endpoints);
  const EnvSpec spec = run_env_spec(config);
  ActorLoop loop(config, actor_id, endpoints, stop, spec.observation, spec.action);
  return loop.run();
}

}  // namespace polyak
