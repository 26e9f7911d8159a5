#!/usr/bin/env python3
"""The house's floors, checked: every `#include "..."` of the production code may only look
down (or sideways within its own floor), and the replay server links no environment code.

Floors, lowest first (deploy/docs/architecture.md):
  0 proto/          Cap'n Proto schemas
  1 common/         nn, bus, security, config, atomic_file, subprocess, ...
  2 actor/envs/     the environment library (specs, environments, render, rollout)
    actor/render/
  3 replay/         table, selectors, rate limiter, checkpointing, shard server, clients
  4 actor/ (the actor loop) and learner/: siblings, neither includes the other
  5 deploy/         the polyak CLI and launchers

Usage: check_layers.py SOURCE_DIR [polyak-replay BINARY]
Exits 1 listing every offending include (file:line -> target) or linked library.
"""
import os
import re
import subprocess
import sys

FLOORS = [  # (path prefix, floor, room); the longest prefix wins
    ("proto/", 0, "proto"),
    ("common/", 1, "common"),
    ("actor/envs/", 2, "envs"),
    ("actor/render/", 2, "envs"),
    ("replay/", 3, "replay"),
    ("actor/", 4, "actor"),
    ("learner/", 4, "learner"),
    ("deploy/", 5, "deploy"),
]
GENERATED = {"polyak/proto/": ("proto/", 0, "proto")}  # capnp's generated headers
INCLUDE = re.compile(r'^\s*#\s*include\s+"([^"]+)"')


def floor_of(path):
    best = None
    for prefix, floor, room in FLOORS:
        if path.startswith(prefix) and (best is None or len(prefix) > len(best[0])):
            best = (prefix, floor, room)
    return best


def target_of(include):
    for prefix, entry in GENERATED.items():
        if include.startswith(prefix):
            return entry
    return floor_of(include)


def include_violations(root):
    bad = []
    for top in ("proto", "common", "actor", "replay", "learner", "deploy"):
        for folder, _, files in os.walk(os.path.join(root, top)):
            for name in sorted(files):
                if not name.endswith((".h", ".cpp")):
                    continue
                rel = os.path.relpath(os.path.join(folder, name), root)
                here = floor_of(rel)
                with open(os.path.join(root, rel), errors="replace") as f:
                    for n, line in enumerate(f, 1):
                        m = INCLUDE.match(line)
                        if not m:
                            continue
                        there = target_of(m.group(1))
                        if there is None:
                            continue  # a build-generated header such as polyak_version.h
                        climbs = there[1] > here[1]
                        sibling = there[1] == here[1] == 4 and there[2] != here[2]
                        if climbs or sibling:
                            why = "climbs a floor" if climbs else "includes its sibling"
                            bad.append(f"{rel}:{n} includes {m.group(1)} ({here[2]} {why}: {there[2]})")
    return bad


def link_violations(binary):
    out = subprocess.run(["readelf", "-d", binary], capture_output=True, text=True, check=True).stdout
    needed = re.findall(r"\(NEEDED\)\s+Shared library: \[([^\]]+)\]", out)
    if not needed:
        return [f"{binary}: readelf found no NEEDED entries (not a dynamic executable?)"]
    return [f"{binary} links {lib}" for lib in needed if re.match(r"lib(box2d|png|gif)", lib)]


def main(argv):
    if len(argv) < 2:
        print(__doc__)
        return 2
    bad = include_violations(argv[1])
    if len(argv) > 2:
        bad += link_violations(argv[2])
    for b in bad:
        print(b)
    print(f"{len(bad)} layering violations")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
