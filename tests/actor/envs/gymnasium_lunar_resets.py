"""Gymnasium's LunarLanderContinuous-v3 resets, for tests/actor/envs/lunar_lander_test.cpp.

    python gymnasium_lunar_resets.py > tests/data/LunarLanderContinuous-v3_resets.csv

Needs gymnasium 1.4.0 with Box2D (pip install gymnasium box2d in a venv: test oracles only).
One row per seed: the smoothed terrain heights (smooth_y, read back from env.sky_polys), the
first observation after reset(seed=seed), and, with enable_wind=True, the wind and torque
offsets drawn after the push. Floats with 17 significant digits (they round-trip).
"""
import gymnasium as gym

SEEDS = range(20)
CHUNKS = 11


def main():
    cols = ["seed"] + [f"smooth_y_{i}" for i in range(CHUNKS)] + [f"obs_{i}" for i in range(8)]
    cols += ["wind_idx", "torque_idx"]
    print(",".join(cols))
    for seed in SEEDS:
        env = gym.make("LunarLanderContinuous-v3")
        obs, _ = env.reset(seed=seed)
        polys = env.unwrapped.sky_polys
        smooth_y = [p[0][1] for p in polys] + [polys[-1][1][1]]
        windy = gym.make("LunarLanderContinuous-v3", enable_wind=True)
        windy.reset(seed=seed)
        row = [str(seed)] + [repr(float(y)) for y in smooth_y] + ["%.17g" % float(o) for o in obs]
        row += [str(int(windy.unwrapped.wind_idx)), str(int(windy.unwrapped.torque_idx))]
        print(",".join(row))


if __name__ == "__main__":
    main()
