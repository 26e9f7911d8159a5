// The weights protocol, learner -> actors: proto::Broadcast on an XPUB/SUB pair, latest
// wins. The learner's side is PolicyPublisher (here); the actor's side, which decodes and
// checks the newest weights on a thread of its own, is WeightsSubscriber
// (actor/actor_loop.h for now). Both sides read and write the same schema
// (proto/control.capnp, proto/weights.capnp) through common/nn/tensor_io.h.
#pragma once

#include <string>
#include <zmq.hpp>

#include "common/bus.h"
#include "common/nn/mlp.h"
#include "common/security.h"

namespace polyak {

// Publishes the policy on an XPUB socket, which also tells who subscribes: a new
// subscriber (an actor that started, restarted or reconnected) gets the newest weights at
// once rather than at the next publication, and every second the current weights go out
// again for anyone who missed them. Sends never block: a slow subscriber loses old
// weights (high-water mark 4) rather than queueing them.
class PolicyPublisher {
 public:
  // Binds `endpoint` (tcp://host:* picks a port). Throws zmq::error_t if it cannot.
  PolicyPublisher(zmq::context_t& context, const std::string& endpoint, bus::Security& security);
  PolicyPublisher(const PolicyPublisher&) = delete;
  PolicyPublisher& operator=(const PolicyPublisher&) = delete;

  const std::string& endpoint() const { return endpoint_; }

  // Sends `policy` as version `version` ("actor.<layer>.weight/bias" tensors).
  void publish(const nn::Mlp& policy, uint64_t version, uint64_t updates, uint64_t env_steps);
  // Sends the same again if a subscriber arrived or a second has passed since the last send.
  void republish_if_due(const nn::Mlp& policy, uint64_t version, uint64_t updates, uint64_t env_steps);
  // Tells every actor to stop.
  void shutdown(const std::string& reason);

 private:
  bool new_subscriber();  // reads every pending subscription; never blocks
  void send(capnp::MessageBuilder& message);

  zmq::socket_t socket_;
  std::string endpoint_;
  double last_send_s_ = 0;
};

}  // namespace polyak
