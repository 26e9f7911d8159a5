#!/usr/bin/env bash
# Soak test (not run by ctest): 8 actors against 2 replay shards and a learner at full
# speed for MINUTES (default 10), then a report: peak memory of every process, transitions
# inserted and sampled per shard, transitions dropped, rejected messages, and throughput
# over time (every 10 s).
#
#   tests/soak/soak.sh [--hostile [--participant-rate N] [--hostile-cpus shared|any]] [MINUTES]
#   tests/soak/soak.sh --burn PERCENT [MINUTES]
#   (after a release build)
#
# --hostile: one hostile client per shard (tests/soak/hostile_client.cpp) floods it from the
# moment it serves to the end: strangers with a wrong secret on 16 sockets remade every
# 100 ms, and a buggy participant holding the run's secret sending 2000 refused messages a
# second (N; 0: strangers only). The report then adds the log sizes, the shards' rejected and refused counts, and
# what the hostile clients sent. Run it beside a plain soak to compare the training numbers.
# --hostile-cpus: where the hostile clients run. shared (the default): pinned to the CPUs the
# run's shards and actors share, so what the flood costs the learner is what Polyak spends on
# it, not a neighbour's own CPU time taken from the learner's core; any: left to the
# scheduler, which on a saturated machine puts them on the learner's core (README, "What a
# flood costs", has both).
# --burn PERCENT: the control for a flood: instead of hostile clients, a neighbour that does
# nothing but burn PERCENT of one of the shared CPUs (10 ms of CPU time in every 1000/PERCENT ms),
# so that what a flood costs beyond its own CPU time can be told from what any busy
# neighbour costs a saturated machine.
#
# Transitions the actors produced that no shard acknowledged may only be those in flight or
# still being batched when the run is stopped; acknowledged ones must all be inserted.
set -euo pipefail
cd "$(dirname "$0")/../.."
hostile=0
participant_rate=2000
hostile_cpus=shared
burn=0
if [[ ${1:-} == --hostile ]]; then hostile=1; shift; fi
if (( hostile )) && [[ ${1:-} == --participant-rate ]]; then
  [[ ${2:-} =~ ^[0-9]+$ ]] || { echo "soak: --participant-rate needs a whole number of messages a second, got '${2:-}'" >&2; exit 2; }
  participant_rate=$2; shift 2
fi
if (( hostile )) && [[ ${1:-} == --hostile-cpus ]]; then
  [[ ${2:-} == shared || ${2:-} == any ]] || { echo "soak: --hostile-cpus is shared or any, got '${2:-}'" >&2; exit 2; }
  hostile_cpus=$2; shift 2
fi
if (( ! hostile )) && [[ ${1:-} == --burn ]]; then
  [[ ${2:-} =~ ^[0-9]+$ && ${2:-} -ge 1 && ${2:-} -le 100 ]] || { echo "soak: --burn is a whole percentage of one CPU, 1-100, got '${2:-}'" >&2; exit 2; }
  burn=$2; shift 2
fi
minutes=${1:-10}
[[ $minutes =~ ^[0-9]+$ && $minutes -ge 1 ]] || { echo "soak: MINUTES must be a whole number >= 1, got '$minutes'" >&2; exit 2; }
bin=build/release/bin
[[ -x $bin/polyak ]] || { echo "soak: build first ($bin/polyak missing)" >&2; exit 2; }
hostile_bin=build/release/tests/soak_hostile_client
(( ! hostile )) || [[ -x $hostile_bin ]] || { echo "soak: build first ($hostile_bin missing)" >&2; exit 2; }

dir=$(mktemp -d /tmp/polyak-soak-XXXXXX)
cat > "$dir/soak.toml" <<TOML
[run]
name = "soak"
env = "Pendulum-v1"
algo = "td3"
total_env_steps = 1000000000000   # stopped by time, not by budget
runs_dir = "$dir/runs"

[topology]
actors = 8
shards = 2

[actor]
random_steps = 20000
send_batch = 64

[replay]
capacity = 1000000
min_size = 20000
samples_per_insert = 4    # the learner rarely holds the actors back: they run flat out
durability = "os"
snapshot_every_s = 30

[learner]
hidden = [64, 64]
batch_size = 256
checkpoint_every = 20000

[eval]
every_env_steps = 1000000
episodes = 2
TOML

