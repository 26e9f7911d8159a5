// D4PG update throughput: updates per second on random batches, for the sizes of
// pendulum-d4pg.toml (64-64, batch 100) and d4pg-default.toml (400-300, batch 256), with 51
// atoms; beside learner_bench's TD3 figures, what the categorical critic costs. Run pinned
// to one idle core:
//   taskset -c 0 build/release/bench/d4pg_bench
#include <benchmark/benchmark.h>

#include "common/denormals.h"
#include "common/rng.h"
#include "learner/d4pg.h"

namespace {

void BM_D4pgUpdate(benchmark::State& state, int obs_dim, int action_dim, std::vector<int> hidden, int batch) {
  polyak::learner::D4pgOptions o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = hidden;
  o.batch_size = batch;
  o.v_min = -820;
  o.v_max = 0;
  polyak::learner::D4pg d4pg(o);
  polyak::replay::Batch b(obs_dim, action_dim, batch);
  polyak::Rng rng(1);
  for (auto* m : {&b.obs, &b.next_obs, &b.actions}) {
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = float(rng.uniform(-1, 1));
  }
  for (Eigen::Index i = 0; i < batch; ++i) b.rewards[i] = float(rng.uniform(-48, 0));  // Pendulum's 3-step returns
  b.discounts.setConstant(0.98f * 0.98f * 0.98f);
  for (auto _ : state) {
    auto s = d4pg.update(b);
    benchmark::DoNotOptimize(s);
  }
  state.counters["updates/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
}

// Pendulum-v1: obs 3, action 1. BipedalWalker-v3: obs 24, action 4.
BENCHMARK_CAPTURE(BM_D4pgUpdate, pendulum_64x64_b100, 3, 1, std::vector<int>{64, 64}, 100)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_D4pgUpdate, pendulum_400x300_b256, 3, 1, std::vector<int>{400, 300}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_D4pgUpdate, bipedal_400x300_b256, 24, 4, std::vector<int>{400, 300}, 256)->Unit(benchmark::kMicrosecond);

}  // namespace

// Subnormals flushed to zero, as the learner runs its updates (common/denormals.h).
int main(int argc, char** argv) {
  polyak::flush_denormals_to_zero();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
