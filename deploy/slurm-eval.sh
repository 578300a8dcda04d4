#!/usr/bin/env bash
# A Parallax evaluation sharded over a Slurm job array: each array task runs
# `parallax eval` on its share (SLURM_ARRAY_TASK_ID − SLURM_ARRAY_TASK_MIN of
# SLURM_ARRAY_TASK_COUNT) and writes results-K-of-N.jsonl to a shared folder.
#   sbatch deploy/slurm-eval.sh                 # from the repository root, after a release build
#   parallax eval merge eval/example --out eval/example/merged --plan plans/example.toml
#SBATCH --job-name=parallax-eval
#SBATCH --array=0-7
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=02:00:00
#SBATCH --requeue
set -euo pipefail
PLAN=${PLAN:-plans/example.toml}
OUT=${OUT:-eval/example}
exec target/release/parallax eval "$PLAN" --out "$OUT" --jobs "${SLURM_CPUS_PER_TASK:-2}"
