"""Gymnasium's BipedalWalker resets, for tests/actor/envs/bipedal_walker_test.cpp.

    python gymnasium_walker_resets.py > tests/data/BipedalWalker_resets.csv

Needs gymnasium 1.4.0 with Box2D (pip install gymnasium box2d in a venv: test oracles only).
One row per (environment, seed): the terrain heights env.terrain_y (TERRAIN_LENGTH of them,
17 significant digits, which round-trip) and the first observation after reset(seed=seed).
"""
import gymnasium as gym

SEEDS = range(10)


def main():
    print("env,seed,obs,terrain_y")
    for env_id in ("BipedalWalker-v3", "BipedalWalkerHardcore-v3"):
        for seed in SEEDS:
            env = gym.make(env_id)
            obs, _ = env.reset(seed=seed)
            ys = " ".join(repr(float(y)) for y in env.unwrapped.terrain_y)
            os = " ".join("%.17g" % float(o) for o in obs)
            print(f"{env_id},{seed},{os},{ys}")


if __name__ == "__main__":
    main()
