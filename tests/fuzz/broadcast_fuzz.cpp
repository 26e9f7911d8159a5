// Any bytes as a broadcast from the learner to an actor: read, and if weights, loaded or
// refused with bus::BadMessage; never crashes. The network changes only when weights were
// loaded, and then holds only finite values.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "actor/actor_loop.h"
#include "common/network_policy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // The actor network of Pendulum-v1 (3 observations, 1 action) with hidden layers {4, 4}.
  static polyak::nn::Mlp net(polyak::actor_layer_sizes(3, {4, 4}, 1), polyak::nn::Activation::kRelu,
                             polyak::nn::Activation::kTanh, 1);
  const std::vector<float> before(net.params().begin(), net.params().end());
  polyak::ActorSummary summary;
  summary.policy_version = 7;
  const bool have_weights_before = (size % 2) == 0;  // half the inputs meet weights already loaded
  bool have_weights = have_weights_before;
  bool loaded = false;
  try {
    polyak::bus::InboundMessage message(zmq::message_t(data, size));
    if (polyak::read_broadcast(message) == polyak::BroadcastKind::kWeights) {
      loaded = polyak::load_weights(message, net, summary, have_weights);
    }
  } catch (const polyak::bus::BadMessage&) {
  }
  const auto after = net.params();
  if (!loaded) {
    // Refused or not weights: nothing changed.
    if (!std::equal(after.begin(), after.end(), before.begin())) std::abort();
    if (have_weights != have_weights_before || summary.weight_updates != 0 || summary.policy_version != 7) std::abort();
  } else {
    if (!have_weights || summary.weight_updates != 1) std::abort();
    for (float x : after) {
      if (!std::isfinite(x)) std::abort();
    }
  }
  return 0;
}
