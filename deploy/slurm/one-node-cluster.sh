#!/usr/bin/env bash
# Starts a one-node Slurm cluster on this machine (slurmctld and slurmd as
# root, munge for authentication), so that the job files beside this script
# can be tried, and are tried in CI (.ci/run), as they would run on a real
# cluster. Needs Debian's slurm-wlm and munge. Usage:
#
#   deploy/slurm/one-node-cluster.sh DIR     # config, state and logs in DIR
#   export SLURM_CONF=DIR/slurm.conf         # for sbatch, squeue, scontrol
#
# Stop it with: scontrol shutdown; pkill munged
set -euo pipefail
dir=$(realpath -m "${1:?usage: one-node-cluster.sh DIR}")
mkdir -p "$dir/state" "$dir/spool" "$dir/log"
node=$(hostname -s)
cpus=$(nproc)
mem=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 * 9 / 10 ))
cat >"$dir/slurm.conf" <<CONF
ClusterName=grindmc-ci
SlurmctldHost=$node
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
MpiDefault=none
ReturnToService=2
SchedulerType=sched/backfill
MinJobAge=600
NodeName=$node CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=ci Nodes=$node Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
CONF
export SLURM_CONF="$dir/slurm.conf"

# munge: the key comes with Debian's package; the daemon runs as its own user.
mkdir -p /run/munge && chown munge:munge /run/munge
if ! pgrep -x munged >/dev/null; then
  runuser -u munge -- /usr/sbin/munged
fi
munge -n | unmunge >/dev/null

slurmctld -f "$SLURM_CONF"
slurmd -f "$SLURM_CONF"
for _ in $(seq 1 60); do
  state=$(sinfo -h -n "$node" -o '%T' 2>/dev/null || true)
  [ "$state" = idle ] && { echo "one-node Slurm cluster up: $node, $cpus CPUs (SLURM_CONF=$SLURM_CONF)"; exit 0; }
  sleep 1
done
echo "one-node-cluster.sh: node $node did not become idle (state: ${state:-none}); logs in $dir/log" >&2
tail -n 20 "$dir/log/"*.log >&2 || true
exit 1
