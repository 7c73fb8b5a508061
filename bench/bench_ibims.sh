#!/usr/bin/env bash
# Benchmark: `p3d-tools eval --dataset ibims` vs the official "Ibims Evaluation Script v0.9"
# (Koch et al., evaluate_ibims.py + evaluate_ibims_error_metrics.py) on a set the size of the
# iBims-1 test set: 100 images of 480x640 (the 3 golden scenes of fixtures/ibims, in turn, with
# their `noisy` predictions). Both read the same .mat files from disk, in one run on the same
# machine; copy the figures into BENCHMARKS.md.
#
# The official script is not part of this repository: point IBIMS_SCRIPT_DIR at a folder
# holding the two files (a public copy: bulatko/DepthART, mde/capsules/meter/ibims_official/).
# It needs numpy, scipy, scikit-image and scikit-learn (installed into bench/.venv).
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/p3d-target}"
BIN="$CARGO_TARGET_DIR/release/p3d-tools"
N="${N:-100}"
OUT=bench/out/ibims$N
VENV=bench/.venv
SCRIPT_DIR="$(realpath "${IBIMS_SCRIPT_DIR:?set IBIMS_SCRIPT_DIR to the folder of evaluate_ibims.py}")"
[ -x "$BIN" ] || cargo build --release
[ -x "$VENV/bin/python" ] || python3 -m venv "$VENV"
"$VENV/bin/python" -c "import numpy, scipy, skimage, sklearn" 2> /dev/null \
  || "$VENV/bin/pip" install -q numpy scipy scikit-image scikit-learn
if [ ! -f "$OUT/imagelist.txt" ] || [ "$(wc -l < "$OUT/imagelist.txt")" -ne "$N" ]; then
  # The script reads imagelist.txt, NAME.mat and NAME_results.mat from its working folder.
  rm -rf "$OUT"; mkdir -p "$OUT"
  mapfile -t scenes < fixtures/ibims/imagelist.txt
  for i in $(seq 0 $((N - 1))); do
    s=${scenes[$((i % ${#scenes[@]}))]}
    id=$(printf "ibims_%03d" "$i")
    cp "fixtures/ibims/gt/$s.mat" "$OUT/$id.mat"
    cp "fixtures/ibims/pred_noisy/${s}_results.mat" "$OUT/${id}_results.mat"
    echo "$id" >> "$OUT/imagelist.txt"
  done
fi
echo "machine: $(nproc) cores, $(lscpu | sed -n 's/^Model name: *//p')"
cat "$OUT"/* > /dev/null
PY="$PWD/$VENV/bin/python"
run_rust="$BIN eval --quiet --dataset ibims --gt $OUT --pred $OUT"
# Both print their figures once (the golden test checks them bit for bit on the 3 scenes).
(cd "$OUT" && "$PY" "$SCRIPT_DIR/evaluate_ibims.py" | tail -n 14)
$run_rust
if command -v hyperfine > /dev/null; then
  hyperfine --warmup 1 --runs "${RUNS:-5}" -n official-v0.9 "cd $OUT && $PY $SCRIPT_DIR/evaluate_ibims.py" \
    -n p3d-tools "$run_rust"
else
  /usr/bin/time -f "%e s  official script" sh -c "cd $OUT && exec $PY $SCRIPT_DIR/evaluate_ibims.py" > /dev/null
  /usr/bin/time -f "%e s  p3d-tools" $run_rust > /dev/null
fi
