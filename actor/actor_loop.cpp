#include "actor/actor_loop.h"

#include <spdlog/spdlog.h>

#include <algorithm>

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

// Receives broadcasts; applies the newest weights, notes a shutdown.
class WeightsSubscriber {
 public:
  WeightsSubscriber(zmq::context_t& context, const std::string& endpoint, const bus::Security& security)
      : socket_(context, zmq::socket_type::sub) {
    bus::configure_socket(socket_, 4, 4);
    socket_.set(zmq::sockopt::subscribe, "");
    bus::connect(socket_, endpoint, &security);
  }
  zmq::socket_t& socket() { return socket_; }

  // Drains what has arrived; loads the newest weights into `net`. Returns true if the
  // learner ordered a shutdown. A malformed broadcast or unusable weights are ignored with
  // a warning: the learner publishes its weights again every second.
  bool poll(nn::Mlp& net, ActorSummary& summary, bool& have_weights) {
    bool shutdown = false;
    std::unique_ptr<bus::InboundMessage> newest;
    for (zmq::message_t frame; socket_.recv(frame, zmq::recv_flags::dontwait);) {
      try {
        auto message = std::make_unique<bus::InboundMessage>(std::move(frame));
        const BroadcastKind kind = read_broadcast(*message);
        if (kind == BroadcastKind::kWeights) newest = std::move(message);
        if (kind == BroadcastKind::kShutdown) shutdown = true;
      } catch (const bus::BadMessage& e) {
        spdlog::warn("ignored a malformed broadcast: {}", e.what());
      }
    }
    if (newest) {
      try {
        (void)load_weights(*newest, net, summary, have_weights);
      } catch (const bus::BadMessage& e) {
        spdlog::warn("ignored weights that cannot be loaded: {}", e.what());
      }
    }
    return shutdown;
  }

 private:
  zmq::socket_t socket_;
};

}  // namespace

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
  const auto env = make_env(config.run.env);
  const Box& action_space = env->action_space();
  const int od = env->observation_space().size();
  const int ad = action_space.size();
  const uint64_t seed = config.run.seed;

  NetworkPolicy policy(od, config.learner.hidden, action_space);
  auto noise = make_noise({config.actor.noise, config.noise_sigma(actor_id), config.actor.noise_theta, config.actor.noise_dt},
                          ad, Rng(derive_seed(seed, kNoiseStream, uint64_t(actor_id))));
  Rng random_actions(derive_seed(seed, kRandomActionStream, uint64_t(actor_id)));

  zmq::context_t context(1);
  const auto security = bus::Security::from_config(context, config, bus::Role::kClient);
  WeightsSubscriber weights(context, endpoints.weights, *security);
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
  wo.routing = config.replay.routing;
  wo.resend_after_s = config.actor.resend_after_s;
  wo.ledger_path = endpoints.ack_ledger;
  wo.security = security.get();
  replay::ReplayWriter writer(context, wo);
  NStepAccumulator n_step(config.replay.n_step, config.learner.gamma, od, ad);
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

  const size_t ods = static_cast<size_t>(od), ads = static_cast<size_t>(ad);
  std::vector<float> obs(ods), next_obs(ods), a(ads), eps(ads), env_action(ads);
  Eigen::MatrixXf obs_col(od, 1);
  env->reset(derive_seed(seed, kEnvStream, uint64_t(actor_id)), obs);
  noise->reset();
  ActorSummary summary;
  summary.env_steps = writer.previous_transitions();
  spdlog::info("actor {}: {} env steps ({} random) on {}{}", actor_id, budget, random_budget, config.run.env,
               summary.env_steps ? fmt::format(", {} done by its predecessors", summary.env_steps) : "");
  bool have_weights = false;
  double episode_return = 0;
  uint32_t episode_length = 0;

  auto report = [&](bool terminated) {
    capnp::MallocMessageBuilder message(128);
    auto e = message.initRoot<proto::EpisodeReport>();
    e.setActorId(uint32_t(actor_id));
    e.setEnvSteps(summary.env_steps);
    e.setEpisodeReturn(episode_return);
    e.setLength(episode_length);
    e.setPolicyVersion(summary.policy_version);
    e.setTerminated(terminated);
    auto frame = bus::to_frame(message);
    (void)reports.send(frame, zmq::send_flags::dontwait);
  };

  bool shutdown = false;
  while (!stop.load() && !shutdown && int64_t(summary.env_steps) < budget) {
    shutdown = weights.poll(policy.network(), summary, have_weights);
    if (writer.blocked()) {
      writer.wait(10);
      continue;
    }
    if (int64_t(summary.env_steps) < random_budget) {
      for (auto& x : a) x = float(random_actions.uniform(-1.0, 1.0));
    } else {
      if (!have_weights) {
        // The learner publishes its initial weights at once and every second after.
        zmq::pollitem_t item{weights.socket().handle(), 0, ZMQ_POLLIN, 0};
        bus::poll(&item, 1, 50);
        continue;
      }
      std::ranges::copy(obs, obs_col.data());
      const auto mu = policy.forward(obs_col);
      noise->sample(eps);
      for (int i = 0; i < ad; ++i) a[size_t(i)] = std::clamp(mu(i, 0) + eps[size_t(i)], -1.0f, 1.0f);
    }
    scale_action(action_space, a, env_action);
    const StepResult r = env->step(env_action, next_obs);
    ++summary.env_steps;
    episode_return += r.reward;
    ++episode_length;
    // The end of this actor's budget cuts its episode like a time limit: the pending
    // n-step transitions bootstrap from the last state.
    const bool budget_spent = int64_t(summary.env_steps) == budget;
    n_step.add(obs, a, r.reward, next_obs, r.terminated, r.truncated || budget_spent, to_replay);
    if (r.terminated || r.truncated) {
      report(r.terminated);
      ++summary.episodes;
      episode_return = 0;
      episode_length = 0;
      env->reset(std::nullopt, obs);
      noise->reset();
    } else {
      std::swap(obs, next_obs);
    }
  }
  writer.flush(stop);
  spdlog::info("actor {}: done: {} env steps, {} episodes, {} weight updates (version {}), {:.1f} s blocked, "
               "{} transitions acknowledged, {} batches resent",
               actor_id, summary.env_steps, summary.episodes, summary.weight_updates, summary.policy_version,
               writer.blocked_seconds(), writer.acknowledged_transitions(), writer.resent_batches());
  // Wait for the learner's order to stop (it may still be training on our data).
  while (!stop.load() && !shutdown) {
    zmq::pollitem_t item{weights.socket().handle(), 0, ZMQ_POLLIN, 0};
    bus::poll(&item, 1, 100);
    shutdown = weights.poll(policy.network(), summary, have_weights);
  }
  summary.blocked_s = writer.blocked_seconds();
  summary.transitions = summary.env_steps;
  summary.acknowledged = writer.acknowledged_transitions();
  summary.resent_batches = writer.resent_batches();
  return summary;
}

}  // namespace polyak
