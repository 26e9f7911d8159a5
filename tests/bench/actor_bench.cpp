// Actor throughput: environment steps per second with policy inference and exploration
// noise, as the actor loop does them (without the network), for Pendulum-v1.
#include <benchmark/benchmark.h>

#include <algorithm>

#include "actor/envs/registry.h"
#include "actor/network_policy.h"
#include "actor/noise.h"
#include "common/rng.h"

namespace {

void BM_ActorStep(benchmark::State& state, std::vector<int> hidden) {
  auto env = polyak::make_env("Pendulum-v1");
  const int od = env->observation_space().size(), ad = env->action_space().size();
  polyak::NetworkPolicy policy(od, hidden, env->action_space());
  polyak::Rng rng(1);
  policy.network().init_ddpg(rng);
  auto noise = polyak::make_noise({"gaussian", 0.1, 0.15, 1e-2}, ad, polyak::Rng(2));
  std::vector<float> obs(static_cast<size_t>(od)), a(static_cast<size_t>(ad)), eps(a.size()), env_a(a.size());
  Eigen::MatrixXf col(od, 1);
  env->reset(0, obs);
  for (auto _ : state) {
    std::copy(obs.begin(), obs.end(), col.data());
    const auto mu = policy.forward(col);
    noise->sample(eps);
    for (int i = 0; i < ad; ++i) a[size_t(i)] = std::clamp(mu(i, 0) + eps[size_t(i)], -1.0f, 1.0f);
    polyak::scale_action(env->action_space(), a, env_a);
    const auto r = env->step(env_a, obs);
    if (r.terminated || r.truncated) env->reset(std::nullopt, obs);
  }
  state.counters["steps/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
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

BENCHMARK_CAPTURE(BM_ActorStep, pendulum_64x64, std::vector<int>{64, 64});
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_256x256, std::vector<int>{256, 256});
BENCHMARK_CAPTURE(BM_ActorStep, pendulum_400x300, std::vector<int>{400, 300});
BENCHMARK(BM_EnvStepOnly);

}  // namespace

BENCHMARK_MAIN();
