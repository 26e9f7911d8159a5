#!/usr/bin/env bash
# ctest `slurm_training` (label slurm): `polyak slurm` on the local cluster of
# tests/slurm/local_cluster.sh (three nodes on this host).
# deploy/configs/pendulum-td3-fast.toml (30,000 env steps) with its actors on two other nodes
# (--actor-nodes 2): the serving step runs on node1 and the two actor tasks on node2 and
# node3, with the run's own keys (mode 0600). An actor process, a shard process and an actor
# task (the step's `polyak node` on one node: the step ends and is started again) are
# SIGKILLed mid-run, then the job is cancelled: it ends resumable (status 130) and nothing of
# it is left running; `polyak slurm --resume RUN --wait` continues it from the learner's
# checkpoint to the end with status 0; the final evaluation is >= -200, `polyak eval RUN`
# plays the run directory, and no acknowledged transition was lost (ledger_audit).
# The local nodes have the host's CPUs (2 on the CI machine): the serving task asks for 2.
# Exit 77 (ctest: skipped, the reason printed) when it cannot run here.
#
#   tests/slurm/polyak_slurm_test.sh POLYAK LEDGER_AUDIT
set -euo pipefail
polyak=$(realpath "${1:?usage: polyak_slurm_test.sh POLYAK LEDGER_AUDIT}")
audit=$(realpath "${2:?usage: polyak_slurm_test.sh POLYAK LEDGER_AUDIT}")
cd "$(dirname "$0")"
config=$(realpath ../../deploy/configs/pendulum-td3-fast.toml)
skip() { echo "SKIPPED: $*"; exit 77; }
[[ $(id -u) == 0 ]] || skip "the local Slurm cluster needs root (slurmd)"
for tool in munged slurmctld slurmd srun sbatch sinfo squeue scancel; do
  command -v "$tool" >/dev/null || skip "$tool is not installed (deploy/setup.sh --test-oracles installs slurm)"
