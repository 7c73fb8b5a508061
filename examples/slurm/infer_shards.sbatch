#!/bin/bash
# P3Depth predictions for one shard of a test set per array task (task I of N takes
# every N-th item of INPUT, in its own order), with the official test framing; then
# eval_shards.sbatch scores the shards once the array has ended and `eval
# --from-scores` merges them into one run's document:
#
#   JOB=$(CHECKPOINT=p3depth_nyu.ckpt INPUT=splits/nyudepthv2_test_files_with_gt.txt \
#         ROOT=nyu/test OUT=pred/nyu sbatch --parsable --array=0-7 examples/slurm/infer_shards.sbatch)
#   PAIRS=splits/nyudepthv2_test_files_with_gt.txt GT=nyu/test PRED=pred/nyu OUT=scores \
#     sbatch --dependency=afterok:$JOB --array=0-7 examples/slurm/eval_shards.sbatch
#   p3d-tools eval --dataset nyu --protocol p3depth --pairs splits/nyudepthv2_test_files_with_gt.txt \
#       --gt nyu/test --pred pred/nyu --from-scores scores/shard_*.csv --json nyu.json
#
# A rerun skips the predictions that exist (a requeued task redoes only its rest). Two
# NYU frames took 4.2 s on 2 cores of this project's machine (the weights' loading
# included), so a task of 654/8 images takes minutes on CPU; the weights are loaded once
# per task, and the prepared weights are cached under PREPARED (default: the user's
# cache folder) for the next task on the node.
#
# Environment (override with sbatch --export=ALL,VAR=...):
#   P3D         the p3d-tools binary                   (default: p3d-tools on PATH)
#   CHECKPOINT  .ckpt, .pth or .safetensors trained with the official code
#   INPUT       an image folder or a list (BTS split file, CSV with an rgb column)
#   ROOT        the folder the list's paths are relative to (default: the list's folder)
#   OUT         the predictions' folder (mirrors the input paths)
#   DATASET     --dataset framing: nyu, kitti or none   (default: nyu)
#   DEVICE      cpu or cuda                            (default: cpu)
#   PREPARED    --prepared-cache                       (default: as p3d-tools infer)
#
#SBATCH --job-name=infer-shards
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=01:00:00
#SBATCH --output=infer-shards-%A_%a.log
set -euo pipefail
: "${CHECKPOINT:?set CHECKPOINT to the weights}"
: "${INPUT:?set INPUT to the images (folder or list)}"
: "${OUT:?set OUT to the predictions folder}"
P3D=${P3D:-p3d-tools}
N=${SLURM_ARRAY_TASK_COUNT:?run with sbatch --array}
args=(infer --checkpoint "$CHECKPOINT" --input "$INPUT" --out "$OUT" --dataset "${DATASET:-nyu}"
      --device "${DEVICE:-cpu}" --shard "${SLURM_ARRAY_TASK_ID}/${N}" --quiet)
[ -n "${ROOT:-}" ] && args+=(--root "$ROOT")
[ -n "${PREPARED:-}" ] && args+=(--prepared-cache "$PREPARED")
# candle's CPU kernels take their threads from RAYON_NUM_THREADS: the task's own CPUs.
export RAYON_NUM_THREADS=${SLURM_CPUS_PER_TASK:-1}
exec "$P3D" "${args[@]}"
