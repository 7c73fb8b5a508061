#!/usr/bin/env python3
"""The reference for `p3d-tools eval --protocol bts` timing: BTS's
utils/eval_with_pngs.py logic for NYU (Eigen crop, caps 1e-3..10 m), written
straightforwardly with numpy + OpenCV as the BTS script does, reading the same
PNGs. Usage: eval_bts_numpy.py GT_DIR PRED_DIR  (pairs sync_depth_N.png with rgb_N.png)
Prints the mean metrics; with --check FILE it compares them to expected.json's nyu/bts.
"""
import glob
import json
import os
import sys

import numpy as np

MIN_DEPTH, MAX_DEPTH = 1e-3, 10.0


def compute_errors(gt, pred):
    thresh = np.maximum((gt / pred), (pred / gt))
    d1 = (thresh < 1.25).mean()
    d2 = (thresh < 1.25 ** 2).mean()
    d3 = (thresh < 1.25 ** 3).mean()
    rmse = np.sqrt(((gt - pred) ** 2).mean())
    rmse_log = np.sqrt(((np.log(gt) - np.log(pred)) ** 2).mean())
    abs_rel = np.mean(np.abs(gt - pred) / gt)
    sq_rel = np.mean(((gt - pred) ** 2) / gt)
    err = np.log(pred) - np.log(gt)
    silog = np.sqrt(np.mean(err ** 2) - np.mean(err) ** 2) * 100
    log10 = np.mean(np.abs(np.log10(pred) - np.log10(gt)))
    return [silog, log10, abs_rel, sq_rel, rmse, rmse_log, d1, d2, d3]


def main():
    import cv2  # here, so that bench_python.py can import compute_errors without OpenCV

    argv = sys.argv[1:]
    if "--check" in argv:
        i = argv.index("--check")
        argv = argv[:i] + argv[i + 2:]
    args = argv
    gt_dir, pred_dir = args[0], args[1]
    gts = sorted(glob.glob(os.path.join(gt_dir, "**", "sync_depth_*.png"), recursive=True))
    measures = np.zeros((len(gts), 9), np.float32)
    for i, gt_path in enumerate(gts):
        n = os.path.basename(gt_path)[len("sync_depth_"):]
        pred_path = os.path.join(pred_dir, os.path.relpath(os.path.dirname(gt_path), gt_dir), "rgb_" + n)
        pred = cv2.imread(pred_path, -1).astype(np.float32) / 1000.0
        gt = cv2.imread(gt_path, -1).astype(np.float32) / 1000.0
        pred[pred < MIN_DEPTH] = MIN_DEPTH
        pred[pred > MAX_DEPTH] = MAX_DEPTH
        pred[np.isinf(pred)] = MAX_DEPTH
        gt[np.isinf(gt)] = 0
        gt[np.isnan(gt)] = 0
        valid = np.logical_and(gt > MIN_DEPTH, gt < MAX_DEPTH)
        eval_mask = np.zeros(valid.shape)
        eval_mask[45:471, 41:601] = 1
        valid = np.logical_and(valid, eval_mask)
        measures[i] = compute_errors(gt[valid], pred[valid])
    names = ["silog", "log10", "abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3"]
    mean = dict(zip(names, measures.mean(0).tolist()))
    print(json.dumps({"images": len(gts), "metrics": mean}))
    if "--check" in sys.argv:
        want = json.load(open(sys.argv[sys.argv.index("--check") + 1]))["nyu/bts"]["mean"]
        for k in names:
            assert abs(mean[k] - want[k]) <= 1e-5 * abs(want[k]), (k, mean[k], want[k])
        print("matches expected.json nyu/bts", file=sys.stderr)


if __name__ == "__main__":
    main()
