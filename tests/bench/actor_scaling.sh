#!/usr/bin/env bash
# Actor scaling on this machine: aggregate env steps/s with 1, 2 and 4 actors while the
# learner runs, on BipedalWalker-v3 (the heaviest environment step), for SECONDS each, with
# actors that never wait for the learner, in two set-ups:
#   off      replay.rate_limit = "off": the learner trains flat out, as fast as its core
#            allows, and keeps that core (it is pinned) busy all the time;
#   learner  replay.rate_limit = "learner", samples_per_insert $SPI (0.05): actors still
#            never wait, but the learner samples no more than 0.05 transitions per insert
#            (one update per 5120 env steps) and sleeps between updates, so it is not the
#            bottleneck; topology.share_learner_cpu lets an actor use the learner's idle
#            core. Inserts of 64 transitions and no shard journal (replay.durability
#            "none"): with only two cores, the 0.4 CPU-s per 20 s of journal writes at
#            50k inserts/s is what the second actor loses (1.79x instead of 1.85x, measured).
# Reports env steps/s (from the learner's metrics.csv, after a warm-up) and where the CPU
# time went (user+system seconds of every process, from /proc, over the whole run).
#
#   tests/bench/actor_scaling.sh [SECONDS] [ACTORS ...]     # defaults: 20, 1 2 4
#   MODES="learner" tests/bench/actor_scaling.sh            # one set-up only
#
# Run on an otherwise idle machine after a release build.
set -euo pipefail
cd "$(dirname "$0")/../.."
seconds=${1:-20}
shift || true
counts=("$@")
[[ ${#counts[@]} -gt 0 ]] || counts=(1 2 4)
bin=build/release/bin/polyak
[[ -x $bin ]] || { echo "actor_scaling: build first ($bin missing)" >&2; exit 2; }
runs=$(mktemp -d /tmp/polyak-scaling-XXXXXX)
trap 'rm -rf "$runs"' EXIT
tick=$(getconf CLK_TCK)

read -r -a modes <<<"${MODES:-off learner}"
for mode in "${modes[@]}"; do
case $mode in
  off) limiter=(--set 'replay.rate_limit="off"') ;;
  learner) limiter=(--set 'replay.rate_limit="learner"' --set replay.samples_per_insert=${SPI:-0.05} --set topology.share_learner_cpu=true --set actor.send_batch=64 --set 'replay.durability="none"') ;;
  *) echo "actor_scaling: MODES holds \"$mode\"; allowed: off, learner" >&2; exit 2 ;;
esac
for n in "${counts[@]}"; do
  name="$mode-a$n"
  $bin train deploy/configs/bipedalwalker-td3.toml --actors "$n" --quiet \
    --set run.runs_dir="$runs" --set run.name="$name" --set run.total_env_steps=100000000 \
    --set actor.random_steps=100000000 --set replay.min_size=2000 "${limiter[@]}" \
    --set eval.every_env_steps=100000000 >"$runs/$name.out" 2>&1 &
  launcher=$!
  sleep "$seconds"
  # CPU seconds of each process of the run so far (utime + stime).
  cpu=$(for pid in $(pgrep -f "$runs/$name/config.toml"); do
          role=$(tr '\0' ' ' <"/proc/$pid/cmdline" | awk '{ print $1 }' | xargs basename)
          id=$(tr '\0' ' ' <"/proc/$pid/cmdline" | grep -o -- '--id [0-9]*\|--shard [0-9]*' | awk '{ print $2 }')
          awk -v r="$role${id:+-$id}" -v t="$tick" '{ printf "%s %.1f s, ", r, ($14 + $15) / t }' "/proc/$pid/stat"
        done)
  kill -INT "$launcher"
  wait "$launcher" || true
  # env_steps_per_s: column 5 of metrics.csv; mean over the rows after the first third.
  rate=$(awk -F, 'NR > 1 { v[++n] = $5 } END { s = 0; c = 0; for (i = int(n / 3) + 1; i <= n; ++i) { s += v[i]; ++c } printf "%.0f", c ? s / c : 0 }' \
         "$runs/$name/metrics.csv")
  updates=$(awk -F, 'NR > 1 { u = $3 } END { print u + 0 }' "$runs/$name/metrics.csv")
  echo "$mode: $n actor(s): $rate env steps/s, $updates updates; CPU: ${cpu%, }"
done
done
