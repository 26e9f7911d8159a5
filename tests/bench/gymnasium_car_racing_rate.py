"""Gymnasium's own CarRacing-v3 step rate, measured as env_bench measures Polyak's: uniform
random actions (action_space.sample()), the 96 x 96 observation drawn every step, resets
included, three 8-second runs. Run with the Gymnasium that deploy/setup.sh --test-oracles
installs, pinned to an idle core:

    taskset -c 1 build/gymnasium-venv/bin/python tests/bench/gymnasium_car_racing_rate.py
"""
import time

import gymnasium as gym

env = gym.make("CarRacing-v3")
env.reset(seed=0)
env.action_space.seed(0)
for _ in range(3):
    steps, start = 0, time.perf_counter()
    while time.perf_counter() - start < 8:
        _, _, terminated, truncated, _ = env.step(env.action_space.sample())
        steps += 1
        if terminated or truncated:
            env.reset()
    print(f"{steps / (time.perf_counter() - start):.1f} steps/s")
