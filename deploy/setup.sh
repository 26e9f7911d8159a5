#!/usr/bin/env bash
# Installs the Debian 12 packages Polyak needs, only those that are missing.
# Idempotent: a second run installs nothing. Works as root (apt-get) or via sudo.
set -euo pipefail

packages=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libzmq3-dev cppzmq-dev capnproto libcapnp-dev
  libbox2d-dev libspdlog-dev libfmt-dev libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev libtomlplusplus-dev libpng-dev
  libgif-dev                 # polyak eval --video: animated GIFs
  gnuplot-nox                # polyak plot: learning curves (pngcairo terminal)
  clang libclang-rt-14-dev   # the fuzz targets (tests/fuzz): clang with libFuzzer
  python3-onnx python3-numpy   # tests/learner/check_onnx.py: the ONNX export checked independently
)

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

if [ ${#missing[@]} -eq 0 ]; then
  exit 0
fi

echo "setup: installing missing packages: ${missing[*]}"
if [ "$(id -u)" -eq 0 ]; then
  run=()
elif command -v sudo >/dev/null 2>&1; then
  run=(sudo)
else
  echo "setup: need root or sudo to install: ${missing[*]}" >&2
  exit 1
fi
export DEBIAN_FRONTEND=noninteractive
"${run[@]}" apt-get update -q
"${run[@]}" apt-get install -y -q --no-install-recommends "${missing[@]}"
