// The actor's weights subscriber: broadcasts are decoded on its own thread and swapped in by
// take() — the newest version, bit for bit, nothing allocated on the actor's thread; bad
// weights leave the network alone; a shutdown order is noted; malformed broadcasts are
// warned of at most once a second.
#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <spdlog/sinks/ringbuffer_sink.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <limits>
#include <memory>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "common/bus.h"
#include "common/config.h"
#include "common/network_policy.h"
#include "common/nn/tensor_io.h"
#include "common/policy_weights.h"
#include "common/rng.h"
#include "common/security.h"
#include "polyak/proto/control.capnp.h"
#include "tests/support/allocation_counter.h"

namespace polyak {
namespace {

nn::Mlp network(uint64_t seed) {
  nn::Mlp net(actor_layer_sizes(3, {8, 8}, 1), nn::Activation::kRelu, nn::Activation::kTanh, 1);
  Rng rng(seed);
  net.init_ddpg(rng);
  return net;
}

std::vector<float> params_of(const nn::Mlp& net) { return {net.params().begin(), net.params().end()}; }

// The warnings logged while it lives (the default logger's); the former logger is back after.
class WarningCapture {
 public:
  WarningCapture() : sink_(std::make_shared<spdlog::sinks::ringbuffer_sink_mt>(1000)), former_(spdlog::default_logger()) {
    auto logger = std::make_shared<spdlog::logger>("capture", sink_);
    logger->set_level(spdlog::level::warn);
    spdlog::set_default_logger(logger);
  }
  ~WarningCapture() { spdlog::set_default_logger(former_); }
  WarningCapture(const WarningCapture&) = delete;
  WarningCapture& operator=(const WarningCapture&) = delete;

  std::vector<std::string> messages() {
    std::vector<std::string> out;
    for (const auto& m : sink_->last_raw()) out.emplace_back(m.payload.data(), m.payload.size());
    return out;
  }

 private:
  std::shared_ptr<spdlog::sinks::ringbuffer_sink_mt> sink_;
  std::shared_ptr<spdlog::logger> former_;
};

class WeightsSubscriberTest : public ::testing::Test {
 protected:
  WeightsSubscriberTest() : publisher_(context_, zmq::socket_type::pub) {
    bus::configure_socket(publisher_);
    publisher_.bind(kEndpoint);
  }

  void publish_weights(const nn::Mlp& net, uint64_t version, bool spoil = false) {
    capnp::MallocMessageBuilder message;
    auto w = message.initRoot<proto::Broadcast>().initWeights();
    w.setVersion(version);
    auto layers = w.initLayers(nn::tensor_count(net));
    nn::write_tensors(net, "actor", layers);
    if (spoil) layers[0].getValues().set(0, std::numeric_limits<float>::quiet_NaN());
    auto frame = bus::to_frame(message);
    ASSERT_TRUE(publisher_.send(frame, zmq::send_flags::none));
  }
  void publish_garbage() { ASSERT_TRUE(publisher_.send(zmq::buffer(std::string_view("12345")), zmq::send_flags::none)); }
  void publish_shutdown() {
    capnp::MallocMessageBuilder message;
    message.initRoot<proto::Broadcast>().initShutdown().setReason("done");
    auto frame = bus::to_frame(message);
    ASSERT_TRUE(publisher_.send(frame, zmq::send_flags::none));
  }
  static constexpr const char* kEndpoint = "inproc://weights-subscriber-test";
  zmq::context_t context_{1};
  zmq::socket_t publisher_;
  std::unique_ptr<bus::Security> security_ = bus::Security::from_config(context_, RunConfig{}, bus::Role::kClient);
};

// A SUB socket drops what was published before it connected: publish until it takes.
TEST_F(WeightsSubscriberTest, SwapsInTheNewestWeightsBitForBit) {
  nn::Mlp actor = network(1);
  const std::vector<float> initial = params_of(actor);
  WeightsSubscriber subscriber(context_, kEndpoint, *security_, actor);
  const nn::Mlp learner = network(2);
  std::optional<uint64_t> taken;
  for (int i = 0; i < 200 && !taken; ++i) {
    publish_weights(learner, 7);
    subscriber.wait(10);
    taken = subscriber.take(actor);
  }
  ASSERT_EQ(taken, 7u);
  EXPECT_EQ(params_of(actor), params_of(learner));
  EXPECT_NE(params_of(actor), initial);
  EXPECT_EQ(subscriber.take(actor), std::nullopt);  // nothing new since

  // A burst of versions: the newest is what ends up in the network.
  for (uint64_t v = 8; v <= 20; ++v) publish_weights(network(v), v);
  nn::Mlp newest = network(20);
  for (int i = 0; i < 200 && taken != 20u; ++i) {
    subscriber.wait(10);
    if (const auto version = subscriber.take(actor)) taken = version;
  }
  EXPECT_EQ(taken, 20u);
  EXPECT_EQ(params_of(actor), params_of(newest));
}

TEST_F(WeightsSubscriberTest, TakingAllocatesNothingOnTheActorsThread) {
  nn::Mlp actor = network(1);
  WeightsSubscriber subscriber(context_, kEndpoint, *security_, actor);
  int swaps = 0;
  long allocations = 0;
  for (int i = 0; i < 400 && swaps < 5; ++i) {
    publish_weights(network(uint64_t(100 + i)), uint64_t(100 + i));
    subscriber.wait(10);
    ThreadAllocationCounter counter;
    swaps += subscriber.take(actor) ? 1 : 0;
    allocations += counter.count();
  }
  EXPECT_GE(swaps, 5);
  EXPECT_EQ(allocations, 0);
}

TEST_F(WeightsSubscriberTest, WeightsHoldingNaNAreIgnoredAndAShutdownIsNoted) {
  nn::Mlp actor = network(1);
  const std::vector<float> initial = params_of(actor);
  WeightsSubscriber subscriber(context_, kEndpoint, *security_, actor);
  for (int i = 0; i < 100 && !subscriber.shutdown_ordered(); ++i) {
    publish_weights(network(3), 5, /*spoil=*/true);
    publish_shutdown();
    subscriber.wait(10);
  }
  EXPECT_TRUE(subscriber.shutdown_ordered());
  EXPECT_EQ(subscriber.take(actor), std::nullopt);
  EXPECT_EQ(params_of(actor), initial);
}

// About a hundred malformed broadcasts a second, until two warnings came: without the
// limit both would come within 20 ms.
TEST_F(WeightsSubscriberTest, WarnsOfMalformedBroadcastsAtMostOnceASecondCountingTheRest) {
  WarningCapture warnings;  // outlives the subscriber, whose thread logs
  const auto start = std::chrono::steady_clock::now();
  const auto elapsed_s = [&] { return std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count(); };
  nn::Mlp actor = network(1);
  WeightsSubscriber subscriber(context_, kEndpoint, *security_, actor);
  while (warnings.messages().size() < 2 && elapsed_s() < 5) {
    publish_garbage();
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
  }
  const std::vector<std::string> logged = warnings.messages();
  const double seconds = elapsed_s();
  ASSERT_GE(logged.size(), 2u);
  EXPECT_LE(double(logged.size() - 1), seconds);  // a second between any two
  const std::string problem = "ignored a malformed broadcast: frame of 5 bytes is not a whole number of 8-byte words";
  EXPECT_EQ(logged[0], problem);
  EXPECT_THAT(logged[1], ::testing::MatchesRegex(problem + " \\([1-9][0-9]* more since the last warning\\)"));
}

}  // namespace
}  // namespace polyak
