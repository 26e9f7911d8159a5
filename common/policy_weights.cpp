#include "common/policy_weights.h"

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

void PolicyPublisher::publish(const nn::Mlp& policy, uint64_t version, uint64_t updates, uint64_t env_steps) {
  capnp::MallocMessageBuilder message;
  auto w = message.initRoot<proto::Broadcast>().initWeights();
  w.setVersion(version);
  w.setUpdates(updates);
  w.setEnvSteps(env_steps);
  nn::write_tensors(policy, "actor", w.initLayers(nn::tensor_count(policy)));
  send(message);
  last_send_s_ = now_seconds();
}

void PolicyPublisher::republish_if_due(const nn::Mlp& policy, uint64_t version, uint64_t updates, uint64_t env_steps) {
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

}  // namespace polyak
