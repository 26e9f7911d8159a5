// Environment step rate under uniform random actions, one core, for every registered
// environment (resets included when episodes end). Run pinned to an idle core:
//   taskset -c 1 build/release/bench/env_bench
#include <benchmark/benchmark.h>

#include <algorithm>
#include <string>
#include <vector>

#include "actor/envs/registry.h"
#include "common/rng.h"

namespace {

void BM_RandomSteps(benchmark::State& state, const std::string& id) {
  auto env = polyak::make_env(id);
  const auto& space = env->action_space();
  std::vector<float> obs(static_cast<size_t>(env->observation_space().size()));
  std::vector<float> action(static_cast<size_t>(space.size()));
  polyak::Rng rng(1);
  env->reset(0, obs);
  int64_t episodes = 0;
  for (auto _ : state) {
    if (space.is_discrete()) {
      action[0] = float(std::min(int(rng.uniform(0, space.discrete_n)), space.discrete_n - 1));
    } else {
      for (size_t i = 0; i < action.size(); ++i) action[i] = float(rng.uniform(space.low[i], space.high[i]));
    }
    const auto r = env->step(action, obs);
    if (r.terminated || r.truncated) {
      env->reset(std::nullopt, obs);
      ++episodes;
    }
  }
  state.counters["steps/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["episodes"] = double(episodes);
}

}  // namespace

int main(int argc, char** argv) {
  for (const auto& id : polyak::env_ids()) {
    benchmark::RegisterBenchmark(("BM_RandomSteps/" + id).c_str(), BM_RandomSteps, id);
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
