#!/usr/bin/env bash
# ctest `slurm`: the local cluster of tests/slurm/local_cluster.sh starts with three nodes,
# places job steps on the nodes asked for, runs a heterogeneous job with its components on
# distinct nodes and their node lists in the job's environment (what `polyak slurm` will
# read), and leaves no daemon behind when stopped. Exit 77 (ctest: skipped, with the reason
# printed) when it cannot run here: not root, or Slurm not installed.
set -euo pipefail
cd "$(dirname "$0")"
skip() { echo "SKIPPED: $*"; exit 77; }
[[ $(id -u) == 0 ]] || skip "the local Slurm cluster needs root (slurmd)"
for tool in munged slurmctld slurmd srun sbatch sinfo; do
  command -v "$tool" >/dev/null || skip "$tool is not installed (deploy/setup.sh --test-oracles installs slurm)"
done
dir=$(mktemp -d /tmp/polyak-slurm-XXXXXX)
cleanup() { ./local_cluster.sh stop "$dir" || true; rm -rf "$dir"; }
trap cleanup EXIT
fail() { echo "FAILED: $*" >&2; tail -n 20 "$dir"/slurmctld.log >&2 || true; exit 1; }

eval "$(./local_cluster.sh start "$dir" 3)"
[[ $(sinfo -h -N -o '%N %t' | sort | tr '\n' ' ') == "node1 idle node2 idle node3 idle " ]] || fail "nodes: $(sinfo -N)"

# One step on each of nodes 2 and 3.
steps=$(timeout 60 srun -w node2,node3 -N 2 -n 2 bash -c 'echo $SLURMD_NODENAME' | sort | tr '\n' ' ')
[[ $steps == "node2 node3 " ]] || fail "srun -w node2,node3 ran on: $steps"

# A heterogeneous job: component 0 on node1, component 1 on nodes 2 and 3.
cat >"$dir/het.sh" <<'JOB'
#!/bin/bash
#SBATCH -N 1 -n 1 -w node1
#SBATCH hetjob
#SBATCH -N 2 -n 2 -w node2,node3
echo "groups $SLURM_JOB_NODELIST_HET_GROUP_0 $SLURM_JOB_NODELIST_HET_GROUP_1"
srun --het-group=0 bash -c 'echo "g0 $SLURMD_NODENAME"'
srun --het-group=1 bash -c 'echo "g1 $SLURMD_NODENAME"' | sort
JOB
job=$(sbatch --parsable -o "$dir/het.out" "$dir/het.sh")
for _ in $(seq 600); do
  [[ -z $(squeue -h -j "$job" 2>/dev/null) ]] && break
  sleep 0.1
done
[[ -z $(squeue -h -j "$job" 2>/dev/null) ]] || fail "the heterogeneous job $job did not finish within 60 s: $(squeue)"
expected=$'groups node1 node[2-3]\ng0 node1\ng1 node2\ng1 node3'
[[ $(cat "$dir/het.out") == "$expected" ]] || fail "heterogeneous job output: $(cat "$dir/het.out")"

# Stopped, no daemon of the cluster is left.
pids=$(cat "$dir"/*.pid)
./local_cluster.sh stop "$dir"
for pid in $pids; do
  [[ -r /proc/$pid/stat && $(awk '{ print $3 }' "/proc/$pid/stat") != Z ]] && fail "process $pid still running after stop"
done
echo "local Slurm cluster: 3 nodes, steps and a heterogeneous job placed as asked, stopped cleanly"
