#!/usr/bin/env bash
# Forward-pass benchmark: the candle port (p3d-core) against a PyTorch CPU implementation
# of the same network (bench/p3depth_torch.py), both with 2 threads, on the same
# p3d-testweights-v1 ResNet-101 weights, at 426x560 (NYU eval size) and 352x1216 (KITTI
# benchmark crop). Each measurement runs in its own process so that peak RSS is per run.
#
#   bench/bench_infer.sh    # ITERS=3 WARMUP=1 ROUNDS=2 SIZES="426x560 352x1216" THREADS=2 COLD=3 FIRST=3
#   make bench-infer        # the same
#
# Then the per-stage wall times of one candle forward per size (P3D_PROFILE=1,
# bench/out/profile-<size>.txt), and the cold start: COLD rounds of one-image processes,
# alternating, time to the first depth map (wall of the whole process) for
#   p3d-tools infer --dataset nyu  on a 480x640 PNG (426x560 network input) with the
#     test weights as .safetensors, as a Lightning-style .ckpt and as a training .ckpt
#     that also holds the Adam state (ckpt+adam, 3x the file), with the prepared
#     weights mapped (written once before the rounds, timed as candle-write) and with
#     --prepared-cache off, and
#   bench/p3depth_torch.py first   (import torch, load the same file, one 426x560 forward).
# Each infer run reports its phases (--timings), so what a run spends around its forward
# (the whole process's wall minus the forward's) is measured inside each run, apart from
# the forward's own run-to-run spread. And per round and format FIRST more processes run the
# forward four times (--repeat 4): the first forward against the later ones of the same
# process, in wall seconds and in system seconds (the page faults of first touching the
# activations and the mapped weights). One-image overhead = around + (first - later); and,
# directly, each one-image run (after each --repeat run) against the later forwards of the
# process just before it.
#
# EVICT=1 drops the checkpoint (and the prepared files) from the page cache before each
# cold-start run (posix_fadvise DONTNEED), for the first run after a download or a reboot;
# SIZES="" skips the forward benchmark; FORMATS (default "safetensors ckpt ckpt+adam") picks
# the checkpoints of the cold start, e.g. SIZES="" FORMATS=safetensors COLD=4 FIRST=8 for many
# one-image processes of the format with the tightest goal.
#
# The two implementations alternate for ROUNDS rounds; the summary takes, per size and
# implementation, the fastest single forward (min) and the median of the per-round medians,
# since other work on a shared 2-core machine inflates individual runs.
#
# Results: one JSON object per run in bench/out/infer.jsonl, and a summary table.
#
# Recorded (2026-12-15, session 17, this project's 2-core x86_64 machine with AMX, quiet: load
# average 1.2-1.9, ROUNDS=3; candle = p3d-core with Winograd F(2x2,3x3) and its matrix
# products on AMX (bf16x3), candle-f32 = the same with P3D_AMX=off, unfolded BatchNorm;
# torch = 2.15.0 from PyPI on the CPU; min / median wall):
#   426x560   candle 1.09 / 1.15 s (CPU 1.97 s, 901 MiB)   candle-f32 1.27 / 1.37 s
#             torch  1.61 / 1.66 s (CPU 3.23 s, 1307 MiB)  -> 1.47x / 1.45x
#   352x1216  candle 1.91 / 1.97 s (CPU 3.56 s, 1018 MiB)  candle-f32 2.18 / 2.23 s
#             torch  2.86 / 2.95 s (CPU 5.81 s, 1599 MiB)  -> 1.50x / 1.50x
#   cold start, median of 3: infer 1.63 s (.safetensors), 1.59 s (.ckpt); torch script 4.23 / 3.85 s
# Session 18, a slower and noisier VM of the same kind (run C, 9f44632, all built on pool
# threads; f5ce8cc builds the encoder on the caller: lower peak, .ckpt ~0.3 s slower; min / median):
#   426x560   candle 2.54 / 2.83 s (932-950 MiB)   torch 2.63 / 3.02 s  -> 1.04x / 1.07x
#   352x1216  candle 3.62 / 3.90 s (1068-1123 MiB) torch 5.44 / 6.20 s  -> 1.50x / 1.59x
#   cold start, median of 3: infer 3.06 s (.safetensors), 3.40 s (.ckpt); torch 8.75 / 6.97 s
#   (runs A and B of the same session: 1.14-1.33x at 426x560, 1.24-1.52x at 352x1216)
# Session 19, the same VM, after the AVX-512 transforms, the streamed 1/2-resolution inputs,
# AMX im2col for the bottleneck, stride-2 and layer3/layer4 layers (cedda47; min / median):
#   426x560   candle 1.10 / 1.14 s (733-736 MiB)   torch 1.84 / 1.91 s (1290-1302 MiB) -> 1.67x / 1.67x
#   352x1216  candle 1.84 / 1.90 s (793-800 MiB)   torch 3.34 / 3.44 s (1535-1568 MiB) -> 1.81x / 1.81x
#   cold start, median of 3: infer 1.29 s (.safetensors), 1.35 s (.ckpt) with the prepared
#   weights mapped; 1.51 / 1.52 s with --prepared-cache off; torch 4.47 / 4.19 s
# Session 20, an AVX2-only AMD EPYC VM (no AVX-512, no AMX: float32 products; 9bf7f01):
#   426x560   candle-f32 7.13 / 8.16 s (647-655 MiB)   torch 10.84 / 12.04 s (1277-1293 MiB) -> 1.52x / 1.48x
#   352x1216  candle-f32 13.09 / 14.02 s (732-742 MiB) torch 20.31 / 21.02 s (1557-1585 MiB) -> 1.55x / 1.50x
#   cold start, median: infer 9.14 s (.safetensors), 9.52 s (.ckpt); torch 20.50 / 19.97 s
# Session 21, the same VM (0a948a1; run 1 SIZES=426x560 COLD=3, run 2 EVICT=1 COLD=2):
#   426x560   candle-f32 8.08 / 8.53 s, 8.00 / 8.33 s   torch 10.79 / 12.42 s, 10.38 / 11.79 s -> 1.34x / 1.46x, 1.30x / 1.42x
#   352x1216  candle-f32 12.78 / 13.70 s                torch 19.81 / 21.75 s -> 1.55x / 1.59x
#   cold start, median: infer 8.72 s (.safetensors), 9.78 s (.ckpt), 9.00 s (.ckpt+adam); torch 21.27 / 21.93 / 20.48 s
# Session 22, the same VM, Winograd F(4x4,3x3) for the decoder's 1/4-resolution FFMs and the
# heads' first convolutions (bb6d6f0; ROUNDS=2 COLD=3):
#   426x560   candle-f32 6.70 / 6.89 s (720-733 MiB)   torch 10.53 / 11.48 s (1294 MiB) -> 1.57x / 1.67x
#   352x1216  candle-f32 9.98 / 11.43 s (797-818 MiB)  torch 18.19 / 20.33 s (1518-1563 MiB) -> 1.82x / 1.78x
#   cold start, median: infer 8.39 s (.safetensors), 7.90 s (.ckpt), 7.68 s (.ckpt+adam); torch 20.34 / 20.80 / 20.72 s
#   run 2 (b47dae7, ROUNDS=3 COLD=2): 426x560 5.65 / 6.14 s against 9.21 / 10.64 s -> 1.63x / 1.73x;
#   352x1216 8.47 / 9.23 s against 16.24 / 18.24 s -> 1.92x / 1.98x; cold start 6.88 / 7.44 / 6.02 s, torch 18.73 / 17.42 / 18.34 s
# Session 23, the same VM, float32 1x1 and bottleneck weights mapped from the prepared file,
# the cold start measured inside each run (b9fd648; ROUNDS=3 COLD=3):
#   426x560   candle-f32 4.47 / 5.08 s (721-726 MiB)   torch 7.80 / 9.52 s (1283-1313 MiB) -> 1.74x / 1.87x
#   352x1216  candle-f32 6.57 / 8.79 s (830-833 MiB)   torch 13.61 / 14.75 s (1519-1565 MiB) -> 2.07x / 1.68x
#   cold start, median: infer 4.77 s (.safetensors), 5.41 s (.ckpt), 5.08 s (.ckpt+adam); torch 15.54 / 15.03 / 15.85 s;
#   around the forward 0.086 / 0.151 / 0.161 s, first forward's extra system time 0.08-0.12 s
# Session 24, the same VM and code, cold start only (SIZES="" FORMATS=safetensors COLD=4 FIRST=8;
# FORMATS="ckpt ckpt+adam" COLD=3 FIRST=6 and COLD=2 FIRST=8): one-image overhead by wall
# (around the forward + first - later forwards, medians) .safetensors +0.09 s (interval to
# +0.29 s; to +0.21 s with 22 more processes), .ckpt +0.29 s (to +0.51), .ckpt+adam +0.58 s
# (to +0.77), noisy; a quiet run (COLD=2 FIRST=6) .ckpt +0.14 s (to +0.25), .ckpt+adam +0.15 s
# (to +0.36). On 1faaadf, forward ROUNDS=2 COLD=0: 426x560 3.69 / 4.71 s against 6.96 / 7.33 s
# (1.88x / 1.56x), 352x1216 6.36 / 6.42 s against 12.45 / 13.02 s (1.96x / 2.03x); then, one-image
# runs paired with the --repeat run before them (FORMATS=safetensors COLD=2 FIRST=6): +0.139 s
# (interval to +0.26 s), infer 4.24 s to the first depth (median), torch 12.07 s
# BENCHMARKS.md, section "P3Depth forward", has the tables and the earlier runs.
set -euo pipefail
cd "$(dirname "$0")/.."

