#include "common/policy_weights.h"

#include <spdlog/spdlog.h>

#include <chrono>
#include <memory>

#include "common/clock.h"
#include "common/nn/tensor_io.h"
#include "polyak/proto/control.capnp.h"

namespace polyak {

PolicyPublisher::PolicyPublisher(zmq::context_t& context, const std::string& endpoint, bus::Security& security)
    : socket_(context, zmq::socket_type::xpub) {
  bus::configure_socket(socket_, 4, 4, 200);
  socket_.set(zmq::sockopt::xpub_verbose, 1);  // every subscription, also repeated ones
  endpoint_ = bus::bind(socket_, endpoint, &security);
}

bool PolicyPublisher::new_subscriber() {
  bool any = false;
  for (zmq::message_t m; socket_.recv(m, zmq::recv_flags::dontwait);) {
    any = any || (m.size() > 0 && static_cast<const uint8_t*>(m.data())[0] == 1);  // 1: subscribe
  }
  return any;
}

void PolicyPublisher::publish(const nn::Model& policy, uint64_t version, uint64_t updates, uint64_t env_steps) {
  capnp::MallocMessageBuilder message;
  auto w = message.initRoot<proto::Broadcast>().initWeights();
  w.setVersion(version);
  w.setUpdates(updates);
  w.setEnvSteps(env_steps);
  nn::write_tensors(policy, "actor", w.initLayers(nn::tensor_count(policy)));
  send(message);
  last_send_s_ = now_seconds();
}

void PolicyPublisher::republish_if_due(const nn::Model& policy, uint64_t version, uint64_t updates, uint64_t env_steps) {
  if (now_seconds() - last_send_s_ > 1.0 || new_subscriber()) publish(policy, version, updates, env_steps);
}

void PolicyPublisher::shutdown(const std::string& reason) {
  capnp::MallocMessageBuilder message;
  message.initRoot<proto::Broadcast>().initShutdown().setReason(reason);
  send(message);
}

void PolicyPublisher::send(capnp::MessageBuilder& message) {
  auto frame = bus::to_frame(message);
  (void)socket_.send(frame, zmq::send_flags::dontwait);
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

std::optional<uint64_t> load_weights(bus::InboundMessage& message, nn::Model& net,
                                     std::optional<uint64_t> loaded_version) {
  return bus::decode([&]() -> std::optional<uint64_t> {
    auto broadcast = message.root<proto::Broadcast>();
    if (!broadcast.isWeights()) throw bus::BadMessage("the broadcast carries no weights");
    auto w = broadcast.getWeights();
    // Versions only ever go down when the learner restarted from an older checkpoint:
    // its weights are the ones to act with, so any new version is taken.
    if (loaded_version == w.getVersion()) return std::nullopt;
    const auto layers = w.getLayers();
    // read_tensors finds each tensor by name and checks its shape and values; a count
    // check on top makes the list exactly this network (no extra or repeated tensors).
    if (layers.size() != nn::tensor_count(net)) {
      throw bus::BadMessage("weights carry " + std::to_string(layers.size()) + " tensors; the actor network has " +
                            std::to_string(nn::tensor_count(net)) + " (a weight and a bias per layer, and BatchNorm's running statistics)");
    }
    nn::read_tensors(net, "actor", layers);
    return w.getVersion();
  });
}

WeightsSubscriber::WeightsSubscriber(zmq::context_t& context, const std::string& endpoint, const bus::Security& security,
                                     const nn::Model& net)
    : socket_(context, zmq::socket_type::sub), incoming_(net.clone()), standby_(net.clone()) {
  bus::configure_socket(socket_, 4, 4);
  socket_.set(zmq::sockopt::subscribe, "");
  bus::connect(socket_, endpoint, &security);
  thread_ = std::thread([this] { run(); });  // the socket is the thread's from here on
}

WeightsSubscriber::~WeightsSubscriber() {
  stop_ = true;
  thread_.join();
}

std::optional<uint64_t> WeightsSubscriber::take(nn::Model& net) {
  std::lock_guard lock(mutex_);
  if (!ready_) return std::nullopt;
  net.swap_params(*standby_);
  ready_ = false;
  return standby_version_;
}

void WeightsSubscriber::wait(int timeout_ms) {
  std::unique_lock lock(mutex_);
  news_.wait_for(lock, std::chrono::milliseconds(timeout_ms), [&] { return ready_ || shutdown_.load(); });
}

// Drains what arrived, decodes the newest weights into incoming_ and hands them over. A
// malformed broadcast or unusable weights are ignored with a warning (warn_ignored): the
// learner publishes its weights again every second.
void WeightsSubscriber::run() {
  // The newest version decoded (handed over since: incoming_ holds what standby_ held),
  // for load_weights' "already loaded".
  std::optional<uint64_t> decoded;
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
        warn_ignored("a malformed broadcast", e.what());
      }
    }
    std::optional<uint64_t> loaded;
    if (newest) {
      try {
        loaded = load_weights(*newest, *incoming_, decoded);
      } catch (const bus::BadMessage& e) {
        warn_ignored("weights that cannot be loaded", e.what());
      }
    }
    if (loaded) {
      decoded = loaded;
      std::lock_guard lock(mutex_);
      // Newer than what waits in standby_ (taken or not): it replaces it.
      incoming_->swap_params(*standby_);
      standby_version_ = *loaded;
      ready_ = true;
    }
    if (loaded || shutdown_.load()) news_.notify_all();
  }
}

// Anything that reaches the port can send garbage as fast as it likes: a warning a second
// at most keeps the actor's log readable, and the next one says how many went unmentioned.
void WeightsSubscriber::warn_ignored(const char* what, const char* problem) {
  if (warnings_.admit()) spdlog::warn("ignored {}: {}{}", what, problem, warnings_.unmentioned());
}

}  // namespace polyak
