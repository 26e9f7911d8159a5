#!/usr/bin/env bash
# Installs what is missing, builds the release preset and runs the whole test suite, then
# builds the libFuzzer targets (fuzz preset, clang) and runs each for a bounded time.
set -euo pipefail
cd "$(dirname "$0")/.."
./deploy/setup.sh --test-oracles
cmake --preset release >/dev/null
cmake --build --preset release -j "$(nproc)"
ctest --preset release -j "$(nproc)" "$@"
cmake --preset fuzz >/dev/null
cmake --build --preset fuzz -j "$(nproc)"
ctest --preset fuzz -j "$(nproc)"
