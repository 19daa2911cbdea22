#!/usr/bin/env bash
# A real single-node Slurm cluster on loopback, for testing granflow campaigns.
#
#   cluster/local_slurm.sh [start] [DIR]   bring it up under DIR (default: a new mktemp dir);
#                                          prints `export SLURM_CONF=DIR/slurm.conf` on stdout
#   cluster/local_slurm.sh stop DIR        cancel its jobs, kill its daemons by PID
#   cluster/local_slurm.sh status DIR      show its daemons and sinfo
#
# Typical use:   eval "$(cluster/local_slurm.sh /tmp/slurm)"; sinfo; ...; cluster/local_slurm.sh stop /tmp/slurm
#
# Everything lives under DIR: the munge key and socket, slurm.conf (free TCP ports picked at
# start), state and spool directories, logs, and one PID file per daemon (DIR/pids/*.pid).
# Nothing is written to /etc, and no system service is started; a machine-wide Slurm is left
# alone (the daemons here use their own ports, socket and config). As root, missing Debian
# packages are installed (apt-get install -y slurmctld slurmd slurm-client munge).
# Messages go to stderr; stdout carries only the export line, so `eval "$(...)"` works.
# Exit status: 0 up, 3 packages missing and not installable, 1 anything else.
set -euo pipefail

PACKAGES="slurmctld slurmd slurm-client munge"
START_TIMEOUT=${LOCAL_SLURM_TIMEOUT:-60}

say() { echo "local_slurm: $*" >&2; }
die() { say "error: $*"; exit "${2:-1}"; }

need_packages() {
  local missing=""
  for exe in slurmctld slurmd sbatch munged; do
    command -v "$exe" >/dev/null 2>&1 || [ -x "/usr/sbin/$exe" ] || missing="$missing $exe"
  done
  [ -z "$missing" ] && return 0
  if [ "$(id -u)" != 0 ]; then
    die "missing:$missing; as root: apt-get install -y $PACKAGES" 3
  fi
  command -v apt-get >/dev/null 2>&1 || die "missing:$missing and no apt-get to install $PACKAGES" 3
  say "installing $PACKAGES"
  export DEBIAN_FRONTEND=noninteractive
  # shellcheck disable=SC2086
  if ! apt-get install -y -qq $PACKAGES >/dev/null 2>&1; then
    apt-get update -qq >/dev/null 2>&1 || true
    # shellcheck disable=SC2086
    apt-get install -y -qq $PACKAGES >/dev/null 2>&1 || die "apt-get install $PACKAGES failed" 3
  fi
}

free_ports() {  # N free TCP ports on 127.0.0.1, one per line
  local py
  py=$(command -v python3 || command -v python) || die "python3 is needed to pick free ports"
  "$py" - "$1" <<'EOF'
import socket, sys
socks = []
for _ in range(int(sys.argv[1])):
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    socks.append(s)
for s in socks:
    print(s.getsockname()[1])
EOF
}

alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

sbin() { command -v "$1" 2>/dev/null || echo "/usr/sbin/$1"; }