ITERS="${ITERS:-3}"
WARMUP="${WARMUP:-1}"
THREADS="${THREADS:-2}"
SIZES="${SIZES-426x560 352x1216}"
ROUNDS="${ROUNDS:-2}"
TORCH_VERSION="${TORCH_VERSION:-2.15.0}"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-/var/tmp/p3d-target}"
OUT=bench/out
mkdir -p "$OUT"

PY=bench/.venv/bin/python
if ! "$PY" -c "import torch" 2>/dev/null; then
    echo "installing torch $TORCH_VERSION (CPU use) into bench/.venv ..." >&2
    python3 -m venv bench/.venv
    bench/.venv/bin/pip install --quiet "torch==$TORCH_VERSION" numpy
fi

cargo build --release -p p3d-core --example bench_infer >&2
cargo build --release --bin p3d-tools >&2
BIN="$CARGO_TARGET_DIR/release/examples/bench_infer"
TOOLS="$CARGO_TARGET_DIR/release/p3d-tools"
WEIGHTS="$OUT/testweights-r101.safetensors"
CKPT="$OUT/testweights-r101.ckpt"
# A training checkpoint as the official trainer saves it (Adam state included). Its stem
# has 21 characters, the case the zip crate's offset detection got wrong (weights.rs).
CKPT_ADAM="$OUT/testweights-r101-adam.ckpt"
[ -f "$WEIGHTS" ] || "$BIN" --write-weights "$WEIGHTS"
[ -f "$CKPT" ] || "$PY" bench/p3depth_torch.py write-ckpt "$WEIGHTS" "$CKPT"
[ -f "$CKPT_ADAM" ] || "$PY" bench/p3depth_torch.py write-ckpt "$WEIGHTS" "$CKPT_ADAM" --optimizer adam
COLD="${COLD:-3}"
FORMATS="${FORMATS:-safetensors ckpt ckpt+adam}"
CHECKPOINTS=""
for f in $FORMATS; do
    case "$f" in
        safetensors) CHECKPOINTS="$CHECKPOINTS $WEIGHTS" ;;
        ckpt) CHECKPOINTS="$CHECKPOINTS $CKPT" ;;
        ckpt+adam) CHECKPOINTS="$CHECKPOINTS $CKPT_ADAM" ;;
        *) echo "FORMATS: safetensors, ckpt or ckpt+adam, got $f" >&2; exit 2 ;;
    esac
