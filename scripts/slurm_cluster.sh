#!/usr/bin/env bash
# A one-node SLURM cluster on this machine (slurmctld + slurmd + munge from Debian's slurm-wlm packages), for
# trying `gfvla convert --executor slurm` and the training recipe without a real cluster, and for the tests.
#
#   bash scripts/slurm_cluster.sh start    # installs the packages if absent (root + apt-get), starts the daemons
#   eval "$(bash scripts/slurm_cluster.sh env)"   # SLURM_CONF for sbatch/squeue/sinfo in this shell
#   bash scripts/slurm_cluster.sh status   # sinfo
#   bash scripts/slurm_cluster.sh stop     # cancels every job, stops the daemons
#
# Everything (munge key, slurm.conf, state, spool, logs) lives under $GFVLA_SLURM_DIR (default
# /tmp/gfvla-slurm); nothing under /etc is written. The node has this machine's CPUs (nproc) and 90 % of its
# memory (/proc/meminfo); one partition, `cpu`. `start` is idempotent: a running cluster is left as it is.
set -euo pipefail

DIR=${GFVLA_SLURM_DIR:-/tmp/gfvla-slurm}
CONF=$DIR/slurm.conf
MUNGE_SOCKET=$DIR/munge/munge.socket
PARTITION=cpu
NODE=$(hostname -s)
CTLD_PORT=${GFVLA_SLURMCTLD_PORT:-6817}
SLURMD_PORT=${GFVLA_SLURMD_PORT:-6818}
PACKAGES=(slurmctld slurmd slurm-client munge)

say() { echo "slurm_cluster: $*" >&2; }
die() { say "$*"; exit 1; }

install_packages() {
    command -v slurmctld >/dev/null && command -v slurmd >/dev/null && command -v sbatch >/dev/null \
        && command -v munged >/dev/null && return 0
    if [ "$(id -u)" != 0 ] || ! command -v apt-get >/dev/null; then
        die "slurmctld/slurmd/munge are not installed; as root run 'apt-get install ${PACKAGES[*]}' (Debian/Ubuntu), or point SLURM_CONF at your own cluster"
    fi
    say "installing ${PACKAGES[*]} from the Debian archive"
    export DEBIAN_FRONTEND=noninteractive
    if ! apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}" >"$DIR/apt.log" 2>&1; then
        apt-get update -qq >>"$DIR/apt.log" 2>&1 || true
        apt-get install -y -qq --no-install-recommends "${PACKAGES[@]}" >>"$DIR/apt.log" 2>&1 \
            || die "apt-get install ${PACKAGES[*]} failed; see $DIR/apt.log"
    fi
}

running() {
    [ -f "$CONF" ] && SLURM_CONF=$CONF timeout 5 sinfo -h -N -o '%T' 2>/dev/null | grep -qE '^(idle|mixed|allocated)'
}

