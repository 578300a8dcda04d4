#!/usr/bin/env bash
# A Parallax evaluation sharded over a Slurm job array. The plan is split into SHARDS
# shards (default 8); each array task runs shard SLURM_ARRAY_TASK_ID of them and writes
# results-K-of-SHARDS.jsonl to a shared folder. The task id is the shard index as it is,
# so any array shape runs exactly the shards it names:
#   sbatch deploy/slurm-eval.sh                       # all 8 shards (--array=0-7 below)
#   sbatch --array=3 deploy/slurm-eval.sh             # rerun shard 3 only
#   SHARDS=16 sbatch --array=0-15 deploy/slurm-eval.sh  # another split: set both
# (from the repository root, after `cargo build --release`), then merge once:
#   target/release/parallax eval merge eval/example --out eval/example/merged --plan plans/example.toml
# Each task's log: parallax-eval-JOBID_TASK.log in the submission folder.
#SBATCH --job-name=parallax-eval
#SBATCH --array=0-7
#SBATCH --output=parallax-eval-%A_%a.log
#SBATCH --cpus-per-task=2
#SBATCH --mem=4G
#SBATCH --time=02:00:00
#SBATCH --requeue
set -euo pipefail
PLAN=${PLAN:-plans/example.toml}
OUT=${OUT:-eval/example}
SHARDS=${SHARDS:-8}
exec target/release/parallax eval "$PLAN" --out "$OUT" --shards "$SHARDS" --jobs "${SLURM_CPUS_PER_TASK:-2}"
