#!/usr/bin/env bash
# The colorization fill at KITTI size (BENCHMARKS.md, "KITTI completion"): the scipy port
# (bench/fill_depth_colorization.py, spsolve) against `p3d-tools inpaint` on the golden
# 375x1242 KITTI frame (fixtures/kitti_completion), in the same run, with the peak memory
# of each (GNU time's maximum resident set size), and `inpaint --list` over BATCH copies
# of the frame at -j 1 and -j 2 (per-frame cost in a batch, as the 23,157-frame job runs).
#
# Usage: bench/bench_inpaint_kitti.sh [BATCH]   (default 16)
# Environment: PYTHON (numpy + scipy + pillow; default bench/.venv/bin/python, created if
# missing), P3D (default $CARGO_TARGET_DIR/release/p3d-tools, built if missing).
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
batch="${1:-16}"
venv="$root/bench/.venv"
PYTHON="${PYTHON:-$venv/bin/python}"
if ! "$PYTHON" -c 'import numpy, scipy, PIL' 2>/dev/null; then
    python3 -m venv "$venv" && "$venv/bin/pip" install --quiet numpy scipy pillow
    PYTHON="$venv/bin/python"
fi
P3D="${P3D:-${CARGO_TARGET_DIR:-$root/target}/release/p3d-tools}"
[[ -x "$P3D" ]] || cargo build --release --quiet
fx="$root/fixtures/kitti_completion"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
peak() { sed -n 's/^\s*Maximum resident set size (kbytes): //p' "$1"; }
wall() { sed -n 's/^\s*Elapsed (wall clock) time (h:mm:ss or m:ss): //p' "$1"; }

echo "== machine"
echo "cpu: $(lscpu | sed -n 's/^Model name: *//p' | head -1)   cores: $(nproc)   load: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "python: $("$PYTHON" -c 'import sys, numpy, scipy; print(sys.version.split()[0], "numpy", numpy.__version__, "scipy", scipy.__version__)')"

echo "== scipy port, one frame"
/usr/bin/time -v "$PYTHON" bench/fill_depth_colorization.py "$fx/rgb_0000000005.png" "$fx/depth_0000000005.png" \
    --depth-scale 256 --expect "$fx/filled_0000000005.npy" 2> "$out/py.time" | tee "$out/py.json"
echo "peak RSS $(peak "$out/py.time") kB, wall $(wall "$out/py.time")"

echo "== p3d-tools inpaint, one frame (process wall, $(nproc) threads)"
for i in 1 2 3; do
    /usr/bin/time -v "$P3D" inpaint --rgb "$fx/rgb_0000000005.png" --depth "$fx/depth_0000000005.png" \
        --out "$out/one_$i.png" --depth-scale 256 2> "$out/one_$i.time"
    echo "run $i: wall $(wall "$out/one_$i.time"), peak RSS $(peak "$out/one_$i.time") kB"
done

echo "== p3d-tools inpaint --list, $batch copies of the frame"
mkdir -p "$out/tree/raw" "$out/tree/ann"
: > "$out/list.txt"
for k in $(seq 1 "$batch"); do
    d="drive_$k/proj_depth/groundtruth/image_02"
    mkdir -p "$out/tree/raw/drive_$k" "$out/tree/ann/$d"
    ln -s "$fx/rgb_0000000005.png" "$out/tree/raw/drive_$k/0000000005.png"
    ln -s "$fx/depth_0000000005.png" "$out/tree/ann/$d/0000000005.png"
    echo "drive_$k/0000000005.png $d/0000000005.png 721.5377" >> "$out/list.txt"
done
for j in 1 2; do
    rm -rf "$out/tree/ann"/drive_*/proj_depth/completed
    /usr/bin/time -v "$P3D" inpaint --quiet --list "$out/list.txt" --root "$out/tree/raw" \
        --depth-root "$out/tree/ann" --out-dir "$out/tree/ann" --out-layout completed \
        --depth-scale 256 -j "$j" 2> "$out/batch_$j.time"
    echo "-j $j: wall $(wall "$out/batch_$j.time") for $batch frames, peak RSS $(peak "$out/batch_$j.time") kB"
done

echo "== summary"
"$PYTHON" - "$out" "$batch" <<'PY'
import json, re, sys, os
d, batch = sys.argv[1], int(sys.argv[2])
def secs(f):
    t = re.search(r"Elapsed \(wall clock\) time \(h:mm:ss or m:ss\): (\S+)", open(os.path.join(d, f)).read()).group(1)
    parts = [float(p) for p in t.split(":")]
    return sum(p * 60 ** (len(parts) - 1 - i) for i, p in enumerate(parts))
def rss(f):
    return int(re.search(r"Maximum resident set size \(kbytes\): (\d+)", open(os.path.join(d, f)).read()).group(1)) / 1024
py = json.loads(open(os.path.join(d, "py.json")).read().strip().splitlines()[-1])
one = min(secs(f"one_{i}.time") for i in (1, 2, 3))
b1, b2 = secs("batch_1.time") / batch, secs("batch_2.time") / batch
print(f"scipy port: solve {py['solve_s']:.2f} s, whole fill {py['total_s']:.2f} s, process {secs('py.time'):.2f} s, peak {rss('py.time'):.0f} MiB, max|diff| {py['max_abs_diff_m']:.2e} m")
print(f"inpaint one frame (process, best of 3): {one:.3f} s, peak {rss('one_1.time'):.0f} MiB -> {secs('py.time') / one:.1f}x the scipy process, {py['total_s'] / one:.1f}x its fill alone")
print(f"inpaint --list -j 1: {b1:.3f} s/frame, peak {rss('batch_1.time'):.0f} MiB; -j 2: {b2:.3f} s/frame, peak {rss('batch_2.time'):.0f} MiB")
core_s = b1  # one core per frame
print(f"23157 frames: {23157 * core_s / 3600:.1f} core-hours at -j 1 ({23157 * 2 * b2 / 3600:.1f} core-hours at -j 2 on 2 cores)")
PY
