// Learner update throughput: TD3, DDPG, SAC and DQN updates per second (and GFLOP/s) on
// random batches, for the network sizes and batch sizes the configs use, and as a share of
// the FMA peak probed beside each run (of_peak). Run pinned to one idle core:
//   taskset -c 0 build/release/bench/learner_bench
#include <benchmark/benchmark.h>

#include <chrono>

#include "common/denormals.h"
#include "common/rng.h"
#include "learner/dqn.h"
#include "learner/sac.h"
#include "learner/td3.h"
#include "tests/bench/peak_fma.h"

namespace {

using polyak::learner::Td3;
using polyak::learner::Td3Options;

// How long the FMA peak is probed before and after each benchmark's updates.
constexpr double kProbeSeconds = 0.1;

// Multiply-adds of one dense layer stack for one sample.
double macs(int in, const std::vector<int>& hidden, int out) {
  double m = 0;
  int prev = in;
  for (int h : hidden) {
    m += double(prev) * h;
    prev = h;
  }
  return m + double(prev) * out;
}

// FLOPs of one update (2 per multiply-add): target (actor' + critics' forward), critic
// forward + backward (dW and dx, ~3x forward), and every policy_delay updates the actor
// step (actor forward + critic forward + critic dx + actor backward).
double update_flops(const Td3Options& o) {
  const double actor = macs(o.obs_dim, o.hidden, o.action_dim);
  const double critic = macs(o.obs_dim + o.action_dim, o.hidden, 1);
  const double target = actor + o.num_critics * critic;
  const double critics = o.num_critics * 3 * critic;
  const double actor_step = (actor + critic + critic + 2 * actor) / o.policy_delay;
  return 2.0 * o.batch_size * (target + critics + actor_step);
}

// SAC (learner/sac.cpp): target (actor forward, 2 target critics), the critics (2 x 3), and
// every policy_delay updates the actor step: actor forward, 2 critic forwards and dx, actor
// backward. The actor has 2|A| outputs (mean and log-std).
double sac_flops(const polyak::learner::SacOptions& o) {
  const double actor = macs(o.obs_dim, o.hidden, 2 * o.action_dim);
  const double critic = macs(o.obs_dim + o.action_dim, o.hidden, 1);
  const double target = actor + 2 * critic;
  const double actor_step = (actor + 4 * critic + 2 * actor) / o.policy_delay;
  return 2.0 * o.batch_size * (target + 2 * 3 * critic + actor_step);
}

// DQN (learner/dqn.cpp): the online and the target network on s', then forward and backward
// on s: 5 passes of a network with bins x |A| outputs.
double dqn_flops(const polyak::learner::DqnOptions& o) {
  return 2.0 * o.batch_size * 5 * macs(o.obs_dim, o.hidden, o.bins * o.action_dim);
}

// Runs `algorithm`'s update on one random batch for the benchmark's iterations and reports
// updates/s, GFLOP/s (of `flops_per_update`) and its share of the FMA peak.
template <class Algorithm>
void measure(benchmark::State& state, Algorithm& algorithm, int obs_dim, int action_dim, int batch,
             double flops_per_update) {
  polyak::replay::Batch b(obs_dim, action_dim, batch);
  polyak::Rng rng(1);
  for (auto* m : {&b.obs, &b.next_obs, &b.actions}) {
    for (Eigen::Index i = 0; i < m->size(); ++i) m->data()[i] = float(rng.uniform(-1, 1));
  }
  for (Eigen::Index i = 0; i < batch; ++i) b.rewards[i] = float(rng.uniform(-1, 1));
  b.discounts.setConstant(0.99f);
  // The FMA peak just before and just after the updates (this VM's clock drifts): of_peak is
  // the updates' GFLOP/s over the mean of the two probes.
  const double peak_before = polyak::bench::peak_fma_gflops(kProbeSeconds);
  const auto start = std::chrono::steady_clock::now();
  for (auto _ : state) {
    auto s = algorithm.update(b);
    benchmark::DoNotOptimize(s);
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  const double peak_after = polyak::bench::peak_fma_gflops(kProbeSeconds);
  const double flops = flops_per_update * double(state.iterations());
  state.counters["updates/s"] = benchmark::Counter(double(state.iterations()), benchmark::Counter::kIsRate);
  state.counters["GFLOP/s"] = benchmark::Counter(flops * 1e-9, benchmark::Counter::kIsRate);
  state.counters["peak"] = 0.5 * (peak_before + peak_after);
  state.counters["of_peak"] = flops * 1e-9 / seconds / state.counters["peak"];
}

void BM_Update(benchmark::State& state, bool ddpg, int obs_dim, int action_dim, std::vector<int> hidden, int batch) {
  Td3Options o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = hidden;
  o.batch_size = batch;
  if (ddpg) o = polyak::learner::ddpg_options(o);
  Td3 td3(o);
  measure(state, td3, obs_dim, action_dim, batch, update_flops(o));
}

void BM_Sac(benchmark::State& state, int obs_dim, int action_dim, std::vector<int> hidden, int batch) {
  polyak::learner::SacOptions o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.hidden = hidden;
  o.batch_size = batch;
  polyak::learner::Sac sac(o);
  measure(state, sac, obs_dim, action_dim, batch, sac_flops(o));
}

void BM_Dqn(benchmark::State& state, int obs_dim, int action_dim, int bins, std::vector<int> hidden, int batch) {
  polyak::learner::DqnOptions o;
  o.obs_dim = obs_dim;
  o.action_dim = action_dim;
  o.bins = bins;
  o.hidden = hidden;
  o.batch_size = batch;
  polyak::learner::Dqn dqn(o);
  measure(state, dqn, obs_dim, action_dim, batch, dqn_flops(o));
}

// Pendulum-v1: obs 3, action 1. BipedalWalker-v3: obs 24, action 4.
BENCHMARK_CAPTURE(BM_Update, td3_pendulum_64x64_b100, false, 3, 1, std::vector<int>{64, 64}, 100)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Update, td3_pendulum_256x256_b256, false, 3, 1, std::vector<int>{256, 256}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Update, td3_pendulum_400x300_b256, false, 3, 1, std::vector<int>{400, 300}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Update, ddpg_pendulum_400x300_b256, true, 3, 1, std::vector<int>{400, 300}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Update, td3_bipedal_400x300_b256, false, 24, 4, std::vector<int>{400, 300}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Update, td3_bipedal_256x256_b256, false, 24, 4, std::vector<int>{256, 256}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Sac, sac_bipedal_256x256_b256, 24, 4, std::vector<int>{256, 256}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Sac, sac_pendulum_256x256_b256, 3, 1, std::vector<int>{256, 256}, 256)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Dqn, dqn_pendulum_64x64_b100, 3, 1, 11, std::vector<int>{64, 64}, 100)->Unit(benchmark::kMicrosecond);
BENCHMARK_CAPTURE(BM_Dqn, dqn_bipedal_64x64_b32, 24, 4, 11, std::vector<int>{64, 64}, 32)->Unit(benchmark::kMicrosecond);

}  // namespace

// As the learner runs its updates: subnormals flushed to zero (common/denormals.h). Without
// it, Adam's moments of dead units turn subnormal after some thousand iterations and the
// figures depend on how long the benchmark ran.
int main(int argc, char** argv) {
  polyak::flush_denormals_to_zero();
  benchmark::Initialize(&argc, argv);
  if (benchmark::ReportUnrecognizedArguments(argc, argv)) return 1;
  benchmark::RunSpecifiedBenchmarks();
  benchmark::Shutdown();
  return 0;
}
