#!/usr/bin/env python3
"""Reference port of the NYU Depth v2 toolbox's `fill_depth_colorization.m`.

A faithful numpy/scipy port of the MATLAB function (Silberman et al., ECCV 2012),
following it line by line: the same 3x3 window loops (column-major pixel order, as
MATLAB indexes), the same variance / floor rules, `scipy.sparse` assembly and a direct
sparse solve (`spsolve`, SuperLU) standing in for MATLAB's backslash (UMFPACK).  See
`shared/golden/README.md`, section "inpaint", for the algorithm as the toolbox codes it.

It exists to (a) cross-check the Rust implementation and the golden answers and (b) give
the baseline time that `bench/bench_inpaint.sh` compares the Rust solver against.

Usage:
  fill_depth_colorization.py RGB.png DEPTH_MM.png [--expect ANSWER.npy] [--out OUT.npy]
                             [--repeat N] [--alpha A]

Prints one JSON line: {"frame":..., "build_s":..., "solve_s":..., "total_s":...,
"max_abs_diff_m":...}.
"""

import argparse
import json
import math
import sys
import time

import numpy as np
import scipy.sparse
import scipy.sparse.linalg
from PIL import Image

# MATLAB rgb2gray coefficients (inverse NTSC transform row), not Rec.709.
RGB2GRAY = (0.298936021293775, 0.587043074451121, 0.114020904255103)


def fill_depth_colorization(img_rgb, img_depth, alpha=1.0, timings=None):
    """img_rgb: HxWx3 float64 in [0, 1]; img_depth: HxW float64 metres.

    Returns the HxW float64 filled depth in metres (known pixels are not pasted back,
    as in the toolbox).
    """
    img_depth = np.array(img_depth, dtype=np.float64)
    t0 = time.perf_counter()
    # imgIsNoise = (imgDepth == 0 | imgDepth == 10);
    img_is_noise = (img_depth == 0) | (img_depth == 10)
    # maxImgAbsDepth = max(imgDepth(~imgIsNoise));
    max_img_abs_depth = np.max(img_depth[~img_is_noise])
    img_depth = img_depth / max_img_abs_depth
    img_depth[img_depth > 1] = 1
    H, W = img_depth.shape
    num_pix = H * W
    # indsM = reshape(1:numPix, H, W): column-major, 0-based here.
    inds_m = np.arange(num_pix).reshape((W, H)).T
    known_val_mask = ~img_is_noise
    gray = (
        img_rgb[:, :, 0] * RGB2GRAY[0]
        + img_rgb[:, :, 1] * RGB2GRAY[1]
        + img_rgb[:, :, 2] * RGB2GRAY[2]
    )
    win_rad = 1
    nmax = num_pix * (2 * win_rad + 1) ** 2
    rows = np.zeros(nmax, dtype=np.int64)
    cols = np.zeros(nmax, dtype=np.int64)
    vals = np.zeros(nmax, dtype=np.float64)
    gvals = np.zeros((2 * win_rad + 1) ** 2, dtype=np.float64)
    length = 0
    abs_img_ndx = -1
    log001 = math.log(0.01)
    gray_l = gray.tolist()  # python floats: the scalar loop below is MATLAB's
    for j in range(W):
        for i in range(H):
            abs_img_ndx += 1
            n_win = 0
            for ii in range(max(0, i - win_rad), min(i + win_rad, H - 1) + 1):
                for jj in range(max(0, j - win_rad), min(j + win_rad, W - 1) + 1):
                    if ii == i and jj == j:
                        continue
                    rows[length] = abs_img_ndx
                    cols[length] = inds_m[ii, jj]
                    gvals[n_win] = gray_l[ii][jj]
                    length += 1
                    n_win += 1
            cur_val = gray_l[i][j]
            gvals[n_win] = cur_val
            g = gvals[: n_win + 1]
            # c_var = mean((gvals(1:nWin+1)-mean(gvals(1:nWin+1))).^2);
            c_var = np.mean((g - np.mean(g)) ** 2)
            csig = c_var * 0.6
            d2 = (gvals[:n_win] - cur_val) ** 2
            mgv = np.min(d2)
            if csig < (-mgv / log001):
                csig = -mgv / log001
            if csig < 0.000002:
                csig = 0.000002
            w = np.exp(-d2 / csig)
            w = w / np.sum(w)
            vals[length - n_win : length] = -w
            # self-reference along the diagonal
            rows[length] = abs_img_ndx
            cols[length] = abs_img_ndx
            vals[length] = 1
            length += 1
    vals = vals[:length]
    cols = cols[:length]
    rows = rows[:length]
    A = scipy.sparse.csc_matrix((vals, (rows, cols)), shape=(num_pix, num_pix))
    # G = sparse(1:N, 1:N, knownValMask(:) * alpha)
    known_col = known_val_mask.T.reshape(-1)  # MATLAB (:) is column-major
    dvals = known_col.astype(np.float64) * alpha
    G = scipy.sparse.diags(dvals, 0, shape=(num_pix, num_pix), format="csc")
    A = (A + G).tocsc()
    b = dvals * img_depth.T.reshape(-1)
    t1 = time.perf_counter()
    new_vals = scipy.sparse.linalg.spsolve(A, b)
    t2 = time.perf_counter()
    if timings is not None:
        timings["build_s"] = t1 - t0
        timings["solve_s"] = t2 - t1
        rel_res = np.linalg.norm(A @ new_vals - b) / np.linalg.norm(b)
        timings["rel_residual"] = float(rel_res)
    new_vals = new_vals.reshape((W, H)).T
    return new_vals * max_img_abs_depth


def load_inputs(rgb_path, depth_path, depth_scale=1000.0):
    rgb = np.asarray(Image.open(rgb_path).convert("RGB"), dtype=np.float64) / 255.0
    dimg = Image.open(depth_path)
    depth_mm = np.asarray(dimg).astype(np.float64)
    if depth_mm.ndim != 2:
        raise SystemExit(f"{depth_path}: expected a single-channel 16-bit PNG")
    return rgb, depth_mm / depth_scale


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("rgb")
    ap.add_argument("depth_mm")
    ap.add_argument("--expect", help="golden .npy (float64 metres) to compare against")
    ap.add_argument("--out", help="write the filled depth here (.npy float64 metres)")
    ap.add_argument("--alpha", type=float, default=1.0)
    ap.add_argument("--repeat", type=int, default=1, help="time the fill N times")
    ap.add_argument("--depth-scale", type=float, default=1000.0,
                    help="PNG values per metre (NYU 1000, KITTI 256)")
    args = ap.parse_args(argv)
    rgb, depth = load_inputs(args.rgb, args.depth_mm, args.depth_scale)
    best = None
    for _ in range(max(1, args.repeat)):
        t = {}
        ts = time.perf_counter()
        out = fill_depth_colorization(rgb, depth, args.alpha, timings=t)
        t["total_s"] = time.perf_counter() - ts
        if best is None or t["total_s"] < best["total_s"]:
            best = t
    rec = {"frame": args.depth_mm, **best}
    if args.expect:
        exp = np.load(args.expect)
        rec["max_abs_diff_m"] = float(np.max(np.abs(exp - out)))
    if args.out:
        np.save(args.out, out)
    print(json.dumps(rec))
    if args.expect and rec["max_abs_diff_m"] > 1e-6:
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
