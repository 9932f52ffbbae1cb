#!/usr/bin/env bash
# Generate one part of a facetwin dataset per array task, then merge the parts.
#
#   sbatch --array=0-15 deploy/slurm/generate.sbatch             # 16 parts (0-15%4: at most 4 at once)
#   facetwin dataset merge --out $DATA/pengrui-100k $DATA/pengrui-100k.part-*
#
# Every part uses the same seed and config; part K does the shards k with k % N == K, where K is
# SLURM_ARRAY_TASK_ID (read by `--shard N`) and N the array size, so the task ids must be 0..N-1.
# A preempted, killed or failed task is simply requeued (`scontrol requeue JOB_K`): `--resume`
# completes its part without losing or duplicating samples. tests/slurm/run.sh runs this script on a
# one-node Slurm cluster, kills a task, requeues it and checks the merge against a one-machine run.
# Settings come from the environment (sbatch passes it on): FACETWIN, DATA, NAME, SAMPLES, SEED,
# EXTRA_ARGS (more `facetwin generate` options, e.g. "--shard-size 50 --size 128").
#SBATCH --job-name=facetwin-generate
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=04:00:00
#SBATCH --requeue
#SBATCH --open-mode=append
#SBATCH --output=facetwin-generate-%A_%a.log
set -euo pipefail

FACETWIN="${FACETWIN:-facetwin}"            # the release binary (target/release/facetwin)
DATA="${DATA:-$PWD/datasets}"
NAME="${NAME:-pengrui-100k}"
SAMPLES="${SAMPLES:-100000}"
SEED="${SEED:-0}"
PARTS="${SLURM_ARRAY_TASK_COUNT:?run as an array job: sbatch --array=0-N}"
TASK="${SLURM_ARRAY_TASK_ID:?run as an array job: sbatch --array=0-N}"
if [ "${SLURM_ARRAY_TASK_MIN:-0}" != 0 ] || [ "${SLURM_ARRAY_TASK_MAX:-$((PARTS - 1))}" != $((PARTS - 1)) ]; then
  echo "array task ids must be 0..N-1 (sbatch --array=0-$((PARTS - 1))), not ${SLURM_ARRAY_TASK_MIN}-${SLURM_ARRAY_TASK_MAX} with $PARTS tasks" >&2
  exit 2
fi
OUT="$DATA/$NAME.part-$(printf %03d "$TASK")"
echo "facetwin-generate: part $TASK of $PARTS into $OUT on $(hostname) (attempt $((${SLURM_RESTART_COUNT:-0} + 1)))"

# One EGL context per worker on the node's CPUs (llvmpipe); keep its threads to ours.
export LP_NUM_THREADS=1
resume=""                                   # a plain word, not an empty array: bash < 4.4 with set -u
[ -f "$OUT/manifest.json" ] && resume=--resume
# shellcheck disable=SC2086 # EXTRA_ARGS and resume are split into words on purpose
"$FACETWIN" generate --samples "$SAMPLES" --seed "$SEED" --out "$OUT" \
  --workers "${SLURM_CPUS_PER_TASK:-1}" --shard "$PARTS" $resume ${EXTRA_ARGS:-}
"$FACETWIN" dataset verify "$OUT"
