#!/usr/bin/env bash
# Benchmark of the NYU colorization fill: the faithful numpy/scipy port
# (bench/fill_depth_colorization.py, scipy.sparse + spsolve, i.e. SuperLU) against the
# Rust multifrontal solver (examples/inpaint_bench.rs), on the two 640x480 golden frames
# in fixtures/inpaint. Both check their output against the golden answers.
#
# Usage: bench/bench_inpaint.sh [--faer] [--repeat N] [--batch N]
#   --faer      also time faer's general sparse LU on the same system
#   --repeat N  Rust steady-state repetitions (default 7)
#   --batch N   frames in the Rust batch run (default 8)
# Environment: PYTHON (default bench/.venv/bin/python, created with numpy+scipy+pillow
# if missing), CARGO_TARGET_DIR (default: cargo's), PY_REPEAT (python repetitions, 1),
# INPAINT_BENCH_BIN (use this inpaint_bench binary instead of building it).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"

rust_args=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --faer) rust_args+=(--faer); shift ;;
        --repeat|--batch) rust_args+=("$1" "$2"); shift 2 ;;
        *) echo "unknown argument: $1" >&2; exit 2 ;;
    esac
done

venv="$root/bench/.venv"
PYTHON="${PYTHON:-$venv/bin/python}"
if ! "$PYTHON" -c 'import numpy, scipy, PIL' 2>/dev/null; then
    echo "== setting up $venv (numpy, scipy, pillow)" >&2
    python3 -m venv "$venv"
    "$venv/bin/pip" install --quiet numpy scipy pillow
    PYTHON="$venv/bin/python"
fi

echo "== machine"
echo "cpu: $(lscpu | sed -n 's/^Model name: *//p' | head -1)"
echo "cores: $(nproc)   load: $(cut -d' ' -f1-3 /proc/loadavg)"
echo "python: $("$PYTHON" -c 'import sys, numpy, scipy; print(sys.version.split()[0], "numpy", numpy.__version__, "scipy", scipy.__version__)')"

fx="$root/fixtures/inpaint"
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT

echo "== python/scipy port (assembly in a Python loop, as the MATLAB code; solve = spsolve)"
"$PYTHON" bench/fill_depth_colorization.py "$fx/synthetic/rgb.png" "$fx/synthetic/depth_in_mm.png" \
    --expect "$fx/synthetic/depth_out_m.npy" --repeat "${PY_REPEAT:-1}" | tee "$out/py_synthetic.json"
"$PYTHON" bench/fill_depth_colorization.py "$fx/nyu/rgb_00000.png" "$fx/nyu/raw_depth_00000.png" \
    --expect "$fx/nyu/filled_00000.npy" --repeat "${PY_REPEAT:-1}" | tee "$out/py_nyu.json"

echo "== rust (p3d_tools::inpaint, $(nproc) threads)"
bin="${INPAINT_BENCH_BIN:-}"
if [[ -z "$bin" ]]; then
    cargo build --release --quiet --example inpaint_bench
    bin="${CARGO_TARGET_DIR:-$root/target}/release/examples/inpaint_bench"
fi
"$bin" "${rust_args[@]}" "$fx" | tee "$out/rust.txt"

echo "== summary"
"$PYTHON" - "$out" <<'EOF'
import json, sys, os
d = sys.argv[1]
py = [json.load(open(os.path.join(d, f))) for f in ("py_synthetic.json", "py_nyu.json")]
rust = json.loads([l for l in open(os.path.join(d, "rust.txt")) if l.startswith("{")][-1])
solve = sum(p["solve_s"] for p in py) / len(py)
total = sum(p["total_s"] for p in py) / len(py)
steady = rust["steady_frame_s"]
batch = rust["batch_s"] / rust["batch_frames"]
print(f"scipy spsolve per frame      {solve:8.3f} s   (whole python fill {total:.2f} s)")
print(f"rust symbolic (once/size)    {rust['symbolic_s']:8.3f} s")
print(f"rust first frame (+symbolic) {rust['first_frame_s']:8.3f} s")
print(f"rust steady per frame        {steady:8.3f} s   -> {solve / steady:5.1f}x spsolve alone, {total / steady:5.1f}x the python fill")
print(f"rust batch per frame         {batch:8.3f} s   ({rust['batch_frames']} frames, {rust['threads']} threads) -> {solve / batch:5.1f}x spsolve")
if rust.get("faer_sparse_lu_s") is not None:
    print(f"faer sparse LU (COLAMD)      {rust['faer_sparse_lu_s']:8.3f} s")
print(f"max |diff| vs golden: python {max(p['max_abs_diff_m'] for p in py):.2e} m; rust, f64 depth input: "
      f"synthetic {rust['max_abs_diff_synthetic_f64_input_m']:.2e} m, nyu {rust['max_abs_diff_nyu_f64_input_m']:.2e} m; "
      f"f32 input: {rust['max_abs_diff_synthetic_m']:.2e} m, {rust['max_abs_diff_nyu_m']:.2e} m")
EOF
