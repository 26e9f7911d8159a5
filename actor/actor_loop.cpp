#include "actor/actor_loop.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <memory>
#include <mutex>
#include <thread>

#include "actor/envs/registry.h"
#include "actor/n_step.h"
#include "actor/network_policy.h"
#include "actor/noise.h"
#include "common/bus.h"
#include "common/security.h"
#include "common/nn/tensor_io.h"
#include "common/rng.h"
#include "polyak/proto/control.capnp.h"
#include "polyak/proto/episodes.capnp.h"
#include "replay/writer.h"

namespace polyak {
namespace {

constexpr uint64_t kEnvStream = 1, kNoiseStream = 5, kRandomActionStream = 6;

}  // namespace

WeightsSubscriber::WeightsSubscriber(zmq::context_t& context, const std::string& endpoint, const bus::Security& security,
                                     const nn::Mlp& net)
    : socket_(context, zmq::socket_type::sub), incoming_(net), standby_(net) {
  bus::configure_socket(socket_, 4, 4);
  socket_.set(zmq::sockopt::subscribe, "");
  bus::connect(socket_, endpoint, &security);
  thread_ = std::thread([this] { run(); });  // the socket is the thread's from here on
}

WeightsSubscriber::~WeightsSubscriber() {
  stop_ = true;
  thread_.join();
}

bool WeightsSubscriber::take(nn::Mlp& net, ActorSummary& summary, bool& have_weights) {
  std::lock_guard lock(mutex_);
  if (!ready_) return false;
  net.swap_params(standby_);
  ready_ = false;
  summary.policy_version = standby_version_;
  ++summary.weight_updates;
  have_weights = true;
  return true;
}

void WeightsSubscriber::wait(int timeout_ms) {
  std::unique_lock lock(mutex_);
  news_.wait_for(lock, std::chrono::milliseconds(timeout_ms), [&] { return ready_ || shutdown_.load(); });
}

// Drains what arrived, decodes the newest weights into incoming_ and hands them over. A
// malformed broadcast or unusable weights are ignored with a warning: the learner
// publishes its weights again every second.
void WeightsSubscriber::run() {
  ActorSummary decoded;  // the version in incoming_, for load_weights' "already loaded"
  bool have_decoded = false;
  while (!stop_.load()) {
    zmq::pollitem_t item{socket_.handle(), 0, ZMQ_POLLIN, 0};
    if (bus::poll(&item, 1, 50) == 0) continue;
    std::unique_ptr<bus::InboundMessage> newest;
    for (zmq::message_t frame; socket_.recv(frame, zmq::recv_flags::dontwait);) {
      try {
        auto message = std::make_unique<bus::InboundMessage>(std::move(frame));
        const BroadcastKind kind = read_broadcast(*message);
        if (kind == BroadcastKind::kWeights) newest = std::move(message);
        if (kind == BroadcastKind::kShutdown) shutdown_ = true;
      } catch (const bus::BadMessage& e) {
        spdlog::warn("ignored a malformed broadcast: {}", e.what());
      }
    }
    bool loaded = false;
    if (newest) {
      try {
        loaded = load_weights(*newest, incoming_, decoded, have_decoded);
      } catch (const bus::BadMessage& e) {
        spdlog::warn("ignored weights that cannot be loaded: {}", e.what());
      }
    }
    if (loaded) {
      std::lock_guard lock(mutex_);
      // Newer than what waits in standby_ (taken or not): it replaces it.
      incoming_.swap_params(standby_);
      standby_version_ = decoded.policy_version;
      ready_ = true;
    }
    if (loaded || shutdown_.load()) news_.notify_all();
  }
}


BroadcastKind read_broadcast(bus::InboundMessage& message) {
  const auto which = bus::decode([&] { return message.root<proto::Broadcast>().which(); });
  switch (which) {
    case proto::Broadcast::WEIGHTS: return BroadcastKind::kWeights;
    case proto::Broadcast::HEARTBEAT: return BroadcastKind::kHeartbeat;
    case proto::Broadcast::SHUTDOWN: return BroadcastKind::kShutdown;
  }
  throw bus::BadMessage("unknown broadcast kind " + std::to_string(unsigned(which)) +
                        "; expected weights, heartbeat or shutdown");
}

bool load_weights(bus::InboundMessage& message, nn::Mlp& net, ActorSummary& summary, bool& have_weights) {
  return bus::decode([&] {
    auto broadcast = message.root<proto::Broadcast>();
    if (!broadcast.isWeights()) throw bus::BadMessage("the broadcast carries no weights");
    auto w = broadcast.getWeights();
    // Versions only ever go down when the learner restarted from an older checkpoint:
    // its weights are the ones to act with, so any new version is taken.
    if (have_weights && w.getVersion() == summary.policy_version) return false;
    const auto layers = w.getLayers();
    // read_tensors finds each tensor by name and checks its shape and values; a count
    // check on top makes the list exactly this network (no extra or repeated tensors).
    if (layers.size() != nn::tensor_count(net)) {
      throw bus::BadMessage("weights carry " + std::to_string(layers.size()) + " tensors; the actor network has " +
                            std::to_string(nn::tensor_count(net)) + " (a weight and a bias per layer)");
    }
    nn::read_tensors(net, "actor", layers);
    summary.policy_version = w.getVersion();
    ++summary.weight_updates;
    have_weights = true;
    return true;
  });
}

int64_t actor_share(int64_t total, int actors, int id) {
  return total / actors + (id < total % actors ? 1 : 0);
}

ActorSummary run_actor(const RunConfig& config, int actor_id, const ActorEndpoints& endpoints,
                       const std::atomic<bool>& stop) {
  if (actor_id < 0 || actor_id >= config.topology.actors) {
    throw std::invalid_argument("actor id " + std::to_string(actor_id) + " out of range: topology.actors is " +
                                std::to_string(config.topology.actors));
  }
  if (int(endpoints.replay.size()) != config.topology.shards) {
    throw std::invalid_argument("actor got " + std::to_string(endpoints.replay.size()) +
                                " replay endpoints but topology.shards is " + std::to_string(config.topology.shards));
  }
  const int k_envs = config.actor.envs;
  const auto probe = make_env(config.run.env);
  const Box action_space = probe->action_space();
  const int od = probe->observation_space().size();
  const int ad = action_space.size();
  const uint64_t seed = config.run.seed;

  // One forward pass acts for all of this actor's environments.
  NetworkPolicy policy(od, config.learner.hidden, action_space, k_envs);
  Rng random_actions(derive_seed(seed, kRandomActionStream, uint64_t(actor_id)));

  zmq::context_t context(1);
  const auto security = bus::Security::from_config(context, config, bus::Role::kClient);
  WeightsSubscriber weights(context, endpoints.weights, *security, policy.network());
  zmq::socket_t reports(context, zmq::socket_type::push);
  bus::configure_socket(reports, 1000, 1000, 1000);
  bus::connect(reports, endpoints.episodes, security.get());
  replay::WriterOptions wo;
  wo.endpoints = endpoints.replay;
  wo.actor_id = uint32_t(actor_id);
  wo.obs_dim = od;
  wo.action_dim = ad;
  wo.send_batch = config.actor.send_batch;
  wo.max_in_flight = config.actor.max_in_flight;
  wo.routing = replay::parse_routing(config.replay.routing);
  wo.resend_after_s = config.actor.resend_after_s;
  wo.ledger_path = endpoints.ack_ledger;
  wo.security = security.get();
  replay::ReplayWriter writer(context, wo);
  // Hands the n-step transitions to the writer, waiting while its windows are full.
  auto to_replay = [&](const replay::TransitionView& t) {
    while (writer.blocked() && !stop.load()) writer.wait(10);
    if (!writer.blocked()) writer.add(t);
  };

  const int64_t budget = actor_share(config.run.total_env_steps, config.topology.actors, actor_id);
  const int64_t random_budget = actor_share(config.actor.random_steps, config.topology.actors, actor_id);
  // Every shard tells where this actor id's streams stand: a restarted actor (or a resumed
  // run) continues its budget, and its random phase, from what its predecessors stored.
  while (!stop.load() && !writer.welcomed()) writer.wait(50);

  ActorSummary summary;
  summary.env_steps = writer.previous_transitions();
  // The environments of this actor, each with its own noise, n-step returns and episode;
  // what is left of the budget is split over them. Environment 0 has the streams a
  // one-environment actor has (its index is the actor id).
  struct Slot {
    std::unique_ptr<Env> env;
    std::unique_ptr<ActionNoise> noise;
    NStepAccumulator n_step;
    std::vector<float> obs, next_obs, a, eps, env_action;
    int64_t left = 0;  // steps of the budget this environment still takes
    double episode_return = 0;
    uint32_t episode_length = 0;
  };
  std::vector<Slot> slots;
  const int64_t remaining = std::max<int64_t>(0, budget - int64_t(summary.env_steps));
  for (int k = 0; k < k_envs; ++k) {
    const uint64_t stream_index = uint64_t(actor_id) | (uint64_t(k) << 32);
    Slot slot{make_env(config.run.env),
              make_noise({config.actor.noise, config.noise_sigma(actor_id), config.actor.noise_theta, config.actor.noise_dt},
                         ad, Rng(derive_seed(seed, kNoiseStream, stream_index))),
              NStepAccumulator(config.replay.n_step, config.learner.gamma, od, ad),
              std::vector<float>(size_t(od)), std::vector<float>(size_t(od)), std::vector<float>(size_t(ad)),
              std::vector<float>(size_t(ad)), std::vector<float>(size_t(ad)), actor_share(remaining, k_envs, k)};
    slot.env->reset(derive_seed(seed, kEnvStream, stream_index), slot.obs);
    slot.noise->reset();
    slots.push_back(std::move(slot));
  }
  Eigen::MatrixXf obs_batch(od, k_envs);
  std::vector<Slot*> acting;  // the environments with budget left, in column order
  acting.reserve(size_t(k_envs));
  spdlog::info("actor {}: {} env steps ({} random) on {} x {}{}", actor_id, budget, random_budget, k_envs, config.run.env,
               summary.env_steps ? fmt::format(", {} done by its predecessors", summary.env_steps) : "");
  bool have_weights = false;

  auto report = [&](const Slot& slot, bool terminated) {
    capnp::MallocMessageBuilder message(128);
    auto e = message.initRoot<proto::EpisodeReport>();
    e.setActorId(uint32_t(actor_id));
    e.setEnvSteps(summary.env_steps);
    e.setEpisodeReturn(slot.episode_return);
    e.setLength(slot.episode_length);
    e.setPolicyVersion(summary.policy_version);
    e.setTerminated(terminated);
    e.setBlockedSeconds(writer.blocked_seconds());
    auto frame = bus::to_frame(message);
    (void)reports.send(frame, zmq::send_flags::dontwait);
  };

  bool shutdown = false;
  while (!stop.load() && !shutdown && int64_t(summary.env_steps) < budget) {
    weights.take(policy.network(), summary, have_weights);
    shutdown = weights.shutdown_ordered();
    if (writer.blocked()) {
      writer.wait(10);
      continue;
    }
    acting.clear();
    for (auto& slot : slots) {
      if (slot.left > 0) acting.push_back(&slot);
    }
    if (acting.empty()) break;
    const bool random_phase = int64_t(summary.env_steps) < random_budget;
    if (random_phase) {
      for (Slot* slot : acting) {
        for (auto& x : slot->a) x = float(random_actions.uniform(-1.0, 1.0));
      }
    } else {
      if (!have_weights) {
        // The learner publishes its initial weights at once and every second after.
        weights.wait(50);
        continue;
      }
      const auto n = Eigen::Index(acting.size());
      for (Eigen::Index j = 0; j < n; ++j) std::ranges::copy(acting[size_t(j)]->obs, obs_batch.col(j).data());
      const auto mu = policy.forward(obs_batch.leftCols(n));
      for (Eigen::Index j = 0; j < n; ++j) {
        Slot& slot = *acting[size_t(j)];
        slot.noise->sample(slot.eps);
        for (int i = 0; i < ad; ++i) slot.a[size_t(i)] = std::clamp(mu(i, j) + slot.eps[size_t(i)], -1.0f, 1.0f);
      }
    }
    for (Slot* slot_ptr : acting) {
      Slot& slot = *slot_ptr;
      scale_action(action_space, slot.a, slot.env_action);
      const StepResult r = slot.env->step(slot.env_action, slot.next_obs);
      ++summary.env_steps;
      --slot.left;
      slot.episode_return += r.reward;
      ++slot.episode_length;
      // The end of this environment's share of the budget cuts its episode like a time
      // limit: the pending n-step transitions bootstrap from the last state.
      slot.n_step.add(slot.obs, slot.a, r.reward, slot.next_obs, r.terminated, r.truncated || slot.left == 0, to_replay);
      if (r.terminated || r.truncated) {
        report(slot, r.terminated);
        ++summary.episodes;
        slot.episode_return = 0;
        slot.episode_length = 0;
        slot.env->reset(std::nullopt, slot.obs);
        slot.noise->reset();
      } else {
        std::swap(slot.obs, slot.next_obs);
      }
    }
  }
  writer.flush(stop);
  spdlog::info("actor {}: done: {} env steps, {} episodes, {} weight updates (version {}), {:.1f} s blocked, "
               "{} transitions acknowledged, {} batches resent",
               actor_id, summary.env_steps, summary.episodes, summary.weight_updates, summary.policy_version,
               writer.blocked_seconds(), writer.acknowledged_transitions(), writer.resent_batches());
  // Wait for the learner's order to stop (it may still be training on our data).
  while (!stop.load() && !shutdown) {
    weights.wait(100);
    weights.take(policy.network(), summary, have_weights);
    shutdown = weights.shutdown_ordered();
  }
  summary.blocked_s = writer.blocked_seconds();
  summary.transitions = summary.env_steps;
  summary.acknowledged = writer.acknowledged_transitions();
  summary.resent_batches = writer.resent_batches();
  return summary;
}

}  // namespace polyak
