#!/bin/bash
# The merge of a finished job array's shards into one set of results
# (docs/overnight.md, "Shards on a cluster"): submit it with --dependency=afterok:<array id>.
# Sized for 1e8 variants of a study twice the basin mixer's ("Sizing a run").
#SBATCH --job-name=grindmc-merge --cpus-per-task=4 --mem=8G --time=04:00:00
#SBATCH --output=grindmc-merge-%j.log
set -euo pipefail
STUDY="${STUDY:-studies/basin-mixer.toml}"
SHARDS="${SHARDS:-shards/$(basename "$STUDY" .toml)}"
RESULTS="${RESULTS:-results/$(basename "$STUDY" .toml)}"
grindmc merge "$RESULTS" "$SHARDS"/*
