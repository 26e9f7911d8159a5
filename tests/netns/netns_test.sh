#!/usr/bin/env bash
# ctest `netns_apart` (label netns): a run whose hosts are apart for real. Four network
# namespaces made here — "srv" (the replay shards and the learner, `polyak node --serve`),
# "a1" and "a2" (one actor each, `polyak node --actors`) and "x" (a stranger without the
# run's keys) — each with one interface and an address of its own (10.231.0.0/24, which
# exists only inside them: no route leads out, so no traffic goes anywhere else), joined by
# netns_wire (tests/netns/wire.cpp: 10 ms ± 2 ms each way, 0.5% of frames lost; user space,
# since this kernel has no sch_netem). CURVE with the run's own keys.
#   - the link: a TCP round trip between hosts takes 16-30 ms (median of 20);
#   - a Pendulum run (deploy/configs/pendulum-td3.toml, as on Slurm) solves: final evaluation >= -200;
#   - the learner waits for replay less than 5% of its time (metrics.csv sample_wait_frac,
#     mean over the rows after its first update);
#   - every acknowledged transition is stored (ledger_audit);
#   - the stranger, trying for 10 s with keys of its own and without any, gets nothing from
#     the shards or the learner's weights, and the shards count and log its refusals;
#   - a report: shard 0's inserts per second while the actors act at random and samples per
#     second once the learner samples, apart and on this host's loopback (the same config
#     cut to 12,000 env steps; loopback's random phase can end within the first second, so
#     its rate is a lower bound).
# Every namespace, interface and process it makes is removed at the end; the wire and every
# run are bounded in time. Exit 77 (skipped, saying why) without root, ip or /dev/net/tun.
#
#   tests/netns/netns_test.sh POLYAK NETNS_WIRE NETNS_STRANGER LEDGER_AUDIT
set -euo pipefail
polyak=$(realpath "$1")
wire=$(realpath "$2")
stranger=$(realpath "$3")
audit=$(realpath "$4")
cd "$(dirname "$0")"
config=$(realpath ../../deploy/configs/pendulum-td3.toml)
skip() { echo "SKIPPED: $*"; exit 77; }
[[ $(id -u) == 0 ]] || skip "network namespaces need root"
command -v ip >/dev/null || skip "ip (iproute2) is not installed"
[[ -c /dev/net/tun ]] || skip "no /dev/net/tun for the emulated link"
dir=$(mktemp -d /tmp/polyak-netns-XXXXXX)
tag=pk$$
hosts=(srv a1 a2 x)
declare -A address=([srv]=10.231.0.1 [a1]=10.231.0.2 [a2]=10.231.0.3 [x]=10.231.0.9)
pids=()
cleanup() {
  for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done
  pkill -KILL -f -- "$dir/" 2>/dev/null || true
  for h in "${hosts[@]}"; do ip netns del "$tag-$h" 2>/dev/null || true; done
  for pid in "${pids[@]}"; do wait "$pid" 2>/dev/null || true; done
  rm -rf "$dir"
}
trap cleanup EXIT
fail() {
  echo "FAILED: $*" >&2
  for f in "$dir"/*.out; do [[ -f $f ]] && { echo "== $f" >&2; grep -v '^eval\|^train' "$f" | tail -n 15 >&2; }; done
  exit 1
}
in_ns() { local h=$1; shift; ip netns exec "$tag-$h" "$@"; }

# The hosts and the link.
taps=()
for h in "${hosts[@]}"; do ip netns add "$tag-$h"; taps+=("$tag$h"); done
"$wire" --delay-ms 10 --jitter-ms 2 --loss 0.005 --seed 7 --max-s 540 --stats "$dir/wire.csv" "${taps[@]}" >"$dir/wire.out" 2>&1 &
pids+=($!)
for _ in $(seq 100); do grep -q ready "$dir/wire.out" && break; sleep 0.05; done
grep -q ready "$dir/wire.out" || fail "netns_wire did not start: $(cat "$dir/wire.out")"
for h in "${hosts[@]}"; do
  ip link set "$tag$h" netns "$tag-$h"
  in_ns "$h" ip link set lo up
  in_ns "$h" ip addr add "${address[$h]}/24" dev "$tag$h"
  in_ns "$h" ip link set "$tag$h" up
done
# Round trips a1 -> srv: 20 one-byte TCP echoes (no ping on a minimal Debian), median in ms.
in_ns srv timeout 30 /usr/bin/python3 -c '
import socket
s = socket.socket(); s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1); s.bind(("10.231.0.1", 7007)); s.listen(1)
c, _ = s.accept(); c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
while (b := c.recv(1)): c.sendall(b)' &
pids+=($!)
sleep 0.5
rtt=$(in_ns a1 timeout 30 /usr/bin/python3 -c '
import socket, statistics, time
c = socket.create_connection(("10.231.0.1", 7007), timeout=10); c.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
times = []
for _ in range(20):
    t = time.monotonic(); c.sendall(b"x"); c.recv(1); times.append(1000 * (time.monotonic() - t))
print(f"{statistics.median(times):.1f}")') || fail "no TCP round trip a1 -> srv"
awk -v r="$rtt" 'BEGIN { exit !(r >= 16 && r <= 30) }' || fail "a1 -> srv: median round trip '$rtt' ms, not 16-30"
echo "link: median TCP round trip a1 -> srv ${rtt} ms (10 +- 2 ms each way, 0.5% loss)"

# Lays out run $1 (keys included) and runs it: serving host $2, actor hosts $3 and $4 (""
# for this host's own network, where the server binds 127.0.0.1), env steps $5, random
# steps (and replay.min_size) $6.
run_apart() {
  local name=$1 srv=$2 a1=$3 a2=$4 steps=$5 random=$6 host=127.0.0.1
  [[ -n $srv ]] && host=${address[$srv]}
  "$polyak" slurm "$config" --no-submit --set run.runs_dir="$dir/runs" --set run.name="$name" --set actor.ack_ledger=true \
    --set run.total_env_steps="$steps" --set actor.random_steps="$random" --set replay.min_size="$random" \
    >"$dir/$name-layout.out" 2>&1 || fail "laying out $name: $(cat "$dir/$name-layout.out")"
  local run=$dir/runs/$name wrap_srv=() wrap_a1=() wrap_a2=()
  [[ -n $srv ]] && wrap_srv=(ip netns exec "$tag-$srv")
  [[ -n $a1 ]] && wrap_a1=(ip netns exec "$tag-$a1")
  [[ -n $a2 ]] && wrap_a2=(ip netns exec "$tag-$a2")
  timeout 300 "${wrap_srv[@]}" "$polyak" node "$run" --serve --job "$name" --host "$host" --progress never >"$dir/$name-srv.out" 2>&1 &
  local serving=$!
  pids+=($serving)
  timeout 300 "${wrap_a1[@]}" "$polyak" node "$run" --actors 0 --job "$name" --wait 60 >"$dir/$name-a1.out" 2>&1 &
  pids+=($!)
  timeout 300 "${wrap_a2[@]}" "$polyak" node "$run" --actors 1 --job "$name" --wait 60 >"$dir/$name-a2.out" 2>&1 &
  pids+=($!)
  if [[ $name == apart ]]; then
    for _ in $(seq 300); do [[ -f $run/rendezvous ]] && break; sleep 0.1; done
    in_ns x "$stranger" "$run" 10 >"$dir/stranger.out" 2>&1 &
    pids+=($!)
    stranger_pid=$!
  fi
  wait "$serving" || fail "$name: the serving host exited $?"
}

# Mean sample_wait_frac (metrics.csv column 10) over the rows after the first update.
replay_wait() { awk -F, 'NR > 1 && $3 > 0 { s += $10; n++ } END { printf "%.4f", n ? s / n : 1 }' "$1/metrics.csv"; }
# Shard 0: inserts/s while the actors act at random (the first $2 transitions, which no rate
# limit holds back: what the link carries), as inserts over uptime at the first row of
# replay-0.csv (a row a second) that has them all, start-up included; and the median
# samples/s once the learner samples.
throughput() {
  awk -F, -v n="$2" 'NR > 1 && $3 >= n { printf "shard 0: %.0f inserts/s (random phase), ", $3 / $1; exit }' "$1/replay-0.csv"
  awk -F, 'NR > 1 && $6 > 0 { print $6 }' "$1/replay-0.csv" | sort -g | awk '{ v[NR] = $1 } END { printf "%.0f samples/s (median)", v[int((NR + 1) / 2)] }'
}

run_apart apart srv a1 a2 20000 10000
run=$dir/runs/apart
final=$(awk -F, 'END { print $5 }' "$run/eval.csv")
awk -v f="$final" 'BEGIN { exit !(f >= -200) }' || fail "apart: final evaluation $final < -200"
wait_frac=$(replay_wait "$run")
awk -v w="$wait_frac" 'BEGIN { exit !(w < 0.05) }' || fail "apart: the learner waited for replay $wait_frac of its time (>= 5%)"
"$audit" "$run" 2>/dev/null | tail -n 1 | tee "$dir/audit.out" | grep -q "all stored" || fail "ledger audit: $(cat "$dir/audit.out")"
wait "$stranger_pid" || fail "the stranger got something: $(cat "$dir/stranger.out")"
grep -q " 0 received" "$dir/stranger.out" || fail "stranger: $(cat "$dir/stranger.out")"
refused=$(awk -F, 'NR == 1 { for (i = 1; i <= NF; i++) if ($i == "refused_clients") c = i } NR > 1 { r = $c } END { print r + 0 }' "$run/replay-0.csv")
((refused > 0)) || fail "shard 0 counted no refused client (replay-0.csv refused_clients)"
grep -q "refused a client" "$run/logs/replay-0.log" || fail "shard 0 logged no refusal"
grep -q "refused a client" "$run/logs/learner.log" || fail "the learner (weights, episodes) logged no refusal"
grep -q "refused [0-9]* clients in all" "$run/logs/learner.log" || fail "the learner counted no refusal"
echo "apart: final evaluation $final, replay wait $wait_frac; $(cat "$dir/stranger.out"); shard 0 refused $refused clients"
echo "apart: $(throughput "$run" 10000)"

run_apart loopback "" "" "" 12000 10000
echo "loopback: replay wait $(replay_wait "$dir/runs/loopback")"
echo "loopback: $(throughput "$dir/runs/loopback" 10000)"

kill "${pids[0]}" && wait "${pids[0]}" || true
echo "wire: $(awk -F, 'NR > 1 { i += $2; o += $3; d += $4 } END { printf "%d frames in, %d out, %d dropped (%.2f%%)", i, o, d, 100 * d / (o + d) }' "$dir/wire.csv")"
