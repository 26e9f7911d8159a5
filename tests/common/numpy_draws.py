"""NumPy's draws for tests/common/numpy_random_test.cpp: the oracle polyak::np is held to.

    numpy_draws.py N SEED [SEED ...]

For each seed, one line per case: "<case> <seed> <value> <value> ...", floats as
float.hex() (exact), integers in decimal. Run by Debian's python3 (python3-numpy).
"""
import sys

import numpy as np


def line(case, seed, values):
    out = [v.hex() if isinstance(v, float) else str(int(v)) for v in values]
    print(case, seed, " ".join(out))


def main():
    n = int(sys.argv[1])
    for seed in (int(s) for s in sys.argv[2:]):
        ss = np.random.SeedSequence(seed)
        line("pool", seed, ss.pool.tolist())
        line("state32", seed, ss.generate_state(8).tolist())
        line("state64", seed, ss.generate_state(4, np.uint64).tolist())
        line("spawned", seed, np.random.SeedSequence(seed, spawn_key=(3, 1)).generate_state(6).tolist())
        line("raw", seed, np.random.default_rng(seed).bit_generator.random_raw(n).tolist())
        line("random", seed, [float(x) for x in np.random.default_rng(seed).random(n)])
        g = np.random.default_rng(seed)
        line("uniform", seed, [float(g.uniform(-np.pi, np.pi)) for _ in range(n)])
        g = np.random.default_rng(seed)
        line("uniform_array", seed, [float(x) for x in g.uniform(-0.6, -0.4, size=n)])
        for low, high in ((0, 10), (-9999, 9999), (3, 4), (0, 2**32), (0, 2**40 + 3), (-2**62, 2**62)):
            g = np.random.default_rng(seed)
            line(f"integers[{low},{high})", seed, g.integers(low, high, size=n).tolist())
        # One stream shared by the methods: 32-bit halves carry over other draws.
        g = np.random.default_rng(seed)
        mixed = []
        for i in range(n // 4):
            mixed += [g.integers(0, 7), g.random(), g.integers(0, 5), g.uniform(1.0, 2.0)]
        line("mixed", seed, [float(x) if isinstance(x, float) else int(x) for x in mixed])


if __name__ == "__main__":
    main()
