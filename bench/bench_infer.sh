#!/usr/bin/env bash
# Forward-pass benchmark: the candle port (p3d-core) against a PyTorch CPU implementation
# of the same network (bench/p3depth_torch.py), both with 2 threads, on the same
# p3d-testweights-v1 ResNet-101 weights, at 426x560 (NYU eval size) and 352x1216 (KITTI
# benchmark crop). Each measurement runs in its own process so that peak RSS is per run.
#
#   bench/bench_infer.sh    # ITERS=3 WARMUP=1 ROUNDS=2 SIZES="426x560 352x1216" THREADS=2
#
# The two implementations alternate for ROUNDS rounds; the summary takes, per size and
# implementation, the fastest single forward (min) and the median of the per-round medians,
# since other work on a shared 2-core machine inflates individual runs.
#
# Results: one JSON object per run in bench/out/infer.jsonl, and a summary table.
#
# Recorded (2026-12-13, this project's 2-core x86_64 AVX-512 machine, shared with other
# builds, load average ~2-3; best of 2 rounds x 3 forwards; candle = p3d-core with the
# default unfolded BatchNorm, torch = 2.15.0 CPU):
#   426x560   candle 3.25 s (CPU 5.0 s, peak RSS 732 MiB)  torch 2.07 s (CPU 4.2 s, 1291 MiB)
#   352x1216  candle 5.24 s (CPU 9.1 s, peak RSS 1097 MiB) torch 3.78 s (CPU 7.5 s, 1591 MiB)
#   ratio candle/torch: wall 1.57 / 1.38, CPU time 1.21 / 1.21, peak RSS 0.57 / 0.69
set -euo pipefail
cd "$(dirname "$0")/.."

ITERS="${ITERS:-3}"
WARMUP="${WARMUP:-1}"
THREADS="${THREADS:-2}"
SIZES="${SIZES:-426x560 352x1216}"
ROUNDS="${ROUNDS:-2}"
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
for round in $(seq "$ROUNDS"); do
    for size in $SIZES; do
        "$BIN" --weights "$WEIGHTS" --size "$size" --iters "$ITERS" --warmup "$WARMUP" | tee -a "$RES"
        "$PY" bench/p3depth_torch.py bench "$WEIGHTS" --size "$size" --iters "$ITERS" \
            --warmup "$WARMUP" --threads "$THREADS" | tee -a "$RES"
    done
done
echo "== load average after: $(cut -d' ' -f1-3 /proc/loadavg)" >&2

python3 - "$RES" <<'EOF'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
by = {}
for r in rows:
    impl = "candle" if r["impl"] == "candle" else "torch"
    by.setdefault(r["size"], {}).setdefault(impl, []).append(r)
print(f"{'size':<10} {'impl':<7} {'min s':>7} {'median s':>9} {'CPU s':>7} {'peak RSS MiB':>13}")
for size, d in by.items():
    stats = {}
    for impl, rs in sorted(d.items()):
        mn = min(r["min_s"] for r in rs)
        med = statistics.median(r["median_s"] for r in rs)
        rss = max(r["peak_rss_mib"] for r in rs)
        cpu = min(r.get("cpu_s", float("nan")) for r in rs)
        stats[impl] = (mn, med)
        print(f"{size:<10} {impl:<7} {mn:>7.2f} {med:>9.2f} {cpu:>7.2f} {rss:>13.0f}")
    if len(stats) == 2:
        print(f"{size:<10} ratio candle/torch: min {stats['candle'][0] / stats['torch'][0]:.2f}, "
              f"median {stats['candle'][1] / stats['torch'][1]:.2f}")
print("(wall seconds per forward; CPU s = user+system seconds per forward, lowest round;"
      " peak RSS during the forwards, weights included)")
EOF
