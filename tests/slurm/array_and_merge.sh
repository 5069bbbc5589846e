#!/usr/bin/env bash
# the cluster recipe (docs/overnight.md) on a real one-node Slurm (run by .ci/run, as root):
# the job array of deploy/slurm/grindmc-array.sbatch over 4 shards of the
# short study, the merge job of deploy/slurm/grindmc-merge.sbatch after it
# with --dependency=afterok, both submitted exactly as docs/overnight.md shows (only the
# study, its size and the CPUs per task are overridden for a 2-core machine),
# then the merged results compared value for value with one single run.
# Needs grindmc on PATH, Debian's slurm-wlm and munge, pyarrow.
set -euo pipefail
cd "$(dirname "$0")/../.."
work=$(mktemp -d)
cluster="$work/cluster"
deploy/slurm/one-node-cluster.sh "$cluster"
export SLURM_CONF="$cluster/slurm.conf"
stop_cluster() {
  scancel "${array:-0}" "${merge:-0}" >/dev/null 2>&1 || true
  scontrol shutdown >/dev/null 2>&1 || true
  # The daemons write their state files as they stop: wait for them to exit
  # before removing the folder (else rm races them and fails).
  for _ in $(seq 1 40); do
    pgrep -x slurmctld >/dev/null || pgrep -x slurmd >/dev/null || break
    sleep 0.5
  done
  rm -rf "$work" || { sleep 2; rm -rf "$work"; }
}
trap stop_cluster EXIT

export STUDY=studies/bench/basin-mixer-short.toml VARIANTS=6000
export SHARDS="$work/shards" RESULTS="$work/merged"
# docs/overnight.md, "Shards on a cluster": the array, then the merge once it is done.
array=$(sbatch --parsable --array=0-3 --cpus-per-task=1 --output="$work/array-%a.log" deploy/slurm/grindmc-array.sbatch)
merge=$(sbatch --parsable --dependency=afterok:"$array" --cpus-per-task=1 --mem=1G --output="$work/merge.log" deploy/slurm/grindmc-merge.sbatch)
echo "submitted array job $array (4 shards) and merge job $merge"

# Wait for both (squeue lists pending and running jobs; it must answer).
# A failed shard leaves the merge pending for ever: stop waiting then.
pending() { squeue -h -j "$array,$merge" -o %i; }
wait_for_jobs() {
  for _ in $(seq 1 300); do
    [ -z "$(pending)" ] && break
    squeue -h -j "$merge" -o %r | grep -q DependencyNeverSatisfied && break
    sleep 1
  done
}
wait_for_jobs
states=$(for job in "$array" "$merge"; do scontrol -o show job "$job"; done | grep -o 'JobState=[A-Z_]*' | sort | uniq -c)
echo "$states"
if [ -n "$(pending)" ] || echo "$states" | grep -v -q 'JobState=COMPLETED'; then
  echo "array_and_merge.sh: the jobs did not all complete" >&2
  tail -n 30 "$work"/*.log >&2 || true
  exit 1
fi
[ "$(echo "$states" | awk '{print $1}')" -eq 5 ] || { echo "expected 4 array tasks and 1 merge" >&2; exit 1; }

grindmc run "$STUDY" --variants "$VARIANTS" --out "$work/single"
python3 tests/clients/same_results.py "$work/single" "$RESULTS"
echo "Slurm array of 4 shards + merge job = one single run"

# A study whose targets fail, through the same array and merge
# (docs/commands.md, "Exit codes"): every shard exits 0, so the array
# completes and the dependent merge starts; the merge judges all shards'
# variants and exits 6 with the verdict in its log.
targets="$work/failing-targets.toml"
{ cat "$STUDY"; printf '\n[targets]\nsegment_p_loss = 1e-6\n'; } > "$targets"
export STUDY="$targets" SHARDS="$work/shards-targets" RESULTS="$work/merged-targets"
array=$(sbatch --parsable --array=0-3 --cpus-per-task=1 --output="$work/targets-array-%a.log" deploy/slurm/grindmc-array.sbatch)
merge=$(sbatch --parsable --dependency=afterok:"$array" --cpus-per-task=1 --mem=1G --output="$work/targets-merge.log" deploy/slurm/grindmc-merge.sbatch)
echo "submitted array job $array and merge job $merge of a study with failing targets"
wait_for_jobs
array_states=$(scontrol -o show job "$array" | grep -o 'JobState=[A-Z_]*' | sort | uniq -c)
merge_line=$(scontrol -o show job "$merge")
echo "$array_states"
if [ -n "$(pending)" ] || [ "$(echo "$array_states" | awk '$2 == "JobState=COMPLETED" {print $1}')" != 4 ]; then
  echo "array_and_merge.sh: the shards of a study with failing targets did not all complete (exit 0)" >&2
  tail -n 30 "$work"/targets-*.log >&2 || true
  exit 1
fi
echo "$merge_line" | grep -q 'ExitCode=6:0' || {
  echo "array_and_merge.sh: the merge did not exit 6 for failing targets: $merge_line" >&2
  tail -n 30 "$work/targets-merge.log" >&2 || true
  exit 1
}
grep -q 'program fails' "$work/targets-merge.log" || { echo "array_and_merge.sh: no verdict in the merge's log" >&2; exit 1; }
grep -q 'judged by grindmc merge over all 4 shards' "$work"/targets-array-0.log || {
  echo "array_and_merge.sh: a shard's log does not say the merge judges" >&2
  exit 1
}
echo "failing targets: 4 shards exited 0, the merge exited 6 with the verdict"
