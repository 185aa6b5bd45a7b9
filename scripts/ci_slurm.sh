#!/usr/bin/env bash
# A real one-node SLURM cluster on this host, for the tests marked `cluster` (tests/cluster/) and for trying the
# tea_slurm launcher by hand (docs/scaling.md):
#   eval "$(scripts/ci_slurm.sh start)"   # installs slurm-wlm + munge if missing (root, Debian), starts munged,
#                                          # slurmctld and slurmd, waits for the node to be idle, prints the
#                                          # `export SLURM_CONF=...` the SLURM clients need
#   scripts/ci_slurm.sh stop               # stops the three daemons of that cluster (idempotent)
# Everything is private to one state folder (TEA_SLURM_DIR, default /tmp/tea-slurm): its own slurm.conf, munge
# key and socket, free TCP ports, logs and spool, so it never touches /etc/slurm or a munged already running.
# The node: 2 CPUs (TEA_SLURM_CPUS; more than the host has is allowed: SlurmdParameters=config_overrides), consumable CPUs (two 1-CPU jobs at once), no cgroups (proctrack/linuxproc, task/none), no
# accounting daemon (submitit then warns that sacct fails and follows its jobs by their result files). Credentials
# expire after 10 s instead of 120 (cred_expire): a requeued job waits that long before it may start again.
set -euo pipefail

STATE="${TEA_SLURM_DIR:-/tmp/tea-slurm}"
CPUS="${TEA_SLURM_CPUS:-2}"
WAIT_S="${TEA_SLURM_WAIT_S:-120}"
log() { echo "ci_slurm: $*" >&2; }

stop() {
  # slurmd first (the controller would otherwise mark the node down), then the controller, then munged
  for name in slurmd slurmctld munged; do
    pidf="$STATE/$name.pid"
    [ -f "$pidf" ] || continue
    pid="$(cat "$pidf" 2>/dev/null || true)"
    if [ -n "$pid" ] && kill -0 "$pid" 2>/dev/null; then
      kill -TERM "$pid" 2>/dev/null || true
      for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
      kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null || true
    fi
    rm -f "$pidf"
  done
  log "stopped the cluster of $STATE"
}

install() {
  if command -v slurmctld >/dev/null 2>&1 && command -v slurmd >/dev/null 2>&1 && command -v munged >/dev/null 2>&1 \
      && command -v sbatch >/dev/null 2>&1; then
    return
  fi
  if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null 2>&1; then
    log "slurm-wlm and munge are not installed, and installing them needs root and apt-get"
    exit 1
  fi
  log "installing slurm-wlm munge (apt-get; log: $STATE/apt.log)"
  # DPkg::Lock::Timeout: wait for another apt-get (e.g. .ci/run's Chromium install) instead of failing at once
  if ! (apt-get update -q -o DPkg::Lock::Timeout=300 && DEBIAN_FRONTEND=noninteractive apt-get install -y -q --no-install-recommends \
      -o DPkg::Lock::Timeout=300 slurm-wlm munge) >"$STATE/apt.log" 2>&1; then
    tail -20 "$STATE/apt.log" >&2
    log "apt-get install slurm-wlm munge failed (full log: $STATE/apt.log)"
    exit 1
  fi
  for cmd in slurmctld slurmd munged sbatch sinfo; do
    command -v "$cmd" >/dev/null 2>&1 || { log "installed slurm-wlm munge, but $cmd is not on PATH"; exit 1; }
  done
}

free_port() {
  python3 -c 'import socket; s = socket.socket(); s.bind(("127.0.0.1", 0)); print(s.getsockname()[1])'
}

start() {
  mkdir -p "$STATE"
  stop 2>/dev/null || true
  install
  mkdir -p "$STATE/ctld" "$STATE/spool" "$STATE/munge"
  chmod 700 "$STATE/munge"
  [ -f "$STATE/munge/munge.key" ] || mungekey --create --keyfile="$STATE/munge/munge.key" --bits=1024 >/dev/null 2>&1 \
    || dd if=/dev/urandom of="$STATE/munge/munge.key" bs=128 count=1 status=none
  chmod 400 "$STATE/munge/munge.key"
  local sock="$STATE/munge/munge.socket"
  munged --force --socket="$sock" --key-file="$STATE/munge/munge.key" --pid-file="$STATE/munged.pid" \
    --log-file="$STATE/munged.log" --seed-file="$STATE/munge/munge.seed" --num-threads=1
  local host ctld_port d_port
  host="$(hostname -s)"
  ctld_port="$(free_port)"
  d_port="$(free_port)"
  while [ "$d_port" = "$ctld_port" ]; do d_port="$(free_port)"; done
  cat >"$STATE/slurm.conf" <<EOF
# written by scripts/ci_slurm.sh: a one-node cluster on this host
ClusterName=tea-ci
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
SlurmctldPort=$ctld_port
SlurmdPort=$d_port
AuthType=auth/munge
AuthInfo=socket=$sock,cred_expire=10
CredType=cred/munge
StateSaveLocation=$STATE/ctld
SlurmdSpoolDir=$STATE/spool
SlurmctldPidFile=$STATE/slurmctld.pid
SlurmdPidFile=$STATE/slurmd.pid
SlurmctldLogFile=$STATE/slurmctld.log
SlurmdLogFile=$STATE/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
SlurmdParameters=config_overrides
JobRequeue=1
KillWait=10
MinJobAge=600
SlurmctldTimeout=60
SlurmdTimeout=60
InactiveLimit=0
NodeName=$host NodeAddr=127.0.0.1 CPUs=$CPUS RealMemory=4096 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
  export SLURM_CONF="$STATE/slurm.conf"
  slurmctld -c -i  # -c: a fresh cluster, no node or job state of an earlier one of this folder (a drained node)
  slurmd
  local deadline=$((SECONDS + WAIT_S)) state=""
  while [ $SECONDS -lt $deadline ]; do
    state="$(sinfo -h -N -o '%t' 2>/dev/null | head -1 || true)"
    [ "$state" = idle ] && break
    sleep 1
  done
  if [ "$state" != idle ]; then
    log "the node is not idle after ${WAIT_S}s (state: ${state:-no answer}); logs in $STATE"
    tail -n 5 "$STATE/slurmctld.log" "$STATE/slurmd.log" >&2 || true
    stop
    exit 1
  fi
  log "node $host idle ($CPUS CPUs, slurmctld :$ctld_port, slurmd :$d_port, state $STATE)"
  echo "export SLURM_CONF=$SLURM_CONF"
}

case "${1:-}" in
  start) start ;;
  stop) stop ;;
  *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