$bin/polyak train "$dir/soak.toml" --quiet > "$dir/train.out" 2>&1 &
launcher=$!
run="$dir/runs/soak"
memory="$dir/memory.csv"
echo "t_s,role,pid,rss_kib,peak_kib,cpu_s" > "$memory"
start=$(date +%s)
end=$((start + minutes * 60))
echo "soak: $minutes min, 8 actors, 2 shards$( (( hostile )) && echo ", a hostile client per shard"); run directory $run"
hostile_pids=()
# The shards' endpoints, from their command lines, once both serve.
start_hostile_clients() {
  local endpoints=() cpus=()
  for pid in $(pgrep -P $launcher || true); do
    local cmd
    cmd=$(tr '\0' ' ' < /proc/$pid/cmdline 2>/dev/null || true)
    [[ $cmd == *polyak-replay* ]] || continue
    endpoints+=("$(echo "$cmd" | sed -nE 's/.*--bind ([^ ]+).*/\1/p')")
    cpus+=("$(awk '/^Cpus_allowed_list/ {print $2}' /proc/$pid/status)")
  done
  (( ${#endpoints[@]} == 2 )) || return 1
  for i in 0 1; do
    local e=${endpoints[$i]} pin=()
    [[ $hostile_cpus == any ]] || pin=(taskset -c "${cpus[$i]}")
    "${pin[@]}" $hostile_bin "$e" "$run/secret" "$participant_rate" > "$dir/hostile-$(basename "$e").out" 2>&1 &
    hostile_pids+=($!)
  done
  echo "soak: hostile clients started against ${endpoints[*]} ($( [[ $hostile_cpus == any ]] && echo "on any CPU" || echo "on the shards' CPUs ${cpus[*]}"))"
}
# The burner: one process on the shards' CPUs, busy 10 ms then idle for the rest of its period.
start_burner() {
  local shard
  shard=$(for pid in $(pgrep -P $launcher || true); do
            grep -q polyak-replay /proc/$pid/cmdline 2>/dev/null && echo $pid && break; done)
  [[ -n $shard ]] || return 1
  taskset -c "$(awk '/^Cpus_allowed_list/ {print $2}' /proc/$shard/status)" /usr/bin/python3 -c "
import time
busy, period = 0.010, 0.010 * 100 / $burn
while True:
    t0, c0 = time.monotonic(), time.process_time()
    while time.process_time() - c0 < busy: pass
    time.sleep(max(0.0, period - (time.monotonic() - t0)))" &
  hostile_pids+=($!)
  echo "soak: a burner of $burn% of a CPU started on the shards' CPUs"
}
while (( $(date +%s) < end )) && kill -0 $launcher 2>/dev/null; do
  if (( (hostile || burn) && ${#hostile_pids[@]} == 0 )); then
    for _ in $(seq 100); do
      if (( hostile )); then start_hostile_clients && break; else start_burner && break; fi
      sleep 0.1
    done
  fi
  sleep 10
  t=$(( $(date +%s) - start ))
  for pid in $(pgrep -P $launcher || true); do
    [[ -r /proc/$pid/status ]] || continue
    role=$(tr '\0' ' ' < /proc/$pid/cmdline | sed -E 's#^[^ ]*/(polyak-[a-z]+).*--(shard|id) ([0-9]+).*#\1-\3#; s#^[^ ]*/(polyak-learner).*#\1#')
    rss=$(awk '/^VmRSS/ {print $2}' /proc/$pid/status)
    peak=$(awk '/^VmHWM/ {print $2}' /proc/$pid/status)
    # utime + stime (fields 14 and 15 of /proc/PID/stat, in clock ticks)
    cpu=$(awk -v hz="$(getconf CLK_TCK)" '{ printf "%.1f", ($14 + $15) / hz }' /proc/$pid/stat)
    echo "$t,$role,$pid,$rss,$peak,$cpu" >> "$memory"
  done
  line=""
  for s in 0 1; do
    last=$(tail -n 1 "$run/replay-$s.csv" 2>/dev/null || true)
    line+=" shard $s: $(echo "$last" | awk -F, '{printf "%d stored, %.0f inserts/s, %.0f samples/s", $2, $5, $6}')"
  done
  echo "t=${t}s$line"
done
hostile_cpu_s=0
for pid in "${hostile_pids[@]}"; do
  # utime + stime (fields 14 and 15 of /proc/PID/stat, in clock ticks) before it is stopped
  ticks=$(awk '{ print $14 + $15 }' /proc/$pid/stat 2>/dev/null || echo 0)
  hostile_cpu_s=$(awk -v a="$hostile_cpu_s" -v t="$ticks" -v hz="$(getconf CLK_TCK)" 'BEGIN { printf "%.1f", a + t / hz }')
  kill $pid 2>/dev/null || true
done
kill -INT $launcher 2>/dev/null || true
wait $launcher || true

echo
echo "== peak memory (VmHWM, MiB) per process =="
awk -F, 'NR > 1 { if ($5 > peak[$2]) peak[$2] = $5; if (!first[$2]) first[$2] = $4; last[$2] = $4 }
         END { for (r in peak) printf "%-18s peak %7.1f  rss first %7.1f  last %7.1f\n", r, peak[r]/1024, first[r]/1024, last[r]/1024 }' "$memory" | sort

echo
echo "== CPU time (s, at the last sample) per role =="
awk -F, 'NR > 1 { r = $2; sub(/-[0-9]+$/, "", r); last[$2] = $6; role[$2] = r }
         END { for (p in last) sum[role[p]] += last[p]; for (r in sum) printf "%-18s %7.1f\n", r, sum[r] }' "$memory" | sort

echo
echo "== replay =="
for s in 0 1; do
  tail -n 1 "$run/replay-$s.csv" | awk -F, -v s=$s '{printf "shard %d (last metrics row): %d stored, %d sampled, %d duplicates, %d rejected, %.1f s of insert waits\n", s, $2, $4, $7, $8, $9}'
done
produced=0; acknowledged=0
for log in "$run"/logs/actor-*.log; do
  line=$(grep "done:" "$log" | tail -n 1 || true)
  p=$(echo "$line" | sed -nE 's/.*done: ([0-9]+) env steps.*/\1/p'); p=${p:-0}
  a=$(echo "$line" | sed -nE 's/.* ([0-9]+) transitions acknowledged.*/\1/p'); a=${a:-0}
  produced=$((produced + p)); acknowledged=$((acknowledged + a))
done
inserted=0
for s in 0 1; do
  n=$(grep "stopping:" "$run/logs/replay-$s.log" | tail -n 1 | sed -nE 's/.* ([0-9]+) inserted.*/\1/p')
  inserted=$((inserted + ${n:-0}))
done
echo "actors: $produced transitions produced, $acknowledged acknowledged; the shards inserted $inserted"
echo "not acknowledged at the stop: $((produced - acknowledged)) (allowed: what was in flight or still being"
echo "  batched, at most 8 actors x (2 shards x 4 batches + 1) x 64 = 4608)"
echo "acknowledged but not inserted: $((acknowledged - inserted)) (must be 0 or less)"
echo "throughput over time: $run/replay-0.csv, replay-1.csv, metrics.csv; memory: $memory"
echo
echo "== training =="
awk -F, 'NR == 1 { for (c = 1; c <= NF; ++c) col[$c] = c; next }
         { last_wall = $col["wall_s"]; last_steps = $col["env_steps"]; last_updates = $col["updates"]; n++;
           ups += $col["updates_per_s"]; eps += $col["env_steps_per_s"] }
         END { printf "learner: %d env steps, %d updates in %.0f s; mean over %d rows: %.1f updates/s, %.1f env steps/s\n",
                      last_steps, last_updates, last_wall, n, ups / n, eps / n }' "$run/metrics.csv"
echo
echo "== logs (bytes) =="
du -b "$run"/logs/*.log | awk '{ sum += $1; printf "%10d  %s\n", $1, $2 } END { printf "%10d  total\n", sum }'
if (( burn )); then
  echo
  echo "the burner's CPU time: $hostile_cpu_s s over the run"
fi
if (( hostile )); then
  echo
  echo "== hostile clients =="
  for f in "$dir"/hostile-*.out; do echo "$(basename "$f"): $(tail -n 1 "$f")"; done
  echo "the hostile clients' own CPU time: $hostile_cpu_s s over the run"
  for s in 0 1; do
    grep "stopping:" "$run/logs/replay-$s.log" | tail -n 1 | sed "s/^/shard $s: /"
  done
fi