done
dir=$(mktemp -d /tmp/polyak-slurm-run-XXXXXX)
cluster=$dir/cluster
runs=$dir/runs
cleanup() {
  scancel --quiet --user root 2>/dev/null || true
  for _ in $(seq 100); do [[ -z $(squeue -h 2>/dev/null) ]] && break; sleep 0.1; done
  ./local_cluster.sh stop "$cluster" || true
  pkill -KILL -f -- "$runs/" 2>/dev/null || true  # proctrack/linuxproc: a step's processes outlive slurmd
  rm -rf "$dir"
}
trap cleanup EXIT
fail() {
  echo "FAILED: $*" >&2
  for f in "$runs"/*/logs/slurm-*.out; do [[ -f $f ]] && { echo "== $f" >&2; tail -n 30 "$f" >&2; }; done
  tail -n 10 "$cluster"/slurmctld.log >&2 || true
  exit 1
}
eval "$(./local_cluster.sh start "$cluster" 3)"
common=(--actor-nodes 2 --server-cpus 2 --set run.runs_dir="$runs" --set actor.ack_ledger=true --sbatch-arg=--time=10)

final_eval() { awk -F, 'END { print $5 }' "$1/eval.csv"; }
expect_solved() {
  local final
  final=$(final_eval "$1")
  awk -v f="$final" 'BEGIN { exit !(f >= -200) }' || fail "$1: final evaluation $final < -200"
  echo "$(basename "$1"): final evaluation $final"
}
# The env steps of the run's latest metrics row (0 before the first).
env_steps() { [[ -f $1/metrics.csv ]] && awk -F, 'NR > 1 { s = $2 } END { print s + 0 }' "$1/metrics.csv" || echo 0; }
wait_for_steps() {
  for _ in $(seq 1200); do
    (($(env_steps "$1") >= $2)) && return
    sleep 0.1
  done
  fail "$1 did not reach $2 env steps within 120 s"
}
wait_for_line() {
  for _ in $(seq 300); do
    grep -q -- "$2" "$1"/logs/slurm-*.out 2>/dev/null && return
    sleep 0.1
  done
  fail "no line '$2' in $1/logs/slurm-*.out within 30 s"
}

# The run: placed across three nodes; an actor, a shard and an actor task SIGKILLed; scancel; --resume.
run=$runs/faults
job=$("$polyak" slurm "$config" --set run.name=faults --set run.total_env_steps=30000 "${common[@]}" | grep -o 'job [0-9]*' | awk '{ print $2 }')
[[ -n $job ]] || fail "no job id from polyak slurm"
wait_for_steps "$run" 4000
pkill -KILL -f -- "polyak-actor --config $run/config.toml --id 0 " || fail "no actor 0 to kill"
wait_for_line "$run" "actor-0 died (killed by signal"
wait_for_steps "$run" 8000
pkill -KILL -f -- "polyak-replay --config $run/config.toml --shard 0 " || fail "no shard 0 to kill"
wait_for_line "$run" "replay-0 died (killed by signal"
wait_for_steps "$run" 10000
pkill -KILL -o -f -- "polyak node $run --job $job" || fail "no actor task to kill"
wait_for_line "$run" "actor step died"
wait_for_steps "$run" 14000
for _ in $(seq 300); do [[ -e $run/checkpoint ]] && break; sleep 0.1; done
stopped_at=$(env_steps "$run")
scancel "$job"
for _ in $(seq 300); do [[ -z $(squeue -h -j "$job" 2>/dev/null) ]] && break; sleep 0.1; done
[[ -z $(squeue -h -j "$job" 2>/dev/null) ]] || fail "job $job still queued 30 s after scancel"
for _ in $(seq 100); do pgrep -f -- "$run/" >/dev/null || break; sleep 0.1; done
pgrep -f -- "$run/" >/dev/null && fail "processes of the run outlived scancel: $(pgrep -a -f -- "$run/")"
grep -q "stopped; resumable (exit status 130)" "$run"/logs/slurm-"$job".out || fail "the job's end: $(tail -n 5 "$run"/logs/slurm-"$job".out)"
out=$(cat "$run/logs/slurm-$job.out")
grep -q "serving $run on node1 " <<<"$out" || fail "the serving step did not run on node1"
nodes=$(grep -o "actors [01] of $run on node[0-9]" <<<"$out" | sort -u | awk '{ print $NF }' | sort -u | tr '\n' ' ')
[[ $nodes == "node2 node3 " ]] || fail "actor tasks ran on: $nodes (expected node2 and node3)"
[[ -f $run/keys/server.key && $(stat -c %a "$run/keys/client.key") == 600 ]] || fail "the run's keys are missing or not mode 0600"
(($(env_steps "$run") < 30000)) || fail "the run had already finished when it was cancelled (at $stopped_at env steps)"
timeout 300 "$polyak" slurm --resume "$run" --wait >"$dir/resume.out" 2>&1 || fail "polyak slurm --resume exited $?: $(cat "$dir/resume.out")"
grep -q "resuming from $run/checkpoints/" "$run/logs/learner.log" || fail "the learner did not resume from its checkpoint"
last=$(awk -F, 'END { print $1 }' "$run/eval.csv")
((last >= 30000)) || fail "the resumed run's final evaluation is at $last env steps, not 30000"
grep -q "the job ended with exit status 0" "$dir/resume.out" || fail "resumed job status: $(cat "$dir/resume.out")"
expect_solved "$run"
"$polyak" eval "$run" --episodes 2 >"$dir/eval.out" 2>&1 || fail "polyak eval on the run: $(cat "$dir/eval.out")"
"$audit" "$run" 2>/dev/null | tail -n 1 | tee "$dir/audit.out" | grep -q "all stored" || fail "ledger audit: $(cat "$dir/audit.out")"
echo "faults: actor 0, shard 0 and an actor task SIGKILLed, scancel at $stopped_at env steps, resumed; $(cat "$dir/audit.out")"
