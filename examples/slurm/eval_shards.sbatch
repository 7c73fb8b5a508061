#!/bin/bash
# Scores one shard of a prediction set per array task, one per-image CSV each; the
# shards then merge into the document one run over all the images gives (bootstrap
# included), and a lost task is an error naming its images:
#
#   GT=nyu/test PRED=out/nyu OUT=scores sbatch --array=0-7 examples/slurm/eval_shards.sbatch
#   p3d-tools eval --dataset nyu --protocol p3depth --gt nyu/test --pred out/nyu \
#       --from-scores scores/shard_*.csv --bootstrap 1000 --json nyu.json
#
# Environment (override with sbatch --export=ALL,VAR=...):
#   P3D       the p3d-tools binary                 (default: p3d-tools on PATH)
#   DATASET   --dataset                            (default: nyu)
#   PROTOCOL  --protocol                           (default: p3depth)
#   GT, PRED  --gt and --pred, or PAIRS for --pairs (a CSV id,gt,pred or a split file)
#   OUT       the folder of the per-image CSVs, shard_<task>.csv
#
#SBATCH --job-name=eval-shards
#SBATCH --cpus-per-task=2
#SBATCH --mem=2G
#SBATCH --time=00:30:00
#SBATCH --output=eval-shards-%A_%a.log
set -euo pipefail
: "${OUT:?set OUT to the folder of the per-image CSVs}"
P3D=${P3D:-p3d-tools}
N=${SLURM_ARRAY_TASK_COUNT:?run with sbatch --array}
TASK=${SLURM_ARRAY_TASK_ID}
args=(eval --dataset "${DATASET:-nyu}" --protocol "${PROTOCOL:-p3depth}" --quiet
      --shard "$TASK/$N" --per-image "$OUT/shard_$TASK.csv" -j "${SLURM_CPUS_PER_TASK:-1}")
[ -n "${PAIRS:-}" ] && args+=(--pairs "$PAIRS")
[ -n "${GT:-}" ] && args+=(--gt "$GT")
[ -n "${PRED:-}" ] && args+=(--pred "$PRED")
mkdir -p "$OUT"
exec "$P3D" "${args[@]}"
