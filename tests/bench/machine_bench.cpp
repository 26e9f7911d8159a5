// What one core of this machine can do, so that every kernel figure can be given as a
// fraction of it: the fp32 FMA peak (independent fused multiply-adds on registers, no
// memory traffic) and Eigen's single-threaded GEMM on large and on learner-sized matrices.
// Run pinned to one idle core:  taskset -c 0 build/release/bench/machine_bench
#include <benchmark/benchmark.h>

#include <Eigen/Dense>

#include "tests/bench/peak_fma.h"

namespace {

void BM_PeakFma(benchmark::State& state) {
  using namespace polyak::bench;
  constexpr long kRounds = 16;  // per iteration: the chains' set-up and sum cost < 0.1%
  float total = 0;
  for (auto _ : state) total += run_fma_rounds(kRounds);
  benchmark::DoNotOptimize(total);
  state.counters["GFLOP/s"] = benchmark::Counter(kFmaRoundFlops * kRounds * double(state.iterations()) * 1e-9,
                                                 benchmark::Counter::kIsRate);
  state.counters["lanes"] = kFmaLanes;
}

// C = A * B, single-threaded Eigen (no OpenMP in this build), all m x k times k x n.
void BM_Gemm(benchmark::State& state) {
  const Eigen::Index m = state.range(0), k = state.range(1), n = state.range(2);
  Eigen::MatrixXf A = Eigen::MatrixXf::Random(m, k), B = Eigen::MatrixXf::Random(k, n), C(m, n);
  for (auto _ : state) {
    C.noalias() = A * B;
    benchmark::DoNotOptimize(C.data());
    benchmark::ClobberMemory();
  }
  state.counters["GFLOP/s"] =
      benchmark::Counter(2.0 * double(m) * double(k) * double(n) * double(state.iterations()) * 1e-9,
                         benchmark::Counter::kIsRate);
}

}  // namespace

BENCHMARK(BM_PeakFma);
// Large: what Eigen's GEMM reaches when the matrices are big enough to amortise packing.
BENCHMARK(BM_Gemm)->Args({1024, 1024, 1024})->Args({2048, 2048, 2048})->Unit(benchmark::kMillisecond);
// Learner-sized: a 256-256 and a 400-300 hidden layer over a batch of 256, and 64-64 over 100.
BENCHMARK(BM_Gemm)->Args({256, 256, 256})->Args({300, 400, 256})->Args({64, 64, 100})->Unit(benchmark::kMicrosecond);

BENCHMARK_MAIN();
