// Actor throughput: environment steps per second with policy inference and exploration
// noise, as the actor loop does them (without the network), for 1, 4 and 16 environments
// per actor (one batched forward pass for all of them). Run pinned to one idle core:
//   taskset -c 1 build/release/bench/actor_bench
#include <benchmark/benchmark.h>

#include <algorithm>
#include <memory>
#include <string>
#include <vector>

#include "actor/envs/registry.h"
#include "common/network_policy.h"
#include "actor/noise.h"
#include "common/bus.h"
#include "common/nn/tensor_io.h"
#include "common/policy_weights.h"
#include "common/rng.h"
#include "polyak/proto/control.capnp.h"

namespace {

// K environments acted for by one forward pass of K columns, as the actor loop does with
// actor.envs = K; counts environment steps.
void BM_ActorStep(benchmark::State& state, std::string id, std::vector<int> hidden, int k) {
  std::vector<std::unique_ptr<polyak::Env>> envs;
  for (int e = 0; e < k; ++e) envs.push_back(polyak::make_env(id));
  const auto& space = envs[0]->action_space();
  const int od = envs[0]->observation_space().size(), ad = space.size();
  polyak::NetworkPolicy policy(od, hidden, space, k);
  polyak::Rng rng(1);
  policy.network().init(rng, 3e-3);
  auto noise = polyak::make_noise({polyak::NoiseKind::kGaussian, 0.1, 0.15, 1e-2}, ad, polyak::Rng(2));
  std::vector<std::vector<float>> obs(static_cast<size_t>(k), std::vector<float>(static_cast<size_t>(od)));
  std::vector<float> a(static_cast<size_t>(ad)), eps(a.size()), env_a(a.size());
  Eigen::MatrixXf batch(od, k);
  for (int e = 0; e < k; ++e) envs[size_t(e)]->reset(uint64_t(e), obs[size_t(e)]);
  for (auto _ : state) {
    for (int e = 0; e < k; ++e) std::copy(obs[size_t(e)].begin(), obs[size_t(e)].end(), batch.col(e).data());
    const auto mu = policy.forward(batch);
    for (int e = 0; e < k; ++e) {
      noise->sample(eps);
      for (int i = 0; i < ad; ++i) a[size_t(i)] = std::clamp(mu(i, e) + eps[size_t(i)], -1.0f, 1.0f);
      polyak::scale_action(space, a, env_a);
      auto& env = *envs[size_t(e)];
      const auto r = env.step(env_a, obs[size_t(e)]);
      if (r.terminated || r.truncated) env.reset(std::nullopt, obs[size_t(e)]);
    }
  }
  state.counters["steps/s"] = benchmark::Counter(double(state.iterations()) * k, benchmark::Counter::kIsRate);
}

void BM_EnvStepOnly(benchmark::State& state) {
  auto env = polyak::make_env("Pendulum-v1");
  std::vector<float> obs(3), a{0.5f};
  env->reset(0, obs);
  for (auto _ : state) {
    const auto r = env->step(a, obs);
    if (r.truncated) env->reset(std::nullopt, obs);
  }
  state.counters["steps/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
}

// What an actor spends taking new weights from a broadcast (decode, check, copy into its
// network): the time its environments wait, once per publish.
void BM_LoadWeights(benchmark::State& state, std::vector<int> hidden) {
  polyak::nn::Mlp learner_actor({24, hidden[0], hidden[1], 4}, polyak::nn::Activation::kRelu,
                                polyak::nn::Activation::kTanh, 1);
  polyak::Rng rng(1);
  learner_actor.init_ddpg(rng);
  capnp::MallocMessageBuilder message;
  auto w = message.initRoot<polyak::proto::Broadcast>().initWeights();
  polyak::nn::write_tensors(learner_actor, "actor", w.initLayers(polyak::nn::tensor_count(learner_actor)));
  const zmq::message_t frame = polyak::bus::to_frame(message);
  polyak::nn::Mlp net = learner_actor;
  uint64_t version = 0;
  for (auto _ : state) {
    w.setVersion(++version);  // a new version each time, as the learner publishes
    zmq::message_t copy = polyak::bus::to_frame(message);
    polyak::bus::InboundMessage inbound(std::move(copy));
    benchmark::DoNotOptimize(polyak::load_weights(inbound, net, version - 1));
  }
  (void)frame;
  state.counters["params"] = double(net.num_params());
}

BENCHMARK_CAPTURE(BM_LoadWeights, bipedal_64x64, std::vector<int>{64, 64})->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_LoadWeights, bipedal_256x256, std::vector<int>{256, 256})->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_LoadWeights, bipedal_400x300, std::vector<int>{400, 300})->Unit(benchmark::kMicrosecond);

BENCHMARK_CAPTURE(BM_ActorStep, pendulum_256x256_envs1, "Pendulum-v1", std::vector<int>{256, 256}, 1);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_256x256_envs4, "Pendulum-v1", std::vector<int>{256, 256}, 4);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_256x256_envs16, "Pendulum-v1", std::vector<int>{256, 256}, 16);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_400x300_envs1, "Pendulum-v1", std::vector<int>{400, 300}, 1);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_400x300_envs4, "Pendulum-v1", std::vector<int>{400, 300}, 4);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_400x300_envs16, "Pendulum-v1", std::vector<int>{400, 300}, 16);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_64x64_envs1, "Pendulum-v1", std::vector<int>{64, 64}, 1);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_64x64_envs4, "Pendulum-v1", std::vector<int>{64, 64}, 4);
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_64x64_envs16, "Pendulum-v1", std::vector<int>{64, 64}, 16);
BENCHMARK_CAPTURE(BM_ActorStep, bipedal_256x256_envs1, "BipedalWalker-v3", std::vector<int>{256, 256}, 1);
BENCHMARK_CAPTURE(BM_ActorStep, bipedal_256x256_envs4, "BipedalWalker-v3", std::vector<int>{256, 256}, 4);
BENCHMARK_CAPTURE(BM_ActorStep, bipedal_256x256_envs16, "BipedalWalker-v3", std::vector<int>{256, 256}, 16);
BENCHMARK_CAPTURE(BM_ActorStep, bipedal_400x300_envs1, "BipedalWalker-v3", std::vector<int>{400, 300}, 1);
BENCHMARK_CAPTURE(BM_ActorStep, bipedal_400x300_envs4, "BipedalWalker-v3", std::vector<int>{400, 300}, 4);
BENCHMARK_CAPTURE(BM_ActorStep, bipedal_400x300_envs16, "BipedalWalker-v3", std::vector<int>{400, 300}, 16);
BENCHMARK(BM_EnvStepOnly);

}  // namespace

BENCHMARK_MAIN();
