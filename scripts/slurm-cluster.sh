#!/usr/bin/env bash
# A throwaway single-node Slurm cluster on loopback for the Slurm tests:
#
#   scripts/slurm-cluster.sh start STATE_DIR   # prints `export SLURM_CONF=STATE_DIR/slurm.conf` last
#   scripts/slurm-cluster.sh stop STATE_DIR    # safe to repeat, and after a failed start
#
# Everything lives under STATE_DIR: slurm.conf, a munge key and a munged of its own (own socket,
# named in AuthInfo so the daemons and every client using this SLURM_CONF talk to our munged and
# never a system one), slurmctld and slurmd with their pid files, logs and spool directories, and
# TCP ports picked free at start, so two clusters, or a leftover one, do not clash. The node is
# this host's short name on 127.0.0.1 with all its CPUs in one partition `debug`; no accounting,
# no cgroups (a container may not allow them). Installs nothing: scripts/slurm-packages.sh does.
#
# Daemons are only ever stopped by the PID in their own pid file, checked to be ours (its command
# line names STATE_DIR), and leftover job processes by a mark in their environment (see
# cancel_jobs), never by process name: other things may run on the machine. stop leaves STATE_DIR
# and its logs in place; the caller removes it.
set -euo pipefail

usage() {
    echo "usage: $0 start|stop STATE_DIR" >&2
    exit 2
}
[[ $# -eq 2 ]] || usage
action=$1
state=$2
PATH=$PATH:/usr/sbin:/sbin # the daemons live in /usr/sbin, not always on a user's PATH

log() { echo "slurm-cluster: $*" >&2; }

# Waits (a bit over) $1 seconds for the command after it to succeed, polling every 0.2 s.
wait_for() {
    local deadline=$((SECONDS + $1))
    shift
    until "$@"; do
        ((SECONDS < deadline)) || return 1
        sleep 0.2
    done
}

# The PID in pid file $1 if that process is alive and its command line names our state directory
# (guards against a stale file whose PID the kernel has since given to something else).
our_pid() {
    local pid
    [[ -s $1 ]] || return 1
    pid=$(<"$1")
    [[ $pid =~ ^[0-9]+$ ]] || return 1
    [[ -r /proc/$pid/cmdline ]] || return 1
    tr '\0' ' ' <"/proc/$pid/cmdline" | grep -qF -- "$state/" || return 1
    echo "$pid"
}

# SIGTERM the daemons of the given pid files (each ~2 s to exit, so all at once), wait up to
# 10 s for them, then SIGKILL whichever is left.
stop_daemons() {
    local file pid
    local -a pids=()
    for file in "$@"; do
        if pid=$(our_pid "$file"); then
            kill -TERM "$pid" 2>/dev/null || true
            pids+=("$pid")
        fi
    done
    if ((${#pids[@]})) && ! wait_for 10 all_gone "${pids[@]}"; then
        log "SIGKILL to what ignored SIGTERM for 10 s: ${pids[*]}"
        kill -KILL "${pids[@]}" 2>/dev/null || true
        wait_for 5 all_gone "${pids[@]}" || log "still there after SIGKILL: ${pids[*]}"
    fi
    rm -f "$@"
}

all_gone() {
    local pid
    for pid; do
        ! kill -0 "$pid" 2>/dev/null || return 1
    done
}

# slurmd does not take its jobs down with it: each job's slurmstepd, and the job's processes,
# would outlive the cluster. So stop first cancels every job while slurmctld still answers, and
# once the daemons are gone ends whatever of this cluster's jobs is left (slurmctld may have died
# first). Those processes are told apart by their environment, never by name: a slurmstepd
# carries our marker variable, inherited from slurmd, which we start with it; a job's processes
# carry SLURM_JOB_ID and this cluster's SLURM_CONF, which slurmstepd sets. The caller of this
# script and its ancestors may well have exported the same SLURM_CONF, so they are spared.
cancel_jobs() {
    local jobs
    our_pid "$state/slurmctld.pid" >/dev/null || return 0
    jobs=$(timeout 10 squeue -h -o %A 2>/dev/null) || return 0
    [[ -n $jobs ]] || return 0
    # shellcheck disable=SC2086 # one word per job id
    timeout 10 scancel $jobs 2>/dev/null || true
    # KillWait=2 below: SIGTERM, then SIGKILL 2 s later; allow for the epilog and completing.
    wait_for 15 no_running_jobs || log "jobs still running 15 s after scancel"
}

no_running_jobs() {
    [[ -z $(timeout 5 squeue -h -o %A -t R,CG,S,CF 2>/dev/null) ]]
}

leftover_job_processes() {
    local pid environ
    local -A spare=()
    pid=$$
    while [[ $pid =~ ^[0-9]+$ ]] && ((pid > 1)); do
        spare[$pid]=1
        pid=$(awk '{ print $4 }' "/proc/$pid/stat" 2>/dev/null) || break
    done
    for environ in /proc/[0-9]*/environ; do
        pid=${environ#/proc/}
        pid=${pid%/environ}
        [[ -z ${spare[$pid]:-} ]] || continue
        environ=$({ tr '\0' '\n' <"$environ"; } 2>/dev/null) || continue
        if grep -qxF -- "GAZE_SLURM_CLUSTER=$state" <<<"$environ" \
            || { grep -qxF -- "SLURM_CONF=$state/slurm.conf" <<<"$environ" \
                && grep -q '^SLURM_JOB_ID=' <<<"$environ"; }; then
            echo "$pid"
        fi
    done
}

stop_cluster() {
    [[ -d $state ]] || return 0
    export SLURM_CONF=$state/slurm.conf
    [[ -f $SLURM_CONF ]] && cancel_jobs
    stop_daemons "$state/slurmd.pid" "$state/slurmctld.pid"
    local left
    left=$(leftover_job_processes)
    if [[ -n $left ]]; then
        log "ending what is left of this cluster's jobs: pids ${left//$'\n'/ }"
        # shellcheck disable=SC2086 # one word per pid
        kill -TERM $left 2>/dev/null || true
        sleep 1
        left=$(leftover_job_processes)
        # shellcheck disable=SC2086
        [[ -z $left ]] || kill -KILL $left 2>/dev/null || true
    fi
    # munged last: slurmctld and slurmd still exchange (munge-signed) messages as they wind down.
    stop_daemons "$state/munge/munged.pid"
}

# Free TCP ports, asked of the kernel (bind to port 0 on all addresses, as the daemons bind).
free_ports() {
    python3 - "$1" <<'EOF'
import socket, sys
socks = []
for _ in range(int(sys.argv[1])):
    s = socket.socket()
    s.bind(("", 0))
    socks.append(s)
print(" ".join(str(s.getsockname()[1]) for s in socks))
EOF
}

dump_logs() {
    local f
    for f in "$state/munge/munged.log" "$state/slurmctld.log" "$state/slurmd.log" \
        "$state/slurmctld.out" "$state/slurmd.out"; do
        [[ -s $f ]] || continue
        echo "---- tail of $f" >&2
        tail -n 30 "$f" >&2
    done
}

fail_start() {
    log "$*"
    dump_logs
    stop_cluster || true
    exit 1
}

# Fails the start at once if a daemon that wrote its pid file has since died (say, a fatal
# error about slurm.conf), rather than after the whole wait.
daemons_alive() {
    local file
    for file in "$state/munge/munged.pid" "$state/slurmctld.pid" "$state/slurmd.pid"; do
        if [[ -s $file ]] && ! our_pid "$file" >/dev/null; then
            fail_start "${file##*/} names no running daemon: it died"
        fi
    done
}

node_state() {
    timeout 5 sinfo -h -N -n "$node" -o %t 2>/dev/null
}

ctld_up() {
    daemons_alive && timeout 5 scontrol ping 2>/dev/null | grep -q UP
}

node_idle() {
    daemons_alive && [[ $(node_state) == idle ]]
}

start_cluster() {
    mkdir -p "$state"
    state=$(cd "$state" && pwd -P)
    # A leftover cluster in this directory (say, from a killed test) goes first.
    stop_cluster
    # Throwaway: no job state is recovered from a previous run.
    rm -rf "$state/munge" "$state/ctld" "$state/spool" "$state"/*.log "$state"/*.out "$state/env"
    mkdir -p "$state/munge" "$state/ctld" "$state/spool"
    # munged wants every directory above its socket searchable by all (and writable by no other):
    # make ours so; a parent such as root's 0700 home only gets a warning thanks to --force below.
    chmod 0755 "$state/munge"
    chmod a+x "$state"

    node=$(hostname -s) # global: node_state uses it
    # Unix socket paths are capped at 107 bytes: munged's, and slurmd's one per job step.
    local longest="$state/spool/${node}_4294967295.4294967295"
    ((${#longest} <= 107)) || fail_start "STATE_DIR $state is too long for Unix socket paths"
    local user cpus mem_kb ctld_port d_port
    user=$(id -un)
    cpus=$(nproc)
    mem_kb=$(awk '/^MemTotal:/ { print $2 }' /proc/meminfo)
    read -r ctld_port d_port < <(free_ports 2)

    if command -v mungekey >/dev/null; then
        mungekey --create --keyfile="$state/munge/munge.key"
    else
        dd if=/dev/urandom of="$state/munge/munge.key" bs=1024 count=1 status=none
    fi
    chmod 0400 "$state/munge/munge.key"

    touch "$state/plugstack.conf" # no SPANK plugins from the system's /etc/slurm
    cat >"$state/slurm.conf" <<EOF
# Throwaway single-node cluster written by scripts/slurm-cluster.sh; stopped with its stop.
ClusterName=gaze
SlurmctldHost=$node(127.0.0.1)
SlurmctldPort=$ctld_port
SlurmdPort=$d_port
SlurmUser=$user
SlurmdUser=$user
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$state/munge/munged.sock
StateSaveLocation=$state/ctld
SlurmdSpoolDir=$state/spool
SlurmctldPidFile=$state/slurmctld.pid
SlurmdPidFile=$state/slurmd.pid
SlurmctldLogFile=$state/slurmctld.log
SlurmdLogFile=$state/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
PlugStackConfig=$state/plugstack.conf
MailProg=/bin/true
MpiDefault=none
# No cgroups: a container may not allow them.
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SchedulerType=sched/backfill
# A job that waits for a free CPU starts at the scheduler's next pass: each second with this,
# every 3 s without (a 6 x 1 s batch on 2 CPUs took 6.0 s against 9.1 s).
SchedulerParameters=batch_sched_delay=0
# CPUs as the unit, so two one-CPU tasks run side by side whatever the core/thread layout.
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
# The node as written here, whatever slurmd detects (a VM's topology may differ).
SlurmdParameters=config_overrides
ReturnToService=2
# A cancelled job gets SIGKILL 2 s after SIGTERM (default 30 s), so it winds down fast. The node
# is only marked DOWN (killing its jobs) when slurmd fails to answer pings for 60 s: on a busy
# 2-core machine a short SlurmdTimeout would make tests flaky, and it does not slow the start.
KillWait=2
SlurmdTimeout=60
InactiveLimit=0
# No accounting, so no sacct: a finished job stays visible to squeue -t all and scontrol show
# job for this long (seconds) after it ends, then is forgotten.
MinJobAge=300
NodeName=$node NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$((mem_kb / 1024 / 2)) State=UNKNOWN
PartitionName=debug Nodes=$node Default=YES MaxTime=INFINITE State=UP
EOF
    export SLURM_CONF=$state/slurm.conf

    munged --force \
        --socket="$state/munge/munged.sock" \
        --key-file="$state/munge/munge.key" \
        --pid-file="$state/munge/munged.pid" \
        --log-file="$state/munge/munged.log" \
        --seed-file="$state/munge/munged.seed" \
        </dev/null >"$state/munge/munged.out" 2>&1 \
        || fail_start "munged did not start"
    wait_for 10 test -S "$state/munge/munged.sock" || fail_start "no munged socket"

    # Each daemon forks into the background and writes its pid file; our file descriptors are
    # not left open in it (a test reading this script's output would otherwise never see EOF).
    slurmctld -f "$SLURM_CONF" </dev/null >"$state/slurmctld.out" 2>&1 \
        || fail_start "slurmctld did not start"
    # slurmd registers at once: start it when the controller answers, not before.
    wait_for 30 ctld_up || fail_start "slurmctld does not answer"
    # The marker variable, inherited by each job's slurmstepd, lets stop find leftover steps.
    env "GAZE_SLURM_CLUSTER=$state" slurmd -f "$SLURM_CONF" -N "$node" \
        </dev/null >"$state/slurmd.out" 2>&1 || fail_start "slurmd did not start"
    wait_for 60 node_idle || fail_start "node $node not idle after 60 s (state: $(node_state || true))"

    echo "export SLURM_CONF=$SLURM_CONF" >"$state/env"
    log "node $node idle; slurmctld port $ctld_port, slurmd port $d_port, logs in $state"
    echo "export SLURM_CONF=$SLURM_CONF"
}

case $action in
start) start_cluster ;;
stop)
    [[ -d $state ]] || exit 0
    state=$(cd "$state" && pwd -P)
    stop_cluster
    ;;
*) usage ;;
esac
