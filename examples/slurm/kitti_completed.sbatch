#!/bin/bash
# P3Depth's dense KITTI training maps: the NYU toolbox's colorization fill of the 23,157
# annotated frames of BTS's Eigen train list, each written beside its sparse map as
# <drive>/proj_depth/completed/image_0C/<frame>.png (uint16, 1/256 m), where P3Depth's
# KITTI loader reads it.
#
# One array task per shard; each task fills its frames one at a time per core (-j) and
# skips maps that exist, so a resubmitted array (or a task that hit its time limit)
# resumes. Cost (BENCHMARKS.md, "KITTI completion"): about 0.6 s and 0.5 GB of memory per
# frame per core, i.e. about 4 core-hours for the whole list; 32 tasks x 2 cores finish
# in under 10 minutes.
#
#   sbatch --array=0-31 examples/slurm/kitti_completed.sbatch
#
# Environment (override with sbatch --export=ALL,VAR=...):
#   P3D        the p3d-tools binary            (default: p3d-tools on PATH)
#   LIST       BTS's eigen_train_files_with_gt.txt
#   RAW        the KITTI raw tree (the list's RGB paths are relative to it)
#   ANNOTATED  data_depth_annotated (the list's depth paths; the completed maps go here too)
#
#SBATCH --job-name=kitti-completed
#SBATCH --cpus-per-task=2
#SBATCH --mem-per-cpu=1G
#SBATCH --time=00:30:00
#SBATCH --output=kitti-completed-%A_%a.log
set -euo pipefail

P3D=${P3D:-p3d-tools}
LIST=${LIST:-splits/eigen_train_files_with_gt.txt}
RAW=${RAW:-kitti_raw}
ANNOTATED=${ANNOTATED:-data_depth_annotated}
SHARDS=${SLURM_ARRAY_TASK_COUNT:-1}
TASK=${SLURM_ARRAY_TASK_ID:-0}

# Exit status 1 (some frames failed, each listed in the log) fails the task, so that
# `sacct` shows it; a rerun retries only the failed and unfinished frames.
exec "$P3D" inpaint --list "$LIST" --root "$RAW" --depth-root "$ANNOTATED" \
    --out-dir "$ANNOTATED" --out-layout completed --depth-scale 256 \
    -j "${SLURM_CPUS_PER_TASK:-2}" --shard "$TASK/$SHARDS"
