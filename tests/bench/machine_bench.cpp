// What one core of this machine can do, so that every kernel figure can be given as a
// fraction of it: the fp32 FMA peak (independent fused multiply-adds on registers, no
// memory traffic) and Eigen's single-threaded GEMM on large and on learner-sized matrices.
// Run pinned to one idle core:  taskset -c 0 build/release/bench/machine_bench
#include <benchmark/benchmark.h>
#include <immintrin.h>

#include <Eigen/Dense>

namespace {

// 16 independent accumulators: enough chains to hide the FMA latency (4 cycles) on two FMA
// ports (Zen 5: 2 x 512-bit FMA per cycle), so the loop runs at the FMA throughput.
constexpr int kChains = 16;

#if defined(__AVX512F__)
constexpr int kLanes = 16;
using Vec = __m512;
inline Vec fma(Vec a, Vec b, Vec c) { return _mm512_fmadd_ps(a, b, c); }
inline Vec splat(float x) { return _mm512_set1_ps(x); }
inline float sum(Vec v) { return _mm512_reduce_add_ps(v); }
#elif defined(__AVX2__) && defined(__FMA__)
constexpr int kLanes = 8;
using Vec = __m256;
inline Vec fma(Vec a, Vec b, Vec c) { return _mm256_fmadd_ps(a, b, c); }
inline Vec splat(float x) { return _mm256_set1_ps(x); }
inline float sum(Vec v) {
  alignas(32) float lanes[8];
  _mm256_store_ps(lanes, v);
  float s = 0;
  for (float x : lanes) s += x;
  return s;
}
#else
#error "machine_bench needs AVX2+FMA or AVX-512 (build with -march=native)"
#endif

void BM_PeakFma(benchmark::State& state) {
  Vec acc[kChains];
  for (int i = 0; i < kChains; ++i) acc[i] = splat(1.0f + 1e-3f * float(i));
  // x * a + b with a < 1 and b small: the values stay bounded and normal for any count.
  const Vec a = splat(0.999f), b = splat(1e-3f);
  constexpr int kInner = 1024;
  for (auto _ : state) {
    for (int k = 0; k < kInner; ++k) {
      for (int i = 0; i < kChains; ++i) acc[i] = fma(acc[i], a, b);
    }
    benchmark::ClobberMemory();
  }
  float total = 0;
  for (int i = 0; i < kChains; ++i) total += sum(acc[i]);
  benchmark::DoNotOptimize(total);
  const double flops = 2.0 * kLanes * kChains * kInner;  // a multiply and an add per lane
  state.counters["GFLOP/s"] = benchmark::Counter(flops * double(state.iterations()) * 1e-9, benchmark::Counter::kIsRate);
  state.counters["lanes"] = kLanes;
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
