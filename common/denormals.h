// Flush-to-zero for subnormal floats on the calling thread (x86 MXCSR FTZ and DAZ bits).
//
// Why: Adam's second moments of parameters whose gradient stays 0 (dead ReLU units) decay
// by beta2 = 0.999 per step and spend ~16,000 steps in the subnormal range, where every
// arithmetic operation on them is ~100x slower. Measured on the default Pendulum run: Adam
// took 22% of the learner's time before, ~1% after. Values below FLT_MIN (1.2e-38) become
// 0, which changes no update measurably (Adam divides by sqrt(v) + 1e-8) and is
// deterministic; it is not -ffast-math (no reassociation, NaN and Inf behave as IEEE).
// PyTorch offers the same switch as torch.set_flush_denormal(True).
#pragma once

namespace polyak {

// Returns false where the CPU has no such mode (non-x86 builds): nothing changes then.
bool flush_denormals_to_zero();

}  // namespace polyak
