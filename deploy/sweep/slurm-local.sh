#!/usr/bin/env bash
# A throwaway single-node Slurm on this machine, from Debian's packages (slurm-wlm, munge), for trying and
# testing `turret sweep submit --slurm`. Everything it writes lives under STATE_DIR (its own slurm.conf,
# munge key and socket, spool, state and logs, non-default ports): nothing under /etc is touched, and `down`
# stops exactly the daemons `up` started (by their pid files).
#
#   deploy/sweep/slurm-local.sh up   STATE_DIR    # prints `export SLURM_CONF=...` for the client commands
#   deploy/sweep/slurm-local.sh down STATE_DIR
#
# With --install, installs slurm-wlm and munge with apt-get when missing (root only; one `apt-get update`).
# Exit 0 ok, 1 failure, 77 cannot run here (not root, no packages, daemons refuse to start): the line says why.
# slurmctld runs with proctrack/linuxproc, no cgroups, no accounting (nothing else is needed for array jobs
# and dependencies); MinJobAge=900 keeps finished jobs in `scontrol show job` for 15 minutes.
set -euo pipefail

usage() { echo "usage: $0 [--install] up|down STATE_DIR" >&2; exit 2; }
install=0
[ "${1:-}" = "--install" ] && { install=1; shift; }
[ $# -eq 2 ] || usage
action=$1
state=$2
skip() { echo "slurm-local: SKIP: $*"; exit 77; }
ctld_port=${TURRET_SLURMCTLD_PORT:-16817}
d_port=${TURRET_SLURMD_PORT:-16818}

stop_pidfile() {
    local f=$1 pid
    [ -s "$f" ] || return 0
    pid=$(cat "$f")
    # Only a process that still runs the daemon this file names (a reused pid is left alone).
    if kill -0 "$pid" 2>/dev/null && grep -qa -- "$2" "/proc/$pid/cmdline" 2>/dev/null; then
        kill "$pid"
        for _ in $(seq 50); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
        kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
    fi
    rm -f "$f"
}

down() {
    stop_pidfile "$state/run/slurmd.pid" slurmd
    stop_pidfile "$state/run/slurmctld.pid" slurmctld
    stop_pidfile "$state/run/munged.pid" munged
}

if [ "$action" = down ]; then
    down
    exit 0
fi
[ "$action" = up ] || usage

[ "$(id -u)" -eq 0 ] || skip "needs root (slurmd runs jobs as their users; this throwaway cluster runs as root)"
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    [ $install -eq 1 ] || skip "slurm-wlm and munge are not installed (apt-get install slurm-wlm munge, or --install)"
    command -v apt-get >/dev/null || skip "no apt-get to install slurm-wlm and munge"
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurm-wlm munge) >&2 ||
        skip "apt-get install slurm-wlm munge failed"
fi

mkdir -p "$state"
state=$(cd "$state" && pwd)
mkdir -p "$state"/{etc,state,spool,log,run}
install -d -m 0700 "$state/munge"
host=$(hostname -s)
# The node as slurmd sees it (CPUs, sockets, memory): a node declared bigger than it is would be drained.
node=$(slurmd -C | head -1)
case "$node" in NodeName=*) ;; *) skip "slurmd -C gave no node line: $node" ;; esac

# munge: its own key, socket, pid, log and seed (munged refuses group/world-writable paths, so 0700).
dd if=/dev/urandom of="$state/munge/munge.key" bs=1024 count=1 status=none
chmod 0400 "$state/munge/munge.key"
munged --force --socket="$state/munge/munge.socket" --key-file="$state/munge/munge.key" \
    --pid-file="$state/run/munged.pid" --log-file="$state/log/munged.log" --seed-file="$state/munge/seed" ||
    { down; skip "munged did not start: $(tail -3 "$state/log/munged.log" 2>/dev/null)"; }

cat >"$state/etc/slurm.conf" <<EOF
# Written by deploy/sweep/slurm-local.sh: a throwaway single-node cluster.
ClusterName=turret-local
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$d_port
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$state/munge/munge.socket
StateSaveLocation=$state/state
SlurmdSpoolDir=$state/spool
SlurmctldPidFile=$state/run/slurmctld.pid
SlurmdPidFile=$state/run/slurmd.pid
SlurmctldLogFile=$state/log/slurmctld.log
SlurmdLogFile=$state/log/slurmd.log
PlugStackConfig=$state/etc/plugstack.conf
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SwitchType=switch/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MinJobAge=900
SlurmctldTimeout=30
SlurmdTimeout=30
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=turret Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
: >"$state/etc/plugstack.conf"
export SLURM_CONF="$state/etc/slurm.conf"

slurmctld -c -f "$SLURM_CONF" || { down; skip "slurmctld did not start: $(tail -3 "$state/log/slurmctld.log")"; }
slurmd -f "$SLURM_CONF" -N "$host" || { down; skip "slurmd did not start: $(tail -3 "$state/log/slurmd.log")"; }
# Up when the node is idle (slurmd registered); ~5 s here.
for _ in $(seq 120); do
    st=$(sinfo -h -n "$host" -o %t 2>/dev/null || true)
    [ "$st" = idle ] && break
    sleep 0.5
done
if [ "${st:-}" != idle ]; then
    echo "slurm-local: node $host is '${st:-unknown}' after 60 s" >&2
    tail -5 "$state/log/slurmctld.log" "$state/log/slurmd.log" >&2 || true
    down
    skip "the single-node cluster did not come up"
fi
echo "export SLURM_CONF=$SLURM_CONF"
