#!/usr/bin/env bash
# A one-node Slurm cluster on this machine, for the Slurm tests (tests/slurm.rs):
#   bash tests/slurm/cluster.sh start   # munge (if not running), slurmctld, slurmd
#   bash tests/slurm/cluster.sh stop
# Needs root and Debian's slurm-wlm and munge (.ci/run installs them). No systemd or
# cgroups: processes are tracked through /proc (proctrack/linuxproc, task/none).
# Every file of the cluster lives in $FELIS_SLURM_DIR (default /tmp/felis-slurm); its
# configuration is $FELIS_SLURM_DIR/slurm.conf, which the tests find by SLURM_CONF or there.
set -euo pipefail
dir="${FELIS_SLURM_DIR:-/tmp/felis-slurm}"
conf="$dir/slurm.conf"

stop() {
    for d in slurmd slurmctld; do
        if [ -f "$dir/$d.pid" ]; then
            kill "$(cat "$dir/$d.pid")" 2>/dev/null || true
            rm -f "$dir/$d.pid"
        fi
    done
}

start_munge() {
    if munge -n 2>/dev/null | unmunge >/dev/null 2>&1; then
        return
    fi
    # A fresh key for this machine's only node.
    install -d -o munge -g munge -m 0700 /etc/munge /var/log/munge /var/lib/munge /run/munge
    if [ ! -s /etc/munge/munge.key ]; then
        head -c 1024 /dev/urandom > /etc/munge/munge.key
    fi
    chown munge:munge /etc/munge/munge.key
    chmod 0400 /etc/munge/munge.key
    # As root it warns that its log folder is not root's: harmless.
    munged --force 2>/dev/null
    munge -n | unmunge >/dev/null
}

start() {
    stop
    mkdir -p "$dir/state" "$dir/spool"
    local host
    host="$(hostname -s)"
    cat > "$conf" <<EOF
ClusterName=felis
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
SchedulerType=sched/backfill
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
MpiDefault=none
ReturnToService=2
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/slurmctld.log
SlurmdLogFile=$dir/slurmd.log
NodeName=$host NodeAddr=127.0.0.1 CPUs=$(nproc) State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
    start_munge
    slurmctld -f "$conf"
    slurmd -f "$conf"
    for _ in $(seq 60); do
        if SLURM_CONF="$conf" sinfo -h -o %t 2>/dev/null | grep -q idle; then
            echo "slurm: one node idle ($host, $(nproc) CPUs); SLURM_CONF=$conf"
            return
        fi
        sleep 0.5
    done
    echo "slurm: the node did not come up; see $dir/slurmctld.log and $dir/slurmd.log" >&2
    tail -5 "$dir/slurmctld.log" "$dir/slurmd.log" >&2 || true
    exit 1
}

case "${1:-}" in
    start) start ;;
    stop) stop ;;
    *) echo "usage: $0 start|stop" >&2; exit 2 ;;
esac
