#!/bin/bash
# One shard of a grindmc study per array task (docs/overnight.md, "Shards on a cluster").
# Submit from the folder that holds studies/; edit the three values below or
# override them at submission (sbatch --export=ALL,STUDY=...,VARIANTS=...).
#SBATCH --job-name=grindmc --array=0-31 --cpus-per-task=8 --time=08:00:00
#SBATCH --output=grindmc-%A_%a.log
set -euo pipefail
STUDY="${STUDY:-studies/basin-mixer.toml}"
VARIANTS="${VARIANTS:-1000000}"
SHARDS="${SHARDS:-shards/$(basename "$STUDY" .toml)}"
grindmc run "$STUDY" --variants "$VARIANTS" \
  --shard "${SLURM_ARRAY_TASK_ID}/${SLURM_ARRAY_TASK_COUNT}" \
  --threads "${SLURM_CPUS_PER_TASK}" --out "$SHARDS/${SLURM_ARRAY_TASK_ID}"
