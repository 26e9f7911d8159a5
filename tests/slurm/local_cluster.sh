#!/usr/bin/env bash
# A Slurm cluster of N nodes on this one host, for tests (issue 20): munged, slurmctld and one
# slurmd per node (`slurmd -N nodeK`), each node with a NodeName and a port of its own, all
# of it under DIR (configuration, keys, state, spool, logs, sockets) and nothing outside it.
# Needs root (slurmd runs jobs as their user) and Debian's slurm-wlm and munge
# (deploy/setup.sh --test-oracles installs them).
#
#   tests/slurm/local_cluster.sh start DIR [NODES]   # default 3 nodes; prints export SLURM_CONF=...
#   tests/slurm/local_cluster.sh stop DIR
#
# Settings known to work for daemons sharing one host: proctrack/linuxproc (no cgroups),
# task/none, no accounting. Each node reports the host's CPUs: the nodes share them.
set -euo pipefail

usage() { echo "usage: $0 start DIR [NODES] | stop DIR" >&2; exit 2; }
[[ $# -ge 2 ]] || usage
action=$1
dir=$(realpath -m "$2")
nodes=${3:-3}

# A process that has not exited (a zombie has).
alive() { [[ -r /proc/$1/stat ]] && [[ $(awk '{ print $3 }' "/proc/$1/stat" 2>/dev/null) != Z ]]; }

# Each daemon of DIR gets SIGTERM (slurmctld saves its state first), then after 10 s
# SIGKILL; returns once none is left.
stop() {
  local pids=() pid_file pid
  for pid_file in "$dir"/slurmd-*.pid "$dir"/slurmctld.pid "$dir"/munged.pid; do
    [[ -f $pid_file ]] || continue
    pid=$(cat "$pid_file" 2>/dev/null || true)
    [[ $pid =~ ^[0-9]+$ ]] && pids+=("$pid")
    rm -f "$pid_file"
  done
  [[ ${#pids[@]} -gt 0 ]] || return 0
  kill "${pids[@]}" 2>/dev/null || true
  for signal in KILL ""; do
    for _ in $(seq 100); do
      local left=0
      for pid in "${pids[@]}"; do alive "$pid" && left=1; done
      [[ $left == 0 ]] && return 0
      sleep 0.1
    done
    [[ -n $signal ]] && kill -"$signal" "${pids[@]}" 2>/dev/null || true
  done
  echo "local_cluster: processes ${pids[*]} did not exit" >&2
  return 1
}

# A TCP port nothing on this host listens on, from a range of its own.
free_port() {
  local port
  for port in $(seq "$1" "$(($1 + 500))"); do
    if ! (exec 3<>/dev/tcp/127.0.0.1/"$port") 2>/dev/null; then echo "$port"; return; fi
  done
  echo "local_cluster: no free port from $1" >&2
  exit 1
}

start() {
  [[ $(id -u) == 0 ]] || { echo "local_cluster: needs root (slurmd)" >&2; exit 3; }
  for tool in munged slurmctld slurmd sinfo; do
    command -v "$tool" >/dev/null || { echo "local_cluster: $tool missing (apt-get install slurm-wlm munge)" >&2; exit 3; }
  done
  [[ $nodes =~ ^[1-9][0-9]?$ ]] || { echo "local_cluster: NODES must be 1-99, got $nodes" >&2; exit 2; }
  mkdir -p "$dir"/state "$dir"/spool "$dir"/munge
  chmod 700 "$dir"/munge
  local cpus memory ctld_port port
  cpus=$(nproc)
  memory=$(($(awk '/MemTotal/ { print $2 }' /proc/meminfo) / 1024 / 2))
  ctld_port=$(free_port 26817)

  # munge: a key of its own, a socket of its own.
  if [[ ! -f $dir/munge/munge.key ]]; then
    dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
    chmod 400 "$dir/munge/munge.key"
  fi
  munged --force --key-file="$dir/munge/munge.key" --socket="$dir/munge/munge.socket" \
    --pid-file="$dir/munged.pid" --log-file="$dir/munged.log" --seed-file="$dir/munge/munge.seed"

  {
    echo "ClusterName=polyak-test"
    echo "SlurmctldHost=localhost"
    echo "SlurmctldPort=$ctld_port"
    echo "SlurmUser=root"
    echo "SlurmdUser=root"
    echo "AuthType=auth/munge"
    echo "CredType=cred/munge"
    echo "AuthInfo=socket=$dir/munge/munge.socket"
    echo "StateSaveLocation=$dir/state"
    echo "SlurmdSpoolDir=$dir/spool/%n"
    echo "SlurmctldPidFile=$dir/slurmctld.pid"
    echo "SlurmdPidFile=$dir/slurmd-%n.pid"
    echo "SlurmctldLogFile=$dir/slurmctld.log"
    echo "SlurmdLogFile=$dir/slurmd-%n.log"
    echo "ProctrackType=proctrack/linuxproc"
    echo "TaskPlugin=task/none"
    echo "SelectType=select/cons_tres"
    echo "SelectTypeParameters=CR_CPU"
    echo "SchedulerType=sched/backfill"
    echo "SchedulerParameters=bf_interval=1"  # heterogeneous jobs are placed by backfill: every second, not every 30
    echo "AccountingStorageType=accounting_storage/none"
    echo "JobAcctGatherType=jobacct_gather/none"
    echo "JobCompType=jobcomp/none"
    echo "MpiDefault=none"
    echo "ReturnToService=2"
    echo "SlurmctldTimeout=30"
    echo "SlurmdTimeout=30"
    echo "InactiveLimit=0"
    echo "KillWait=5"
    echo "MinJobAge=30"
    port=$((ctld_port + 1))
    for k in $(seq "$nodes"); do
      port=$(free_port "$port")
      echo "NodeName=node$k NodeHostname=localhost NodeAddr=127.0.0.1 Port=$port CPUs=$cpus RealMemory=$memory State=UNKNOWN"
      port=$((port + 1))
    done
    echo "PartitionName=main Nodes=node[1-$nodes] Default=YES MaxTime=INFINITE State=UP OverSubscribe=FORCE:4"
  } >"$dir/slurm.conf"
  export SLURM_CONF=$dir/slurm.conf

  slurmctld -c -f "$SLURM_CONF"
  for k in $(seq "$nodes"); do
    mkdir -p "$dir/spool/node$k"
    slurmd -N "node$k" -f "$SLURM_CONF"
  done
  # Up when every node is idle.
  for _ in $(seq 300); do
    if [[ $(sinfo -h -N -o '%t' 2>/dev/null | grep -c '^idle') == "$nodes" ]]; then
      echo "export SLURM_CONF=$SLURM_CONF"
      return
    fi
    sleep 0.1
  done
  echo "local_cluster: the nodes did not come up within 30 s:" >&2
  sinfo -N >&2 || true
  tail -n 20 "$dir/slurmctld.log" >&2 || true
  stop
  exit 1
}

case $action in
  start) start ;;
  stop) stop ;;
  *) usage ;;
esac
