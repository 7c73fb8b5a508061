#!/usr/bin/env bash
# Forward-pass benchmark: the candle port (p3d-core) against a PyTorch CPU implementation
# of the same network (bench/p3depth_torch.py), both with 2 threads, on the same
# p3d-testweights-v1 ResNet-101 weights, at 426x560 (NYU eval size) and 352x1216 (KITTI
# benchmark crop). Each measurement runs in its own process so that peak RSS is per run.
#
#   bench/bench_infer.sh            # ITERS=3 WARMUP=1 SIZES="426x560 352x1216" THREADS=2
#
# Results: one JSON object per run in bench/out/infer.jsonl, and a summary table.
set -euo pipefail
cd "$(dirname "$0")/.."

ITERS="${ITERS:-3}"
WARMUP="${WARMUP:-1}"
THREADS="${THREADS:-2}"
SIZES="${SIZES:-426x560 352x1216}"
TORCH_VERSION="${TORCH_VERSION:-2.15.0}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-target}"
OUT=bench/out
mkdir -p "$OUT"

PY=bench/.venv/bin/python
if ! "$PY" -c "import torch" 2>/dev/null; then
    echo "installing torch $TORCH_VERSION (CPU use) into bench/.venv ..." >&2
    python3 -m venv bench/.venv
    bench/.venv/bin/pip install --quiet "torch==$TORCH_VERSION" numpy
fi

cargo build --release -p p3d-core --example bench_infer >&2
BIN="$CARGO_TARGET_DIR/release/examples/bench_infer"
WEIGHTS="$OUT/testweights-r101.safetensors"
[ -f "$WEIGHTS" ] || "$BIN" --write-weights "$WEIGHTS"

echo "== PyTorch implementation vs golden (fixtures/model/p3depth_forward.safetensors)" >&2
"$PY" bench/p3depth_torch.py check "$WEIGHTS" fixtures/model/p3depth_forward.safetensors >&2

export RAYON_NUM_THREADS="$THREADS" OMP_NUM_THREADS="$THREADS" MKL_NUM_THREADS="$THREADS"
RES="$OUT/infer.jsonl"
: > "$RES"
echo "== load average before: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
for size in $SIZES; do
    "$BIN" --weights "$WEIGHTS" --size "$size" --iters "$ITERS" --warmup "$WARMUP" | tee -a "$RES"
    "$PY" bench/p3depth_torch.py bench "$WEIGHTS" --size "$size" --iters "$ITERS" \
        --warmup "$WARMUP" --threads "$THREADS" | tee -a "$RES"
done
echo "== load average after: $(cut -d' ' -f1-3 /proc/loadavg)" >&2

python3 - "$RES" <<'EOF'
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
by = {}
for r in rows:
    by.setdefault(r["size"], {})["candle" if r["impl"] == "candle" else "torch"] = r
print(f"{'size':<10} {'candle s':>9} {'torch s':>9} {'ratio':>6} {'candle MiB':>11} {'torch MiB':>10}")
for size, d in by.items():
    c, t = d.get("candle"), d.get("torch")
    if not (c and t):
        continue
    print(f"{size:<10} {c['median_s']:>9.2f} {t['median_s']:>9.2f} {c['median_s'] / t['median_s']:>6.2f} "
          f"{c['peak_rss_mib']:>11.0f} {t['peak_rss_mib']:>10.0f}")
print("(median seconds per forward; ratio = candle/torch; peak RSS during the forwards,"
      " weights included)")
EOF
