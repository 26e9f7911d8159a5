#!/usr/bin/env bash
# The main job: installs what is missing, builds the release preset, and trains the
# default task (Pendulum-v1, TD3, 2 actors, 1 replay shard, 1 learner) to completion.
# Extra arguments go to `polyak train` (e.g. --seed 1, --set learner.tau=0.01), and
# POLYAK_CONFIG picks another config.
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/setup.sh
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)"
exec ./build/release/bin/polyak train "${POLYAK_CONFIG:-deploy/configs/pendulum-td3.toml}" "$@"
