// The fp32 FMA peak of one core: independent fused multiply-adds on registers, no memory
// traffic. machine_bench reports it on its own; learner_bench measures it beside every
// update benchmark, because this VM's clock moves by 10-30% over minutes and a share of
// peak is only meaningful against a probe taken under the same conditions.
#pragma once

// GCC 12's _mm512_reduce_add_ps trips -Wuninitialized on its own `__Y = __Y` idiom (GCC bug
// 105593, fixed in 12.3), as in common/nn/gemm.cpp.
#if defined(__GNUC__) && !defined(__clang__) && __GNUC__ == 12
#pragma GCC diagnostic ignored "-Wuninitialized"
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#endif

#include <immintrin.h>

#include <chrono>

namespace polyak::bench {

// 16 independent accumulators: enough chains to hide the FMA latency (4 cycles) on two FMA
// ports (Zen 5: 2 x 512-bit FMA per cycle), so the loop runs at the FMA throughput.
inline constexpr int kFmaChains = 16;
inline constexpr int kFmaSteps = 1024;  // per round

#if defined(__AVX512F__)
inline constexpr int kFmaLanes = 16;
using FmaVec = __m512;
inline FmaVec fma(FmaVec a, FmaVec b, FmaVec c) { return _mm512_fmadd_ps(a, b, c); }
inline FmaVec splat(float x) { return _mm512_set1_ps(x); }
inline float lane_sum(FmaVec v) { return _mm512_reduce_add_ps(v); }
#elif defined(__AVX2__) && defined(__FMA__)
inline constexpr int kFmaLanes = 8;
using FmaVec = __m256;
inline FmaVec fma(FmaVec a, FmaVec b, FmaVec c) { return _mm256_fmadd_ps(a, b, c); }
inline FmaVec splat(float x) { return _mm256_set1_ps(x); }
inline float lane_sum(FmaVec v) {
  alignas(32) float lanes[8];
  _mm256_store_ps(lanes, v);
  float s = 0;
  for (float x : lanes) s += x;
  return s;
}
#else
#error "the FMA probe needs AVX2+FMA or AVX-512 (build with -march=native)"
#endif

// FLOPs of one round: a multiply and an add per lane and step.
inline constexpr double kFmaRoundFlops = 2.0 * kFmaLanes * kFmaChains * kFmaSteps;

// Runs `rounds` rounds of the chains; the result depends on every FMA, so that none can be
// dropped. x * a + b with a < 1 and b small: the values stay bounded and normal.
inline float run_fma_rounds(long rounds) {
  FmaVec acc[kFmaChains];
  for (int i = 0; i < kFmaChains; ++i) acc[i] = splat(1.0f + 1e-3f * float(i));
  FmaVec a = splat(0.999f), b = splat(1e-3f);
  // In registers: as memory operands (the compiler's choice for constants) every FMA would
  // also load 64 bytes, and the probe would time the loads.
  asm volatile("" : "+v"(a), "+v"(b));
  for (long n = 0; n < rounds; ++n) {
    for (int k = 0; k < kFmaSteps; ++k) {
      // Unrolled, so that the accumulators live in registers (a loop over an array in
      // memory would time the store-to-load forwarding instead).
#pragma GCC unroll 16
      for (int i = 0; i < kFmaChains; ++i) acc[i] = fma(acc[i], a, b);
    }
    asm volatile("" : : : "memory");  // one round at a time, as a benchmark iteration
  }
  float total = 0;
  for (int i = 0; i < kFmaChains; ++i) total += lane_sum(acc[i]);
  return total;
}

// GFLOP/s of the chains over at least `seconds` of wall time.
inline double peak_fma_gflops(double seconds) {
  using Clock = std::chrono::steady_clock;
  volatile float sink = 0;
  long rounds = 0;
  const auto start = Clock::now();
  double elapsed = 0;
  while (elapsed < seconds) {
    sink = sink + run_fma_rounds(256);
    rounds += 256;
    elapsed = std::chrono::duration<double>(Clock::now() - start).count();
  }
  return kFmaRoundFlops * double(rounds) / elapsed * 1e-9;
}

}  // namespace polyak::bench
