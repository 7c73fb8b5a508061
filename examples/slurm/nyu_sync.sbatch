#!/bin/bash
# BTS's NYU Depth v2 `sync` training set (and, with COMPLETED set, P3Depth's dense
# maps) made from the raw dumps by a Slurm array: task I of N owns every N-th scene
# of the list, so no two tasks write the same folder.
#
#   RAW=/data/nyu_raw SCENES=train_scenes.txt OUT=/data/nyu/sync \
#     COMPLETED=/data/nyu/train_completed sbatch examples/slurm/nyu_sync.sbatch
#
# RAW is a folder of scene folders or of the official .zip archives (read in
# place). Every task rewrites the list files from the frames present, and a
# rerun skips what exists; one last run after the array (all frames skipped)
# leaves the final lists, e.g.
#   sbatch --dependency=afterany:<array job id> --wrap "p3d-tools nyu sync --raw ... --out ..."
# Without COMPLETED a frame takes about 25 ms of one core (BENCHMARKS.md), so a
# scene's ~85 frames take seconds; the fill adds ~0.3 s a frame-core.
#SBATCH --job-name=nyu-sync
#SBATCH --array=0-15
#SBATCH --cpus-per-task=4
#SBATCH --mem=8G
#SBATCH --time=02:00:00
#SBATCH --output=nyu-sync-%A_%a.log
set -euo pipefail
: "${RAW:?set RAW to the raw set (scene folders or .zip archives)}"
: "${OUT:?set OUT to the output folder}"
P3D=${P3D:-p3d-tools}
N=${SLURM_ARRAY_TASK_COUNT:?run with sbatch --array}
args=(nyu sync --raw "$RAW" --out "$OUT" --shard "${SLURM_ARRAY_TASK_ID}/${N}"
      -j "${SLURM_CPUS_PER_TASK:-1}" --quiet)
[ -n "${SCENES:-}" ] && args+=(--scenes "$SCENES")
[ -n "${COMPLETED:-}" ] && args+=(--completed "$COMPLETED")
[ -n "${RGB_FORMAT:-}" ] && args+=(--rgb-format "$RGB_FORMAT")
exec "$P3D" "${args[@]}"
