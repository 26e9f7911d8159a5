#!/usr/bin/env bash
# End-to-end time to solve: wall-clock seconds from `polyak train` start to the first
# evaluation whose mean return (over eval.episodes episodes) reaches THRESHOLD, for each
# seed, and their median. The clock is the launcher's (eval.csv wall_s: from the start of
# the `polyak train` process, start-up included); the whole process time is also printed.
#
#   tests/bench/time_to_solve.sh CONFIG THRESHOLD [SEED ...]     # default seeds 0 1 2
#   tests/bench/time_to_solve.sh deploy/configs/pendulum-td3-fast.toml -200
#
# Run on an otherwise idle machine after a release build.
set -euo pipefail
cd "$(dirname "$0")/../.."
config=${1:?usage: time_to_solve.sh CONFIG THRESHOLD [SEED ...]}
threshold=${2:?usage: time_to_solve.sh CONFIG THRESHOLD [SEED ...]}
shift 2
seeds=("$@")
[[ ${#seeds[@]} -gt 0 ]] || seeds=(0 1 2)
bin=build/release/bin/polyak
[[ -x $bin ]] || { echo "time_to_solve: build first ($bin missing)" >&2; exit 2; }
runs=$(mktemp -d /tmp/polyak-tts-XXXXXX)
trap 'rm -rf "$runs"' EXIT

solved=()
for seed in "${seeds[@]}"; do
  start=$(date +%s.%N)
  $bin train "$config" --seed "$seed" --set run.runs_dir="$runs" --set run.name="s$seed" --quiet >"$runs/out-$seed.txt"
  end=$(date +%s.%N)
  # eval.csv: env_steps,updates,wall_s,policy_version,return_mean,...
  first=$(awk -F, -v t="$threshold" 'NR > 1 && $5 >= t { print $3, $1; exit }' "$runs/s$seed/eval.csv")
  final=$(tail -n 1 "$runs/out-$seed.txt")
  if [[ -z $first ]]; then
    echo "seed $seed: never reached $threshold; whole run $(awk -v a="$start" -v b="$end" "BEGIN { printf \"%.1f\", b - a }") s; $final"
    solved+=(inf)
  else
    read -r seconds steps <<<"$first"
    printf 'seed %s: first evaluation >= %s at %s env steps, %.2f s; whole run %.1f s; %s\n' \
      "$seed" "$threshold" "$steps" "$seconds" "$(awk -v a="$start" -v b="$end" "BEGIN { print b - a }")" "$final"
    solved+=("$seconds")
  fi
done
median=$(printf '%s\n' "${solved[@]}" | sort -g | awk '{ v[NR] = $1 } END { print (NR % 2) ? v[(NR + 1) / 2] : (v[NR / 2] + v[NR / 2 + 1]) / 2 }')
echo "median time to solve over ${#seeds[@]} seeds: $median s"
