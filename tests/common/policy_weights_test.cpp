// The actor's broadcast decoder (read_broadcast, load_weights) against hostile broadcasts:
// each is refused naming the problem, the network stays as it was, and valid weights
// afterwards are still loaded.
#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include <functional>
#include <limits>
#include <optional>
#include <string>
#include <vector>

#include "common/network_policy.h"
#include "common/nn/tensor_io.h"
#include "common/policy_weights.h"
#include "common/rng.h"
#include "common/wire.h"
#include "polyak/proto/control.capnp.h"
#include "polyak/proto/episodes.capnp.h"
#include "tests/support/hostile_frames.h"

namespace polyak {
namespace {

using ::testing::HasSubstr;
using test::bytes_of;
using test::frame_of;

// Pendulum's actor network (3 observations, 1 action) with hidden layers {4, 4}.
nn::Mlp actor_network(uint64_t seed) {
  nn::Mlp net(actor_layer_sizes(3, {4, 4}, 1), nn::Activation::kRelu, nn::Activation::kTanh, 1);
  Rng rng(seed);
  net.init_ddpg(rng);
  return net;
}

std::vector<float> params_of(const nn::Mlp& net) { return {net.params().begin(), net.params().end()}; }

// A weights broadcast of `net`, version `version`, changed by `spoil` before it is sent.
std::string weights_frame(const nn::Mlp& net, uint64_t version,
                          const std::function<void(proto::PolicyWeights::Builder)>& spoil = {}) {
  capnp::MallocMessageBuilder message;
  auto w = message.initRoot<proto::Broadcast>().initWeights();
  w.setVersion(version);
  nn::write_tensors(net, "actor", w.initLayers(nn::tensor_count(net)));
  if (spoil) spoil(w);
  return bytes_of(bus::to_frame(message));
}

// What the actor makes of one broadcast frame, `net` holding version `loaded` (if any):
// loads weights (returns "" and notes their version in `loaded`), or the problem.
std::string apply(const std::string& bytes, nn::Mlp& net, std::optional<uint64_t>& loaded) {
  try {
    bus::InboundMessage message(frame_of(bytes));
    if (read_broadcast(message) != BroadcastKind::kWeights) return "not weights";
    if (const auto version = load_weights(message, net, loaded)) loaded = version;
    return "";
  } catch (const bus::BadMessage& e) {
    return e.what();
  }
}

using Hostile = test::HostileMessage;

std::vector<Hostile> hostile_broadcasts() {
  const nn::Mlp other = actor_network(2);
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  auto spoiled = [&](std::function<void(proto::PolicyWeights::Builder)> spoil) { return weights_frame(other, 9, spoil); };
  capnp::MallocMessageBuilder report;
  report.initRoot<proto::EpisodeReport>().setActorId(5);
  capnp::MallocMessageBuilder shutdown;
  shutdown.initRoot<proto::Broadcast>().initShutdown().setReason("training finished");
  return {
      {"garbage bytes", test::garbage(), "invalid Cap'n Proto framing"},
      {"a 5-byte frame", "12345", "5 bytes is not a whole number of 8-byte words"},
      {"an empty frame", "", "empty frame"},
      {"truncated weights", test::truncated(weights_frame(other, 9), 20), "invalid Cap'n Proto framing"},
      {"a pointer cycle", test::pointer_cycle(0), "malformed Cap'n Proto message"},
      {"a tensor claiming 2^29 values", test::claim_huge_list(weights_frame(other, 9), 4, 12),
       "malformed Cap'n Proto message"},
      {"a weight of the wrong shape", spoiled([](auto w) { w.getLayers()[0].getShape().set(1, 2); }),
       "tensor actor.0.weight has the wrong shape; expected 4x3"},
      {"values fewer than the shape", spoiled([](auto w) { w.getLayers()[3].initValues(3); }),
       "tensor actor.1.bias has the wrong shape; expected 4"},
      {"a tensor missing", spoiled([](auto w) { w.getLayers()[5].setName("actor.9.bias"); }),
       "tensor actor.2.bias is missing"},
      {"a layer too many", [&] {
         capnp::MallocMessageBuilder m;
         auto w = m.initRoot<proto::Broadcast>().initWeights();
         nn::write_tensors(other, "actor", w.initLayers(nn::tensor_count(other) + 1));
         nn::write_vector(std::vector<float>(4, 0.0f), "actor.3.bias", w.getLayers()[6]);
         return bytes_of(bus::to_frame(m));
       }(), "weights carry 7 tensors; the actor network has 6"},
      {"NaN in a weight", spoiled([=](auto w) { wire::floats(w.getLayers()[2].getValues())[5] = nan; }),
       "tensor actor.1.weight holds a non-finite value at 5"},
      {"Inf in a bias", spoiled([=](auto w) { wire::floats(w.getLayers()[1].getValues())[0] = -inf; }),
       "tensor actor.0.bias holds a non-finite value at 0"},
      {"an unknown union member", test::with_discriminant(bytes_of(bus::to_frame(shutdown)), 3),
       "unknown broadcast kind 3"},
      {"an episode report on the broadcast socket", bytes_of(bus::to_frame(report)), "unknown broadcast kind 5"},
  };
}

TEST(BroadcastDecoderTest, RefusesEveryHostileBroadcastNamingTheProblemAndKeepsTheNetwork) {
  nn::Mlp net = actor_network(1);
  const std::vector<float> original = params_of(net);
  std::optional<uint64_t> loaded = 4;
  for (const Hostile& h : hostile_broadcasts()) {
    SCOPED_TRACE(h.name);
    EXPECT_THAT(apply(h.bytes, net, loaded), HasSubstr(h.problem));
    EXPECT_EQ(params_of(net), original);        // untouched
    EXPECT_EQ(loaded, 4u);
  }
  // Still taking weights: the next valid ones are loaded.
  const nn::Mlp newer = actor_network(3);
  EXPECT_EQ(apply(weights_frame(newer, 5), net, loaded), "");
  EXPECT_EQ(params_of(net), params_of(newer));
  EXPECT_EQ(loaded, 5u);
}

TEST(BroadcastDecoderTest, TellsWeightsHeartbeatsAndShutdownsApart) {
  capnp::MallocMessageBuilder heartbeat, shutdown;
  heartbeat.initRoot<proto::Broadcast>().initHeartbeat().setSender("learner");
  shutdown.initRoot<proto::Broadcast>().initShutdown().setReason("training finished");
  bus::InboundMessage h(bus::to_frame(heartbeat)), s(bus::to_frame(shutdown)), w(frame_of(weights_frame(actor_network(1), 1)));
  EXPECT_EQ(read_broadcast(h), BroadcastKind::kHeartbeat);
  EXPECT_EQ(read_broadcast(s), BroadcastKind::kShutdown);
  EXPECT_EQ(read_broadcast(w), BroadcastKind::kWeights);
}

TEST(BroadcastDecoderTest, SkipsWeightsOfTheVersionInUseAndTakesAnyOther) {
  nn::Mlp net = actor_network(1);
  bus::InboundMessage first(frame_of(weights_frame(actor_network(2), 6)));
  EXPECT_EQ(load_weights(first, net, std::nullopt), 6u);
  bus::InboundMessage same(frame_of(weights_frame(actor_network(3), 6)));
  EXPECT_EQ(load_weights(same, net, 6), std::nullopt);  // version 6 is loaded already
  EXPECT_EQ(params_of(net), params_of(actor_network(2)));
  bus::InboundMessage older(frame_of(weights_frame(actor_network(3), 2)));  // a resumed learner's
  EXPECT_EQ(load_weights(older, net, 6), 2u);
  EXPECT_EQ(params_of(net), params_of(actor_network(3)));
}

TEST(BroadcastDecoderTest, ANetworkWithoutWeightsTakesEvenVersionZero) {
  nn::Mlp net = actor_network(1);
  bus::InboundMessage initial(frame_of(weights_frame(actor_network(2), 0)));  // a fresh learner's
  EXPECT_EQ(load_weights(initial, net, std::nullopt), 0u);
  EXPECT_EQ(params_of(net), params_of(actor_network(2)));
}

}  // namespace
}  // namespace polyak
