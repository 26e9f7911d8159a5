// Environment step rate under uniform random actions, one core, for every registered
// environment (resets included when episodes end); for image environments also with the
// observation as bytes (Env::step_bytes, what the float conversion costs) and with several
// environments stepped in turn, as an actor with actor.envs = N does (each iteration one step
// of one of them). Run pinned to an idle core:
//   taskset -c 1 build/release/bench/env_bench
#include <benchmark/benchmark.h>

#include <algorithm>
#include <memory>
#include <type_traits>
#include <string>
#include <vector>

#include "actor/envs/registry.h"
#include "actor/envs/spec.h"
#include "common/rng.h"

namespace {

void random_action(const polyak::Space& space, polyak::Rng& rng, std::vector<float>& action) {
  if (space.is_discrete()) {
    action[0] = float(std::min(int(rng.uniform(0, space.discrete_n)), space.discrete_n - 1));
  } else {
    for (size_t i = 0; i < action.size(); ++i) action[i] = float(rng.uniform(space.low[i], space.high[i]));
  }
}

// `count` environments of `id` stepped in turn, observations as floats or (bytes) as bytes.
template <class T>
void random_steps(benchmark::State& state, const std::string& id, int count) {
  std::vector<std::unique_ptr<polyak::Env>> envs;
  std::vector<std::vector<T>> obs;
  for (int k = 0; k < count; ++k) {
    envs.push_back(polyak::make_env(id));
    obs.emplace_back(static_cast<size_t>(envs.back()->observation_space().size()));
    if constexpr (std::is_same_v<T, float>) {
      envs.back()->reset(uint64_t(k), obs.back());
    } else {
      envs.back()->reset_bytes(uint64_t(k), obs.back());
    }
  }
  const auto& space = envs[0]->action_space();
  std::vector<float> action(static_cast<size_t>(space.size()));
  polyak::Rng rng(1);
  int64_t episodes = 0;
  size_t k = 0;
  for (auto _ : state) {
    random_action(space, rng, action);
    polyak::StepResult r;
    if constexpr (std::is_same_v<T, float>) {
      r = envs[k]->step(action, obs[k]);
    } else {
      r = envs[k]->step_bytes(action, obs[k]);
    }
    if (r.terminated || r.truncated) {
      if constexpr (std::is_same_v<T, float>) {
        envs[k]->reset(std::nullopt, obs[k]);
      } else {
        envs[k]->reset_bytes(std::nullopt, obs[k]);
      }
      ++episodes;
    }
    k = (k + 1) % envs.size();
  }
  state.counters["steps/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["episodes"] = double(episodes);
}

}  // namespace

int main(int argc, char** argv) {
  for (const auto& id : polyak::env_ids()) {
    benchmark::RegisterBenchmark(("BM_RandomSteps/" + id).c_str(), [id](benchmark::State& s) { random_steps<float>(s, id, 1); });
    if (polyak::env_spec(id).observation.dtype != polyak::Dtype::kUint8) continue;
    for (int count : {1, 4, 16}) {
      const std::string name = "BM_RandomStepsBytes/" + id + "/envs:" + std::to_string(count);
      benchmark::RegisterBenchmark(name.c_str(), [id, count](benchmark::State& s) { random_steps<uint8_t>(s, id, count); });
    }
  }
  benchmark::Initialize(&argc, argv);
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
