#!/usr/bin/env bash
# Soak test (not run by ctest): 8 actors against 2 replay shards and a learner at full
# speed for MINUTES (default 10), then a report: peak memory of every process, transitions
# inserted and sampled per shard, transitions dropped, rejected messages, and throughput
# over time (every 10 s).
#
#   tests/soak/soak.sh [MINUTES]        # after a release build (./deploy/test.sh or cmake)
#
# Transitions the actors produced that no shard acknowledged may only be those in flight or
# still being batched when the run is stopped; acknowledged ones must all be inserted.
set -euo pipefail
cd "$(dirname "$0")/../.."
minutes=${1:-10}
bin=build/release/bin
[[ -x $bin/polyak ]] || { echo "soak: build first ($bin/polyak missing)" >&2; exit 2; }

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
echo "t_s,role,pid,rss_kib,peak_kib" > "$memory"
start=$(date +%s)
end=$((start + minutes * 60))
echo "soak: $minutes min, 8 actors, 2 shards; run directory $run"
while (( $(date +%s) < end )) && kill -0 $launcher 2>/dev/null; do
  sleep 10
  t=$(( $(date +%s) - start ))
  for pid in $(pgrep -P $launcher || true); do
    [[ -r /proc/$pid/status ]] || continue
    role=$(tr '\0' ' ' < /proc/$pid/cmdline | sed -E 's#^[^ ]*/(polyak-[a-z]+).*--(shard|id) ([0-9]+).*#\1-\3#; s#^[^ ]*/(polyak-learner).*#\1#')
    rss=$(awk '/^VmRSS/ {print $2}' /proc/$pid/status)
    peak=$(awk '/^VmHWM/ {print $2}' /proc/$pid/status)
    echo "$t,$role,$pid,$rss,$peak" >> "$memory"
  done
  line=""
  for s in 0 1; do
    last=$(tail -n 1 "$run/replay-$s.csv" 2>/dev/null || true)
    line+=" shard $s: $(echo "$last" | awk -F, '{printf "%d stored, %.0f inserts/s, %.0f samples/s", $2, $5, $6}')"
  done
  echo "t=${t}s$line"
done
kill -INT $launcher 2>/dev/null || true
wait $launcher || true

echo
echo "== peak memory (VmHWM, MiB) per process =="
awk -F, 'NR > 1 { if ($5 > peak[$2]) peak[$2] = $5; if (!first[$2]) first[$2] = $4; last[$2] = $4 }
         END { for (r in peak) printf "%-18s peak %7.1f  rss first %7.1f  last %7.1f\n", r, peak[r]/1024, first[r]/1024, last[r]/1024 }' "$memory" | sort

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
