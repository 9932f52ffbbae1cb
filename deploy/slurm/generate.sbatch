#!/usr/bin/env bash
# Generate one part of a facetwin dataset per array task, then merge the parts.
#
#   sbatch --array=0-15 deploy/slurm/generate.sbatch             # 16 parts
#   facetwin dataset merge --out $DATA/pengrui-100k $DATA/pengrui-100k.part-*
#
# Every part uses the same seed and config; part K does the shards k with k % N == K, where K is
# SLURM_ARRAY_TASK_ID (read by `--shard N`) and N the array size. A preempted or killed task is
# simply requeued: `--resume` completes its part without losing or duplicating samples.
#SBATCH --job-name=facetwin-generate
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --output=facetwin-generate-%A_%a.log
set -euo pipefail

FACETWIN="${FACETWIN:-facetwin}"            # the release binary (target/release/facetwin)
DATA="${DATA:-$PWD/datasets}"
NAME="${NAME:-pengrui-100k}"
SAMPLES="${SAMPLES:-100000}"
SEED="${SEED:-0}"
PARTS="${SLURM_ARRAY_TASK_COUNT:?run as an array job: sbatch --array=0-N}"
OUT="$DATA/$NAME.part-$(printf %03d "$SLURM_ARRAY_TASK_ID")"

# One EGL context per worker on the node's CPUs (llvmpipe); keep its threads to ours.
export LP_NUM_THREADS=1
resume=()
[ -f "$OUT/manifest.json" ] && resume=(--resume)
"$FACETWIN" generate --samples "$SAMPLES" --seed "$SEED" --out "$OUT" \
  --workers "${SLURM_CPUS_PER_TASK:-1}" --shard "$PARTS" "${resume[@]}" ${EXTRA_ARGS:-}
"$FACETWIN" dataset verify "$OUT"
