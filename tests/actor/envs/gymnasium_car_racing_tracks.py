"""Writes Gymnasium's CarRacing-v3 tracks for seeds, for tests/actor/envs/car_racing_track_test.cpp.

Run with a Python that has gymnasium[box2d] (Gymnasium 1.4.0 made the committed file):
    python3 tests/actor/envs/gymnasium_car_racing_tracks.py > tests/data/CarRacing-v3_tracks.csv

One line per seed: seed, domain_randomize (0/1), the number of tiles, of road polygons and
of kerbs, the start angle, track[0] (alpha, beta, x, y), the road, background and grass
colours, and a 64-bit FNV-1a hash over the little-endian IEEE-754 bytes of every vertex
coordinate of every road polygon (8 values each, in drawing order), of every kerb's colour
(3 values; a tile's colour is left out: the car's first contacts repaint tiles during reset),
and of every track point (alpha, beta, x, y). Equal hashes mean equal tracks bit for bit;
values print with 17 significant digits.
"""

import struct
import sys

import gymnasium as gym


def fnv1a(h, data):
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def track_hash(env):
    h = 0xCBF29CE484222325
    for poly, color in env.road_poly:
        for (x, y) in poly:
            h = fnv1a(h, struct.pack("<dd", float(x), float(y)))
        if isinstance(color, tuple):  # a kerb; tiles keep an np.ndarray colour
            for c in color:
                h = fnv1a(h, struct.pack("<d", float(c)))
    for point in env.track:
        h = fnv1a(h, struct.pack("<dddd", *map(float, point)))
    return h


def main():
    print("seed,domain_randomize,tiles,road_polygons,kerbs,start_alpha,alpha0,beta0,x0,y0,"
          "road_r,road_g,road_b,bg_r,bg_g,bg_b,grass_r,grass_g,grass_b,hash")
    for randomize in (False, True):
        env = gym.make("CarRacing-v3", domain_randomize=randomize).unwrapped
        for seed in range(20):
            env.reset(seed=seed)
            kerbs = sum(1 for poly, color in env.road_poly if isinstance(color, tuple))
            a, b, x, y = env.track[0]
            rc = [float(c) for c in (*env.road_color, *env.bg_color, *env.grass_color)]
            fields = [seed, int(randomize), len(env.track), len(env.road_poly), kerbs, env.start_alpha,
                      a, b, x, y, *rc]
            print(",".join(repr(float(v)) if isinstance(v, float) else str(v) for v in fields) +
                  f",{track_hash(env):016x}")
        env.close()


if __name__ == "__main__":
    sys.exit(main())