done
FIRST="${FIRST:-3}"
EVICT="${EVICT:-0}"

echo "== PyTorch implementation vs golden (fixtures/model/p3depth_forward.safetensors)" >&2
"$PY" bench/p3depth_torch.py check "$WEIGHTS" fixtures/model/p3depth_forward.safetensors >&2

export RAYON_NUM_THREADS="$THREADS" OMP_NUM_THREADS="$THREADS" MKL_NUM_THREADS="$THREADS"
RES="$OUT/infer.jsonl"
: > "$RES"
echo "== load average before: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
for round in $(seq "$ROUNDS"); do
    for size in $SIZES; do
        first=$("$BIN" --weights "$WEIGHTS" --size "$size" --iters "$ITERS" --warmup "$WARMUP")
        echo "$first" | tee -a "$RES"
        # The float32 matrix products of the same binary, where the CPU has AMX (without
        # AMX the run above was that already: "candle-f32").
        case "$first" in *'"impl":"candle"'*)
            P3D_AMX=off "$BIN" --weights "$WEIGHTS" --size "$size" --iters "$ITERS" --warmup "$WARMUP" \
                | tee -a "$RES" ;;
        esac
        "$PY" bench/p3depth_torch.py bench "$WEIGHTS" --size "$size" --iters "$ITERS" \
            --warmup "$WARMUP" --threads "$THREADS" | tee -a "$RES"
    done
done
echo "== load average after: $(cut -d' ' -f1-3 /proc/loadavg)" >&2

