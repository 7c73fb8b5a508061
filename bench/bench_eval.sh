#!/usr/bin/env bash
# Benchmark: `p3d-tools eval --protocol bts` vs a straightforward numpy/OpenCV
# implementation of BTS's eval_with_pngs.py on 654 NYU-sized pairs (the golden
# frame repeated, as the NYU Eigen test split has 654 images). Both read the
# same PNGs from disk, in one run on the same machine. Results go to stdout;
# copy them into BENCHMARKS.md.
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/p3d-target}"
TARGET="$CARGO_TARGET_DIR"
BIN="$TARGET/release/p3d-tools"
N="${N:-654}"
OUT=bench/out/nyu$N
VENV=bench/.venv

[ -x "$BIN" ] || cargo build --release
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -c "import numpy, cv2" 2> /dev/null || "$VENV/bin/pip" install -q numpy opencv-python-headless
if [ ! -d "$OUT/gt" ] || [ "$(ls "$OUT/gt" | wc -l)" -ne "$N" ]; then
  rm -rf "$OUT"; mkdir -p "$OUT/gt" "$OUT/pred"
  for i in $(seq 0 $((N - 1))); do
    id=$(printf %05d "$i")
    cp fixtures/eval/nyu/gt/sync_depth_00000.png "$OUT/gt/sync_depth_$id.png"
    cp fixtures/eval/nyu/pred/rgb_00000.png "$OUT/pred/rgb_$id.png"
  done
fi
# Same numbers from both first (the numpy script checks itself against the golden).
"$VENV/bin/python" bench/eval_bts_numpy.py fixtures/eval/nyu/gt fixtures/eval/nyu/pred --check fixtures/eval/expected.json
"$BIN" eval --quiet --dataset nyu --protocol bts --gt "$OUT/gt" --pred "$OUT/pred" --json bench/out/eval_rust.json > /dev/null
"$VENV/bin/python" -c "import json; print('p3d-tools on', '$N', 'pairs:', json.load(open('bench/out/eval_rust.json'))['metrics'])"

echo "machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p')"
# Warm the page cache so both read from memory; unset the OpenBLAS overrides
# for numpy (see the env notes), which this script does not otherwise use.
cat "$OUT"/gt/* "$OUT"/pred/* > /dev/null
run_numpy="env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE $VENV/bin/python bench/eval_bts_numpy.py $OUT/gt $OUT/pred"
run_rust="$BIN eval --quiet --dataset nyu --protocol bts --gt $OUT/gt --pred $OUT/pred"
run_one="$BIN eval --quiet --dataset nyu --protocol bts -j 1 --gt $OUT/gt --pred $OUT/pred"
run_boot="$BIN eval --quiet --dataset nyu --protocol bts --bootstrap 1000 --gt $OUT/gt --pred $OUT/pred"
if command -v hyperfine > /dev/null; then
  hyperfine --warmup 1 --runs "${RUNS:-5}" -N --export-markdown bench/out/eval.md \
    -n numpy-bts "$run_numpy" -n p3d-tools "$run_rust" -n "p3d-tools -j1" "$run_one" \
    -n "p3d-tools --bootstrap 1000" "$run_boot"
  cat bench/out/eval.md
else
  for cmd in "$run_numpy" "$run_rust" "$run_one" "$run_boot"; do
    /usr/bin/time -f "%e s  $cmd" $cmd > /dev/null
  done
fi
# The decode floor (every pair decoded in parallel, nothing scored) and the
# scoring cost per pair, best of 3.
cargo build --release --example eval_floor 2> /dev/null
for _ in 1 2 3; do "$TARGET/release/examples/eval_floor" "$OUT/gt" "$OUT/pred"; done
# One file of each kind decoded on one thread: our reader against the png crate's.
cargo build --release --example png_decode 2> /dev/null
"$TARGET/release/examples/png_decode" fixtures/eval/nyu/gt/sync_depth_00000.png fixtures/eval/nyu/pred/rgb_00000.png
