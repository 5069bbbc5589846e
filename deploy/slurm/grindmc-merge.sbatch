#!/bin/bash
# The merge of a finished job array's shards into one set of results
# (docs/overnight.md, "Shards on a cluster"): submit it with --dependency=afterok:<array id>.
#SBATCH --job-name=grindmc-merge --cpus-per-task=2 --time=01:00:00
#SBATCH --output=grindmc-merge-%j.log
set -euo pipefail
STUDY="${STUDY:-studies/basin-mixer.toml}"
SHARDS="${SHARDS:-shards/$(basename "$STUDY" .toml)}"
RESULTS="${RESULTS:-results/$(basename "$STUDY" .toml)}"
grindmc merge "$RESULTS" "$SHARDS"/*
