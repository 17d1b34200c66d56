#!/usr/bin/env bash
# A real single-node Slurm on this machine, for development and the tests of
# `lcsrl experiment paper --executor slurm` (Debian's slurm-wlm and munge).
#
#   bash scripts/slurm.sh start    install if missing, write slurm.conf, start munged,
#                                  slurmctld and slurmd; wait until the node takes jobs
#   bash scripts/slurm.sh stop     stop the daemons this script started (munged only if
#                                  `start` started it)
#   bash scripts/slurm.sh status   the daemons, the node and the queue
#   bash scripts/slurm.sh env      the line to eval in a shell: export SLURM_CONF=...
#
# Everything lives in $LCSRL_SLURM_DIR (default /tmp/lcsrl-slurm): slurm.conf, state, spool,
# logs and pid files; the system's /etc/slurm is not touched. Clients (sbatch, squeue,
# scancel, lcsrl) find the cluster through SLURM_CONF=$LCSRL_SLURM_DIR/slurm.conf; `start`
# prints it. One such cluster per machine (the daemons listen on fixed ports, 6817 and 6818
# by default: LCSRL_SLURM_PORT, LCSRL_SLURM_PORT+1). `start` on a running cluster checks it
# and returns. A failure to start is an error naming the daemon and its log, never a skip.
set -euo pipefail

DIR="${LCSRL_SLURM_DIR:-/tmp/lcsrl-slurm}"
PORT="${LCSRL_SLURM_PORT:-6817}"
CONF="$DIR/slurm.conf"
export SLURM_CONF="$CONF"

die() {
    echo "scripts/slurm.sh: $*" >&2
    exit 1
}

install() {
    if command -v slurmctld >/dev/null && command -v slurmd >/dev/null \
        && command -v munged >/dev/null && command -v sbatch >/dev/null; then
        return
    fi
    [ "$(id -u)" = 0 ] || die "slurm-wlm and munge are not installed, and installing them needs root"
    echo "installing slurm-wlm and munge (Debian packages) ..."
    export DEBIAN_FRONTEND=noninteractive
    apt-get install -y -q slurm-wlm munge >/dev/null 2>&1 \
        || { apt-get update -q >/dev/null && apt-get install -y -q slurm-wlm munge >/dev/null; } \
        || die "apt-get install slurm-wlm munge failed"
}

write_conf() {
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log"
    local host node
    host="$(hostname -s)"
    # The node's real layout (CPUs, sockets, cores, memory), as slurmd itself detects it.
    node="$(slurmd -C | head -n 1)"
    [[ "$node" == NodeName=* ]] || die "slurmd -C did not describe this node: $node"
    cat >"$CONF" <<EOF
# Written by scripts/slurm.sh: a single-node cluster on $host for development and tests.
ClusterName=lcsrl
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=$PORT
SlurmdPort=$((PORT + 1))
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
# No cgroups in a container: processes tracked by parentage, no task binding.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
SchedulerType=sched/backfill
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
# Finished jobs stay visible to squeue for 5 minutes.
MinJobAge=300
KillWait=10
$node NodeAddr=127.0.0.1 State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP
EOF
}

