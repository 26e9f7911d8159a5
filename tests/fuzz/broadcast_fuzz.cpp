// Any bytes as a broadcast from the learner to an actor: read, and if weights, loaded or
// refused with bus::BadMessage; never crashes. The network changes only when weights were
// loaded (never those of the version already loaded), and then holds only finite values.
#include <cmath>
#include <cstdint>
#include <cstdlib>
#include <optional>
#include <vector>

#include "common/network_policy.h"
#include "common/policy_weights.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  // The actor network of Pendulum-v1 (3 observations, 1 action) with hidden layers {4, 4}.
  static polyak::nn::Mlp net(polyak::actor_layer_sizes(3, {4, 4}, 1), polyak::nn::Activation::kRelu,
                             polyak::nn::Activation::kTanh, 1);
  const std::vector<float> before(net.params().begin(), net.params().end());
  // Half the inputs meet version 7 loaded already, half a network without weights.
  const std::optional<uint64_t> loaded_version = (size % 2) == 0 ? std::optional<uint64_t>(7) : std::nullopt;
  std::optional<uint64_t> loaded;
  try {
    polyak::bus::InboundMessage message(zmq::message_t(data, size));
    if (polyak::read_broadcast(message) == polyak::BroadcastKind::kWeights) {
      loaded = polyak::load_weights(message, net, loaded_version);
    }
  } catch (const polyak::bus::BadMessage&) {
  }
  const auto after = net.params();
  if (!loaded) {
    // Refused, not weights, or the version loaded already: nothing changed.
    if (!std::equal(after.begin(), after.end(), before.begin())) std::abort();
  } else {
    if (loaded == loaded_version) std::abort();
    for (float x : after) {
      if (!std::isfinite(x)) std::abort();
    }
  }
  return 0;
}
