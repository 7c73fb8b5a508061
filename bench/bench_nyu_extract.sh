#!/usr/bin/env bash
# Benchmark: `p3d-tools nyu extract` (default --layout bts, both splits) on the
# golden 6-frame file and on a synthetic N-frame file with the real layout
# (bench/make_labeled_mat.py, h5py). Prints wall time, frames/s and peak RSS
# (/usr/bin/time -v); copy them into BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
TARGET="${CARGO_TARGET_DIR:-/var/tmp/p3d-target}"
BIN="$TARGET/release/p3d-tools"
N="${N:-100}"
VENV=bench/.venv
OUT=bench/out/nyu_extract

[ -x "$BIN" ] || cargo build --release
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -c "import numpy, h5py" 2> /dev/null || "$VENV/bin/pip" install -q numpy h5py
mkdir -p "$OUT"
MAT="$OUT/labeled_$N.mat"
[ -f "$MAT" ] || "$VENV/bin/python" bench/make_labeled_mat.py "$MAT" "$N"

run() { # name file frames [flags...]
  local name=$1 mat=$2 frames=$3; shift 3
  rm -rf "$OUT/tree_$name"
  /usr/bin/time -v "$BIN" nyu extract "$mat" --out "$OUT/tree_$name" --quiet "$@" 2> "$OUT/time_$name.txt" || true
  local wall rss
  wall=$(grep 'Elapsed (wall clock)' "$OUT/time_$name.txt" | awk '{print $NF}' | awk -F: '{ if (NF == 3) print $1*3600 + $2*60 + $3; else print $1*60 + $2 }')
  rss=$(grep 'Maximum resident set size' "$OUT/time_$name.txt" | awk '{print $NF}')
  awk -v n="$name" -v f="$frames" -v w="$wall" -v r="$rss" \
    'BEGIN { printf "%-22s %5d frames  %7.2f s  %6.1f frames/s  peak RSS %6.1f MiB\n", n, f, w, f / w, r / 1024 }'
}
run golden6 fixtures/nyu_extract/nyu_depth_v2_labeled_6frames.mat 6
run "synthetic$N" "$MAT" "$N"
run "synthetic$N-j1" "$MAT" "$N" -j 1
run "synthetic$N-png" "$MAT" "$N" --rgb png