running() { # pid file
    [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null
}

wait_for() { # what, seconds, command...
    local what="$1" secs="$2"
    shift 2
    for _ in $(seq 1 $((secs * 4))); do
        if "$@" >/dev/null 2>&1; then return 0; fi
        sleep 0.25
    done
    return 1
}

node_idle() {
    sinfo -h -N -o "%T" | grep -qE '^(idle|mixed|allocated)'
}

start() {
    install
    if running "$DIR/slurmctld.pid" && running "$DIR/slurmd.pid" && scontrol ping >/dev/null 2>&1; then
        wait_for node 30 node_idle || die "the running cluster's node is not up: $(sinfo -h -N -o '%T %E')"
        echo "slurm is running: export SLURM_CONF=$CONF"
        return
    fi
    stop quiet
    for port in "$PORT" "$((PORT + 1))"; do
        if (echo >"/dev/tcp/127.0.0.1/$port") 2>/dev/null; then
            die "port $port is in use by another process (another Slurm? see ss -ltnp); set LCSRL_SLURM_PORT to a free pair of ports"
        fi
    done
    write_conf
    # munged: the key Debian's package created; its own run directory.
    [ -f /etc/munge/munge.key ] || die "/etc/munge/munge.key is missing (reinstall munge)"
    if ! pgrep -x munged >/dev/null; then
        mkdir -p /run/munge && chown munge:munge /run/munge
        runuser -u munge -- /usr/sbin/munged 2>"$DIR/log/munged.err" \
            || die "munged did not start: $(cat "$DIR/log/munged.err")"
        started_munged=1
    fi
    wait_for munge 10 bash -c 'munge -n | unmunge' || die "munge does not authenticate (munge -n | unmunge fails)"
    if [ -n "${started_munged:-}" ]; then
        # Started here, so `stop` stops it too (a munged that was running is left alone); its
        # pid once it has daemonised (its own pid file, else the newest munged).
        { cat /run/munge/munged.pid 2>/dev/null || pgrep -x -n munged; } >"$DIR/munged.pid" || true
    fi
    slurmctld -f "$CONF" >"$DIR/log/slurmctld.out" 2>&1 \
        || die "slurmctld did not start: see $DIR/log/slurmctld.log and $DIR/log/slurmctld.out"
    wait_for slurmctld 30 running "$DIR/slurmctld.pid" \
        || die "slurmctld did not stay up; see $DIR/log/slurmctld.log"
    wait_for slurmctld 30 scontrol ping || die "slurmctld does not answer; see $DIR/log/slurmctld.log"
    slurmd -f "$CONF" >"$DIR/log/slurmd.out" 2>&1 \
        || die "slurmd did not start: see $DIR/log/slurmd.log and $DIR/log/slurmd.out"
    wait_for slurmd 30 running "$DIR/slurmd.pid" \
        || die "slurmd did not stay up; see $DIR/log/slurmd.log"
    if ! wait_for node 60 node_idle; then
        scontrol update nodename="$(hostname -s)" state=resume >/dev/null 2>&1 || true
        wait_for node 30 node_idle \
            || die "the node did not come up ($(sinfo -h -N -o '%T %E')); see $DIR/log/slurmd.log"
    fi
    echo "slurm started: export SLURM_CONF=$CONF"
}

stop() {
    local quiet="${1:-}"
    for d in slurmd slurmctld; do
        local pidf="$DIR/$d.pid"
        if running "$pidf"; then
            local pid
            pid="$(cat "$pidf")"
            kill "$pid"
            for _ in $(seq 1 40); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
            kill -0 "$pid" 2>/dev/null && kill -9 "$pid"
            [ -z "$quiet" ] && echo "stopped $d ($pid)"
        fi
        rm -f "$pidf"
    done
    # munged only when `start` started it (its pid recorded in $DIR/munged.pid).
    if [ -z "$quiet" ] && running "$DIR/munged.pid"; then
        local pid
        pid="$(cat "$DIR/munged.pid")"
        kill "$pid" 2>/dev/null || true
        for _ in $(seq 1 40); do kill -0 "$pid" 2>/dev/null || break; sleep 0.25; done
        echo "stopped munged ($pid)"
    fi
    [ -z "$quiet" ] && rm -f "$DIR/munged.pid"
    return 0
}

status() {
    for d in munged slurmctld slurmd; do
        if pgrep -x "$d" >/dev/null; then echo "$d: running"; else echo "$d: not running"; fi
    done
    if scontrol ping >/dev/null 2>&1; then
        sinfo -N -o "%N %T %c CPUs %m MB"
        squeue -o "%i %j %T %M %R"
    fi
}

case "${1:-}" in
    start) start ;;
    stop) stop ;;
    status) status ;;
    env) echo "export SLURM_CONF=$CONF" ;;
    *) die "usage: bash scripts/slurm.sh start|stop|status|env" ;;
esac
