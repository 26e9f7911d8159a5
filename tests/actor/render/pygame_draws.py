"""Writes pygame's own results for random drawing commands, for pygame_surface_test.cpp.

Run with a Python that has pygame 2.6.1 (what made the committed file):
    python3 tests/actor/render/pygame_draws.py > tests/data/pygame_draws.csv

Rows: `case,op,r,g,b,x0,y0,x1,y1,...`. op is "gfx" (gfxdraw.aapolygon then
gfxdraw.filled_polygon, as CarRacing draws road and grass), "draw" (draw.polygon, as it
draws the car and the indicators) or "flip" (transform.flip(s, False, True)); each case
starts from a new black 1000 x 800 surface and ends with an "expect" row holding 64-bit
FNV-1a hashes of the surface's 32-bit pixels (little-endian, row-major) and of the RGB bytes
of smoothscale to 96 x 96 and to 600 x 400.
"""

import os
import struct
import sys

os.environ.setdefault("PYGAME_HIDE_SUPPORT_PROMPT", "1")
import numpy as np
import pygame
from pygame import gfxdraw

W, H = 1000, 800


def fnv1a(data):
    h = 0xCBF29CE484222325
    for b in data:
        h ^= b
        h = (h * 0x100000001B3) & 0xFFFFFFFFFFFFFFFF
    return h


def surface_hash(s):
    px = pygame.surfarray.pixels2d(s)  # (w, h) uint32
    return fnv1a(np.ascontiguousarray(px.T).astype("<u4").tobytes())


def scaled_hash(s, size):
    scaled = pygame.transform.smoothscale(s, size)
    rgb = np.transpose(np.array(pygame.surfarray.pixels3d(scaled)), axes=(1, 0, 2))
    return fnv1a(np.ascontiguousarray(rgb).tobytes())


def polygon(rng, kind):
    if kind == "quad":  # a road tile or grass patch: a rotated, sheared quadrilateral
        cx, cy = rng.uniform(-200, W + 200), rng.uniform(-200, H + 200)
        a, size = rng.uniform(0, 2 * np.pi), rng.uniform(2, 300)
        pts = []
        for k in range(4):
            ang = a + k * np.pi / 2 + rng.uniform(-0.3, 0.3)
            r = size * rng.uniform(0.5, 1.0)
            pts.append((cx + r * np.cos(ang), cy + r * np.sin(ang)))
        return pts
    if kind == "huge":  # the playfield: far beyond the surface
        cx, cy = rng.uniform(-3000, 3000), rng.uniform(-3000, 3000)
        a, r = rng.uniform(0, 2 * np.pi), rng.uniform(3000, 7000)
        return [(cx + r * np.cos(a + k * np.pi / 2), cy + r * np.sin(a + k * np.pi / 2)) for k in range(4)]
    if kind == "axis":  # axis-aligned with integer and half-integer corners, like the indicators
        x0, y0 = rng.integers(-50, W + 50) + rng.choice([0.0, 0.5]), rng.integers(-50, H + 50) + rng.choice([0.0, 0.5])
        w, h = rng.integers(0, 120) + rng.choice([0.0, 0.25]), rng.integers(0, 40) + rng.choice([0.0, 0.75])
        return [(x0 + w, y0), (x0, y0), (x0, y0 + h), (x0 + w, y0 + h)]
    n = int(rng.integers(3, 9))  # "convex": a car part
    cx, cy = rng.uniform(0, W), rng.uniform(0, H)
    r = rng.uniform(1, 60)
    angles = np.sort(rng.uniform(0, 2 * np.pi, size=n))
    return [(cx + r * np.cos(t), cy + r * np.sin(t)) for t in angles]


def main():
    rng = np.random.default_rng(2024)
    kinds = ["quad", "huge", "axis", "convex"]
    out = sys.stdout
    for case in range(12):
        s = pygame.Surface((W, H))
        for i in range(int(rng.integers(20, 80))):
            kind = kinds[int(rng.integers(0, 4))] if i else "huge"
            pts = polygon(rng, kind)
            color = tuple(int(c) for c in rng.integers(0, 256, size=3))
            op = "gfx" if (kind in ("quad", "huge") or rng.uniform() < 0.3) else "draw"
            if op == "gfx":
                gfxdraw.aapolygon(s, pts, color)
                gfxdraw.filled_polygon(s, pts, color)
            else:
                pygame.draw.polygon(s, color=color, points=pts)
            out.write(",".join([str(case), op, *map(str, color)] + [repr(float(v)) for p in pts for v in p]) + "\n")
            if case % 3 == 2 and i == 10:
                s = pygame.transform.flip(s, False, True)
                out.write(f"{case},flip,0,0,0\n")
        out.write(f"{case},expect,0,0,0,{surface_hash(s):016x},{scaled_hash(s, (96, 96)):016x},"
                  f"{scaled_hash(s, (600, 400)):016x}\n")


if __name__ == "__main__":
    sys.exit(main())