write_conf() {
    local cpus mem_mb
    cpus=$(nproc)
    mem_mb=$(awk '/^MemTotal:/ {printf "%d", $2 / 1024 * 0.9}' /proc/meminfo)
    cat >"$CONF" <<EOF
# Written by scripts/slurm_cluster.sh: a one-node cluster on this machine.
ClusterName=gfvla-local
SlurmctldHost=$NODE(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=$(id -un)
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$MUNGE_SOCKET
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
# no cgroups: processes are tracked by parent id, tasks are not pinned
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SwitchType=switch/none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU_Memory
DefMemPerCPU=$((mem_mb / cpus))
# a job whose dependency can never be met (a shard failed or was cancelled) is cancelled, not left pending
DependencyParameters=kill_invalid_depend
# finished jobs stay visible to squeue/scontrol for 10 minutes
MinJobAge=600
KillWait=5
ReturnToService=2
SlurmdTimeout=60
InactiveLimit=0
NodeName=$NODE NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=$PARTITION Nodes=$NODE Default=YES MaxTime=INFINITE State=UP
EOF
}

start_munge() {
    if [ -S "$MUNGE_SOCKET" ] && munge -n -S "$MUNGE_SOCKET" 2>/dev/null | unmunge -S "$MUNGE_SOCKET" >/dev/null 2>&1; then
        return 0
    fi
    mkdir -p "$DIR/munge"
    chmod 700 "$DIR/munge"
    if [ ! -s "$DIR/munge/munge.key" ]; then  # a key of this cluster's own, never shared
        dd if=/dev/urandom of="$DIR/munge/munge.key" bs=1024 count=1 status=none
        chmod 400 "$DIR/munge/munge.key"
    fi
    # 9>&-: the daemons must not inherit (and so hold for ever) the lock of this script
    munged --force --socket="$MUNGE_SOCKET" --key-file="$DIR/munge/munge.key" \
        --pid-file="$DIR/munge/munged.pid" --log-file="$DIR/log/munged.log" --seed-file="$DIR/munge/munged.seed" 9>&- \
        || die "munged did not start; see $DIR/log/munged.log"
}

alive() {  # a zombie (exited, not yet reaped by its parent) is not alive
    local stat
    stat=$(ps -o stat= -p "$1" 2>/dev/null) || return 1
    [[ $stat != Z* ]]
}

stop_pid() {  # the daemon $2 whose pid file is $1 (a stale file's pid, reused by another program, is left alone)
    local f=$1 name=$2 pid
    [ -f "$f" ] || return 0
    pid=$(cat "$f")
    if [ "$(ps -o comm= -p "$pid" 2>/dev/null)" = "$name" ] && kill "$pid" 2>/dev/null; then
        for _ in $(seq 50); do alive "$pid" || break; sleep 0.1; done
        kill -9 "$pid" 2>/dev/null || true
    fi
    rm -f "$f"
}

start() {
    mkdir -p "$DIR"
    exec 9>"$DIR/.lock"
    flock 9  # two callers at once (parallel test workers): one starts, the other finds it running
    if running; then
        echo "export SLURM_CONF=$CONF"
        return 0
    fi
    install_packages
    stop_daemons
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
    write_conf
    start_munge
    export SLURM_CONF=$CONF
    slurmctld -c -f "$CONF" 9>&- || die "slurmctld did not start; see $DIR/log/slurmctld.log"
    slurmd -f "$CONF" -N "$NODE" 9>&- || die "slurmd did not start; see $DIR/log/slurmd.log"
    for _ in $(seq 100); do
        if running; then
            say "one-node cluster up: partition '$PARTITION', $(nproc) CPUs; SLURM_CONF=$CONF"
            echo "export SLURM_CONF=$CONF"
            return 0
        fi
        sleep 0.2
    done
    die "the node did not become idle in 20 s; see $DIR/log/slurmctld.log and $DIR/log/slurmd.log"
}

stop_daemons() {
    stop_pid "$DIR/slurmd.pid" slurmd
    stop_pid "$DIR/slurmctld.pid" slurmctld
    if [ -S "$MUNGE_SOCKET" ]; then munged --stop --socket="$MUNGE_SOCKET" >/dev/null 2>&1 || true; fi
    stop_pid "$DIR/munge/munged.pid" munged
}

stop() {
    mkdir -p "$DIR"
    exec 9>"$DIR/.lock"
    flock 9
    if running; then
        SLURM_CONF=$CONF scancel --full --user="$(id -un)" 2>/dev/null || true
        for _ in $(seq 50); do
            [ -z "$(SLURM_CONF=$CONF squeue -h -o %i 2>/dev/null)" ] && break
            sleep 0.2
        done
    fi
    stop_daemons
    say "stopped"
}

case "${1:-}" in
    start) start ;;
    stop) stop ;;
    status) running && SLURM_CONF=$CONF sinfo || die "not running (bash scripts/slurm_cluster.sh start)" ;;
    env) echo "export SLURM_CONF=$CONF" ;;
    *) die "usage: bash scripts/slurm_cluster.sh start|stop|status|env" ;;
esac
