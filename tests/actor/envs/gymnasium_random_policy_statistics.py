"""Gymnasium's figures for tests/actor/envs/random_policy_statistics_test.cpp.

    python gymnasium_random_policy_statistics.py CarRacing-v3 50

Needs gymnasium 1.4.0 with Box2D (deploy/setup.sh --test-oracles puts one in
build/gymnasium-venv: a test oracle only). Episode i: env.reset(seed=i),
env.action_space.seed(1000 + i), actions from env.action_space.sample() until the episode
ends. Prints the mean and the standard deviation (ddof = 1) of the returns and the lengths.
"""
import sys

import gymnasium as gym
import numpy as np


def main():
    env_id, episodes = sys.argv[1], int(sys.argv[2])
    env = gym.make(env_id)
    returns, lengths = [], []
    for i in range(episodes):
        env.reset(seed=i)
        env.action_space.seed(1000 + i)
        ret, n, done = 0.0, 0, False
        while not done:
            _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
            ret += float(reward)
            n += 1
            done = terminated or truncated
        returns.append(ret)
        lengths.append(n)
    r, l = np.array(returns), np.array(lengths, dtype=float)
    print(f"{env_id} {episodes} episodes: return {r.mean():.3f} {r.std(ddof=1):.3f}, "
          f"length {l.mean():.2f} {l.std(ddof=1):.2f}")
    print("returns", " ".join(f"{x:.3f}" for x in returns))
    print("lengths", " ".join(str(x) for x in lengths))


if __name__ == "__main__":
    main()
