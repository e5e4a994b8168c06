#!/bin/bash
# Prepare a dataset as a Slurm array job: task K of N takes items K, K+N, K+2N, …
# of the same sorted listing and writes out/manifest.K-of-N.jsonl. Resubmitting the
# array with --resume skips finished objects (outputs are written atomically).
#
#   sbatch --array=0-15 scripts/slurm_batch.sh /data/objaverse /data/out
#   cat /data/out/manifest.*-of-16.jsonl > /data/out/manifest.jsonl
#
#SBATCH --job-name=splatbake-prepare
#SBATCH --cpus-per-task=8
#SBATCH --mem=16G
#SBATCH --time=04:00:00
#SBATCH --output=splatbake-prepare-%A_%a.log
set -euo pipefail
SOURCE=${1:?usage: slurm_batch.sh SOURCE_DIR_OR_JSONL OUT_DIR [extra batch flags]}
OUT=${2:?usage: slurm_batch.sh SOURCE_DIR_OR_JSONL OUT_DIR [extra batch flags]}
shift 2
N=${SLURM_ARRAY_TASK_COUNT:?run under sbatch --array=0-(N-1)}
K=${SLURM_ARRAY_TASK_ID:?run under sbatch --array}
SPLATBAKE=${SPLATBAKE:-splatbake}
exec "$SPLATBAKE" --progress none batch "$SOURCE" -o "$OUT" \
    --shard "$K/$N" --jobs "${SLURM_CPUS_PER_TASK:-1}" --resume --fill "$@"
