"""Gymnasium's CarRacing-v3 observations for a seed and a random policy, for comparison.

    python3 gymnasium_car_racing_frames.py SEED STEPS OUT_DIR [--discrete] [--randomize]

Writes OUT_DIR/actions.csv (the policy's actions: steer ~ U(-1, 1), gas and brake ~ U(0, 1)
from np.random.default_rng(1000 + SEED), or a Discrete(5) index from it), OUT_DIR/frames.u8
(the reset observation and every step's, 96 x 96 x 3 bytes each, row-major), and
OUT_DIR/steps.csv (step, reward, terminated, truncated, hull x, y, angle, tiles visited).
"""

import os
import sys

import gymnasium as gym
import numpy as np


def main():
    seed, steps, out = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    discrete = "--discrete" in sys.argv
    randomize = "--randomize" in sys.argv  # domain_randomize=True
    os.makedirs(out, exist_ok=True)
    env = gym.make("CarRacing-v3", continuous=not discrete, domain_randomize=randomize)
    rng = np.random.default_rng(1000 + seed)
    obs, _ = env.reset(seed=seed)
    u = env.unwrapped
    frames = [obs]
    with open(os.path.join(out, "actions.csv"), "w") as fa, open(os.path.join(out, "steps.csv"), "w") as fs:
        fa.write("a0\n" if discrete else "a0,a1,a2\n")
        fs.write("step,reward,terminated,truncated,x,y,angle,tiles\n")
        for t in range(steps):
            if discrete:
                a = int(rng.integers(0, 5))
                fa.write(f"{a}\n")
            else:
                a = np.array([rng.uniform(-1, 1), rng.uniform(0, 1), rng.uniform(0, 1)], dtype=np.float32)
                fa.write(",".join(repr(float(v)) for v in a) + "\n")
            obs, r, term, trunc, _ = env.step(a)
            frames.append(obs)
            x, y = u.car.hull.position
            fs.write(f"{t},{r!r},{int(term)},{int(trunc)},{x!r},{y!r},{u.car.hull.angle!r},{u.tile_visited_count}\n")
            if term or trunc:
                break
    np.stack(frames).astype(np.uint8).tofile(os.path.join(out, "frames.u8"))


if __name__ == "__main__":
    sys.exit(main())
