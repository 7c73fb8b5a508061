#!/usr/bin/env python3
"""The reference for `p3d-tools eval --protocol kitti-devkit` timing: the KITTI depth
devkit's definitions (cpp/evaluate_depth.cpp depthError, io_depth.h interpolateBackground,
utils.h statMean), written straightforwardly with numpy + OpenCV, reading the same PNGs.
Usage: eval_kitti_devkit_numpy.py GT_DIR PRED_DIR (pairs the i-th PNG of each folder in
sorted order, as the devkit does). Prints the mean of the nine metrics; with --check FILE
CASE it compares them to the golden expected.json's case (float32 sums in numpy's order,
so agreement is to ~1e-4, not the devkit's last bit).
"""
import glob
import json
import os
import sys

import cv2
import numpy as np

NAMES = ["mae", "rmse", "inverse_mae", "inverse_rmse", "log_mae", "log_rmse",
         "scale_invariant_log", "abs_relative", "squared_relative"]


def read(path):
    raw = cv2.imread(path, cv2.IMREAD_UNCHANGED)
    d = raw.astype(np.float32) / np.float32(256.0)
    d[raw == 0] = -1.0
    return d


def interpolate_background(d):
    h, w = d.shape
    cols = np.arange(w)
    for v in range(h):
        row = d[v]
        idx = np.flatnonzero(row >= 0)
        if idx.size == 0:
            continue
        nxt = np.searchsorted(idx, cols)
        gap = (row < 0) & (nxt > 0) & (nxt < idx.size)
        left = row[idx[np.clip(nxt - 1, 0, None)]]
        right = row[idx[np.clip(nxt, None, idx.size - 1)]]
        row[gap] = np.minimum(left, right)[gap]
        row[: idx[0]] = row[idx[0]]
        row[idx[-1] + 1:] = row[idx[-1]]
    filled = np.flatnonzero((d >= 0).any(axis=1))
    if filled.size:
        d[: filled[0]] = d[filled[0]]
        d[filled[-1] + 1:] = d[filled[-1]]
    return d


def depth_error(gt, pred):
    valid = gt >= 0
    g, p = gt[valid], pred[valid]
    n = np.float32(g.size)
    d = np.abs(g - p)
    d_inv = np.abs(1.0 / g.astype(np.float64) - 1.0 / p).astype(np.float32)
    log_diff = np.log(g.astype(np.float64)) - np.log(p.astype(np.float64))
    d_log = np.abs(log_diff).astype(np.float32)
    sq_log = np.sum(d_log * d_log) / n
    log_sum = np.float32(np.sum(log_diff))
    return np.array([
        np.sum(d) / n, np.sqrt(np.sum(d * d) / n), np.sum(d_inv) / n, np.sqrt(np.sum(d_inv * d_inv) / n),
        np.sum(d_log) / n, np.sqrt(sq_log), np.sqrt(sq_log - log_sum * log_sum / (n * n)),
        np.sum(d / g) / n, np.sum(d * d / (g * g)) / n,
    ], dtype=np.float32)


def main():
    args = sys.argv[1:]
    check = None
    if "--check" in args:
        i = args.index("--check")
        check = (args[i + 1], args[i + 2])
        args = args[:i] + args[i + 3:]
    gt_dir, pred_dir = args
    gts = sorted(glob.glob(os.path.join(gt_dir, "*.png")))
    preds = sorted(glob.glob(os.path.join(pred_dir, "*.png")))
    assert len(gts) == len(preds), "the devkit needs as many predictions as ground truths"
    with np.errstate(invalid="ignore", divide="ignore"):
        errors = [depth_error(read(g), interpolate_background(read(p))) for g, p in zip(gts, preds)]
    mean = np.sum(np.stack(errors), axis=0, dtype=np.float32) / np.float32(len(errors))
    result = dict(zip(NAMES, map(float, mean)))
    print(json.dumps(result))
    if check:
        want = json.load(open(check[0]))["cases"][check[1]]["mean"]
        for k in NAMES:
            w = want[k]
            if w is None:
                assert np.isnan(result[k]), k
            else:
                assert abs(result[k] - w) <= 1e-3 * abs(w), (k, result[k], w)
        print("numpy reference matches", check[1], "to 1e-3", file=sys.stderr)


if __name__ == "__main__":
    main()