start() {
  local dir=${1:-}
  need_packages
  if [ -z "$dir" ]; then
    dir=$(mktemp -d /tmp/granflow-slurm.XXXXXX)
  fi
  mkdir -p "$dir"
  dir=$(cd "$dir" && pwd)
  if alive "$dir/pids/slurmctld.pid" && alive "$dir/pids/slurmd.pid" && alive "$dir/pids/munged.pid"; then
    say "already running in $dir"
    echo "export SLURM_CONF=$dir/slurm.conf"
    return 0
  fi
  stop "$dir" 2>/dev/null || true
  mkdir -p "$dir"/{munge,state,spool,log,pids}
  # munged refuses a socket directory others cannot reach and a key others can read.
  chmod 755 "$dir" "$dir/munge"
  local user cpus mem ctld_port d_port
  user=$(id -un)
  cpus=$(nproc)
  [ "$cpus" -ge 2 ] || cpus=2  # room for the 2-rank test runs (config_overrides accepts it)
  # the node's memory in MB, so that jobs asking for --mem can run (default RealMemory: 1)
  mem=$(awk '/^MemTotal:/ {printf "%d", $2 / 1024 * 0.9}' /proc/meminfo 2>/dev/null || true)
  [ -n "$mem" ] && [ "$mem" -ge 256 ] || mem=1024
  read -r ctld_port d_port < <(free_ports 2 | xargs)
  # Job ids that no earlier cluster of this machine used: MPICH under srun names its shared
  # memory after the job and step (/dev/shm/mpich_shm_*), and a cancelled step leaves its
  # segment behind; the same "job 2 step 0" of the next cluster would open it and fail.
  local first_job=$(( ((RANDOM * 32768 + RANDOM) % 60000) * 1000 + 1 ))

  # munge: a fresh key, its own socket
  if [ ! -s "$dir/munge/munge.key" ]; then
    if [ -x "$(sbin mungekey)" ]; then
      "$(sbin mungekey)" --create --keyfile="$dir/munge/munge.key" --force 2>/dev/null \
        || dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
    else
      dd if=/dev/urandom of="$dir/munge/munge.key" bs=1024 count=1 status=none
    fi
  fi
  chmod 600 "$dir/munge/munge.key"
  local socket="$dir/munge/munge.socket.2"

  cat >"$dir/slurm.conf" <<EOF
# Single-node Slurm on loopback, written by granflow cluster/local_slurm.sh
ClusterName=granflow-local
SlurmctldHost=localhost(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$d_port
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/state/slurmctld.pid
SlurmdPidFile=$dir/spool/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
FirstJobId=$first_job
SchedulerType=sched/backfill
SchedulerParameters=batch_sched_delay=0
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
CommunicationParameters=NoCtldInAddrAny,NoInAddrAny
SlurmdParameters=config_overrides
ReturnToService=2
# Finished jobs stay visible to squeue/scontrol this long (s); no accounting here.
MinJobAge=600
# Seconds between SIGTERM and SIGKILL on cancel or time limit.
KillWait=5
# Feature "granflow" lets tests try --constraint (one a node lacks is refused at submission).
NodeName=localnode NodeAddr=127.0.0.1 NodeHostname=localhost CPUs=$cpus RealMemory=$mem Features=granflow State=UNKNOWN
PartitionName=debug Nodes=localnode Default=YES MaxTime=INFINITE State=UP
EOF
  export SLURM_CONF="$dir/slurm.conf"

  setsid "$(sbin munged)" --foreground --force --socket="$socket" --key-file="$dir/munge/munge.key" \
    --pid-file="$dir/munge/munged.pid" --log-file="$dir/log/munged.log" \
    --seed-file="$dir/munge/munged.seed" </dev/null >>"$dir/log/munged.out" 2>&1 &
  echo $! >"$dir/pids/munged.pid"
  local i
  for i in $(seq 100); do [ -S "$socket" ] && break; sleep 0.05; done
  [ -S "$socket" ] || { stop "$dir"; die "munged did not start; see $dir/log/munged.log $dir/log/munged.out"; }

  setsid "$(sbin slurmctld)" -D -c -f "$dir/slurm.conf" </dev/null >>"$dir/log/slurmctld.out" 2>&1 &
  echo $! >"$dir/pids/slurmctld.pid"
  setsid "$(sbin slurmd)" -D -N localnode -f "$dir/slurm.conf" </dev/null >>"$dir/log/slurmd.out" 2>&1 &
  echo $! >"$dir/pids/slurmd.pid"

  local t0=$SECONDS state=""
  while [ $((SECONDS - t0)) -lt "$START_TIMEOUT" ]; do
    for d in munged slurmctld slurmd; do
      alive "$dir/pids/$d.pid" || { tail -n 20 "$dir/log/$d.log" "$dir/log/$d.out" >&2 2>/dev/null || true
                                    stop "$dir"; die "$d exited during start-up (logs in $dir/log)"; }
    done
    state=$(sinfo -h -N -n localnode -o %t 2>/dev/null || true)
    [ "$state" = idle ] && break
    sleep 0.2
  done
  if [ "$state" != idle ]; then
    tail -n 20 "$dir/log/slurmctld.log" "$dir/log/slurmd.log" >&2 2>/dev/null || true
    stop "$dir"
    die "node not idle after ${START_TIMEOUT}s (state '${state}'); logs in $dir/log"
  fi
  say "up in $((SECONDS - t0))s: node localnode ($cpus CPUs, $mem MB), partition debug, slurmctld port $ctld_port, in $dir"
  say "stop with: $0 stop $dir"
  echo "export SLURM_CONF=$dir/slurm.conf"
}

stop() {
  local dir=${1:?usage: local_slurm.sh stop DIR}
  [ -d "$dir" ] || die "$dir: no such directory"
  # Cancel this cluster's jobs first, so no job step outlives slurmd.
  if [ -f "$dir/slurm.conf" ] && alive "$dir/pids/slurmctld.pid"; then
    local jobs
    jobs=$(SLURM_CONF="$dir/slurm.conf" timeout 10 squeue -h -o %A 2>/dev/null | sort -u | xargs || true)
    if [ -n "$jobs" ]; then
      # shellcheck disable=SC2086
      SLURM_CONF="$dir/slurm.conf" timeout 10 scancel $jobs 2>/dev/null || true
      local i
      for i in $(seq 50); do
        [ -z "$(SLURM_CONF="$dir/slurm.conf" timeout 5 squeue -h -t R,CG,PD -o %A 2>/dev/null)" ] && break
        sleep 0.2
      done
    fi
  fi
  # SIGTERM to all three at once (each takes ~2 s to exit), SIGKILL after 10 s.
  local d pid pids=""
  for d in slurmd slurmctld munged; do
    [ -f "$dir/pids/$d.pid" ] || continue
    pid=$(cat "$dir/pids/$d.pid")
    if kill -0 "$pid" 2>/dev/null; then
      kill -TERM "$pid" 2>/dev/null || true
      pids="$pids $pid"
    fi
  done
  for pid in $pids; do
    for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
    kill -0 "$pid" 2>/dev/null && kill -KILL "$pid" 2>/dev/null || true
  done
  rm -f "$dir"/pids/*.pid
  say "stopped the daemons of $dir"
}

status() {
  local dir=${1:?usage: local_slurm.sh status DIR}
  local d
  for d in munged slurmctld slurmd; do
    if alive "$dir/pids/$d.pid"; then echo "$d: running (pid $(cat "$dir/pids/$d.pid"))"
    else echo "$d: not running"; fi
  done
  SLURM_CONF="$dir/slurm.conf" sinfo 2>&1 || true
}

case "${1:-}" in
  stop) stop "${2:-}" ;;
  status) status "${2:-}" ;;
  start) start "${2:-}" ;;
  -h|--help) sed -n '2,18p' "$0" | sed 's/^# \{0,1\}//' ;;
  *) start "${1:-}" ;;
esac
