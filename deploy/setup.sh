#!/usr/bin/env bash
# Installs the Debian 12 packages Polyak needs, only those that are missing.
# Idempotent: a second run installs nothing. Works as root (apt-get) or via sudo.
#
# --test-oracles (deploy/test.sh passes it): also the tests' independent references from
# PyPI, Gymnasium 1.4.0 with Box2D 2.3.10 and pygame 2.6.1, in a venv at build/gymnasium-venv
# (the tests run Gymnasium itself and compare: tests/actor/envs/car_racing_pixels_test.cpp),
# and Debian's Slurm and munge for a local cluster (tests/slurm/local_cluster.sh; on a real
# cluster Slurm is the site's). Nothing of it is used by Polyak itself.
set -euo pipefail

test_oracles=false
for arg in "$@"; do
  case "$arg" in
    --test-oracles) test_oracles=true ;;
    *) echo "setup: unknown option '$arg' (allowed: --test-oracles)" >&2; exit 2 ;;
  esac
done

packages=(
  build-essential cmake ninja-build pkg-config
  libeigen3-dev libzmq3-dev cppzmq-dev capnproto libcapnp-dev
  libbox2d-dev libspdlog-dev libfmt-dev libgtest-dev libgmock-dev libbenchmark-dev
  libcli11-dev libtomlplusplus-dev libpng-dev
  libzstd-dev                # image frames compressed on the wire (common/frame_compression.h)
  libgif-dev                 # polyak eval --video: animated GIFs
  gnuplot-nox                # polyak plot: learning curves (pngcairo terminal)
  clang libclang-rt-14-dev   # the fuzz targets (tests/fuzz): clang with libFuzzer
  python3-onnx python3-numpy   # tests/learner/check_onnx.py: the ONNX export checked independently
  python3-venv               # --test-oracles: the venv for Gymnasium
)

if $test_oracles; then
  packages+=(slurmctld slurmd slurm-client munge)
fi

missing=()
for p in "${packages[@]}"; do
  if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
    missing+=("$p")
  fi
done

install_test_oracles() {
  local venv
  venv="$(cd "$(dirname "$0")/.." && pwd)/build/gymnasium-venv"
  if [ -x "$venv/bin/python" ] && "$venv/bin/python" -c "import gymnasium, Box2D, pygame" 2>/dev/null; then
    return 0
  fi
  echo "setup: installing the test oracles (gymnasium, box2d, pygame) into $venv"
  mkdir -p "$(dirname "$venv")"
  /usr/bin/python3 -m venv "$venv"
  "$venv/bin/pip" install -q --disable-pip-version-check gymnasium==1.4.0 box2d==2.3.10 pygame==2.6.1
}

if [ ${#missing[@]} -eq 0 ]; then
  if $test_oracles; then install_test_oracles; fi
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
if $test_oracles; then install_test_oracles; fi