for size in $SIZES; do
    P3D_PROFILE=1 "$BIN" --weights "$WEIGHTS" --size "$size" --iters 1 --warmup 1 \
        2> "$OUT/profile-$size.txt" > /dev/null
    echo "== per-stage wall seconds, one forward at $size (bench/out/profile-$size.txt)" >&2
    cat "$OUT/profile-$size.txt" >&2
done

COLDRES="$OUT/coldstart.tsv"
: > "$COLDRES"
PNG=fixtures/inpaint/nyu/rgb_00000.png
# Prepared weights (src/prepared.rs): the first run on a checkpoint writes them
# (candle-write), later runs map them (candle); candle-nocache is --prepared-cache off.
PREP="$OUT/prepared"
rm -rf "$PREP"
evict() { # files...: out of the page cache, when EVICT=1
    [ "$EVICT" = 1 ] || return 0
    python3 -c 'import os, sys
for p in sys.argv[1:]:
    fd = os.open(p, os.O_RDONLY); os.posix_fadvise(fd, 0, 0, os.POSIX_FADV_DONTNEED); os.close(fd)' "$@"
}
label() { case "$1" in *-adam.ckpt) echo ckpt+adam ;; *) echo "${1##*.}" ;; esac; }
infer_once() { # impl weights cache-arg [repeat]
    evict "$2" $(find "$PREP" -type f 2> /dev/null)
    /usr/bin/time -f "%e %U %S %M" -o "$OUT/time.txt" "$TOOLS" infer --checkpoint "$2" \
        --input "$PNG" --out "$OUT/cold.npy" --dataset nyu --overwrite --quiet --prepared-cache "$3" \
        --timings --repeat "${4:-1}" > /dev/null 2> "$OUT/timings.json"
    printf '%s\t%s\t%s\t%s\n' "$1" "$(label "$2")" "$(cat "$OUT/time.txt")" "$(tail -n 1 "$OUT/timings.json")" >> "$COLDRES"
}
echo "== cold start (EVICT=$EVICT), load average before: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
for w in $CHECKPOINTS; do
    # One cache folder per checkpoint: a folder keeps the two most recently used files.
    infer_once candle-write "$w" "$PREP/$(label "$w")"
done
for round in $(seq "$COLD"); do
    for w in $CHECKPOINTS; do
        # Each one-image run right after a --repeat run: its whole wall against the later
        # forwards of the process just before it (the VM's slow and fast spells last
        # minutes, so neighbours are compared; the summary pairs them).
        for _ in $(seq "$FIRST"); do
            infer_once candle-repeat "$w" "$PREP/$(label "$w")" 4
            infer_once candle "$w" "$PREP/$(label "$w")"
        done
        infer_once candle-nocache "$w" off
        evict "$w"
        /usr/bin/time -f "%e %U %S %M" -o "$OUT/time.txt" "$PY" bench/p3depth_torch.py first "$w" \
            --size 426x560 --threads "$THREADS" > "$OUT/first.json"
        printf 'torch\t%s\t%s\t%s\n' "$(label "$w")" "$(cat "$OUT/time.txt")" "$(cat "$OUT/first.json")" >> "$COLDRES"
    done
done
echo "== cold start, load average after: $(cut -d' ' -f1-3 /proc/loadavg)" >&2
rm -rf "$PREP" # 1.2 GB

python3 bench/summary_coldstart.py "$COLDRES"


python3 - "$RES" <<'EOF'
import json, statistics, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
by = {}
for r in rows:
    impl = r["impl"] if r["impl"].startswith("candle") else "torch"
    by.setdefault(r["size"], {}).setdefault(impl, []).append(r)
print(f"{'size':<10} {'impl':<10} {'min s':>7} {'median s':>9} {'CPU s':>7} {'peak RSS MiB':>13}")
for size, d in by.items():
    stats = {}
    for impl, rs in sorted(d.items()):
        mn = min(r["min_s"] for r in rs)
        med = statistics.median(r["median_s"] for r in rs)
        rss = max(r["peak_rss_mib"] for r in rs)
        cpu = min(r.get("cpu_s", float("nan")) for r in rs)
        stats[impl] = (mn, med)
        print(f"{size:<10} {impl:<10} {mn:>7.2f} {med:>9.2f} {cpu:>7.2f} {rss:>13.0f}")
    for impl in ("candle", "candle-f32"):
        if impl in stats and "torch" in stats:
            print(f"{size:<10} speed-up of {impl} over torch: min {stats['torch'][0] / stats[impl][0]:.2f}x, "
                  f"median {stats['torch'][1] / stats[impl][1]:.2f}x")
print("(wall seconds per forward; CPU s = user+system seconds per forward, lowest round;"
      " peak RSS during the forwards, weights included)")
EOF
