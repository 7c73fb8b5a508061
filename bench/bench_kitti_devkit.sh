#!/usr/bin/env bash
# Benchmark: `p3d-tools eval --protocol kitti-devkit` vs a straightforward numpy/OpenCV
# implementation of the devkit's definitions (bench/eval_kitti_devkit_numpy.py) on 1000
# val_selection_cropped-sized pairs (1216x352: the 4 golden frames with their `holes`
# predictions, 250 times each, so the interpolation has work to do). Both read the same
# PNGs from disk, in one run on the same machine; copy the figures into BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/p3d-target}"
BIN="$CARGO_TARGET_DIR/release/p3d-tools"
N="${N:-1000}"
OUT=bench/out/kitti_devkit$N
VENV=bench/.venv
[ -x "$BIN" ] || cargo build --release
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -c "import numpy, cv2" 2> /dev/null || "$VENV/bin/pip" install -q numpy opencv-python-headless
if [ ! -d "$OUT/gt" ] || [ "$(ls "$OUT/gt" | wc -l)" -ne "$N" ]; then
  rm -rf "$OUT"; mkdir -p "$OUT/gt" "$OUT/pred"
  frames=(fixtures/kitti_devkit/gt/*.png)
  for i in $(seq 0 $((N - 1))); do
    f=${frames[$((i % ${#frames[@]}))]}
    id=$(printf %010d "$i")
    cp "$f" "$OUT/gt/${id}.png"
    cp "fixtures/kitti_devkit/pred_holes/$(basename "$f")" "$OUT/pred/${id}.png"
  done
fi
# Both check themselves first: the numpy script against the golden `holes` case.
"$VENV/bin/python" bench/eval_kitti_devkit_numpy.py fixtures/kitti_devkit/gt fixtures/kitti_devkit/pred_holes \
  --check fixtures/kitti_devkit/expected.json holes
echo "machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p')"
cat "$OUT"/gt/* "$OUT"/pred/* > /dev/null
run_numpy="$VENV/bin/python bench/eval_kitti_devkit_numpy.py $OUT/gt $OUT/pred"
run_rust="$BIN eval --quiet --dataset kitti --protocol kitti-devkit --gt $OUT/gt --pred $OUT/pred"
if command -v hyperfine > /dev/null; then
  hyperfine --warmup 1 --runs "${RUNS:-5}" -N -n numpy-devkit "$run_numpy" -n p3d-tools "$run_rust"
else
  for cmd in "$run_numpy" "$run_rust"; do /usr/bin/time -f "%e s  $cmd" $cmd > /dev/null; done
fi
