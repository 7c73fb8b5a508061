#!/usr/bin/env python3
"""Benchmark: the Python package's in-memory evaluation against a
straightforward numpy compute_errors, same process, same run.

654 NYU-size pairs (the golden NYU frame, one copy per pair, as the NYU Eigen
test split has 654 images) are decoded once into float32 arrays; then, best
of --repeats each:
  numpy      BTS's eval_with_pngs.py logic on the arrays (Eigen crop mask, caps
             1e-3..10 m, prediction clipped, compute_errors on the valid pixels),
             one image after another;
  add        p3d_tools.Evaluator("nyu", "bts").add(gt, pred) per image (the
             calling thread only);
  add_batch  Evaluator.add_batch(gts, preds) of all of them (rayon: RAYON_NUM_THREADS,
             default all cores);
and the per-call cost of p3d_tools.evaluate on a 10x10 image (crop="none").
The means of numpy and of the package are checked to agree first.

With --protocol p3depth the reference is the P3Depth paper's protocol (median
scaling in float64, then the caps) written the same way.

The reference is by default the plain numpy form (np.clip, boolean masks,
float32 as loaded, the crop mask built once); --reference script runs BTS's
eval_with_pngs.py steps (in-place clip, the crop mask rebuilt per image).

Usage: bench_python.py [--n 654] [--repeats 5] [--protocol bts|p3depth] [--reference plain|script]
Prints a Markdown table for BENCHMARKS.md.
"""
import argparse
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

import p3d_tools

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "bench"))
from eval_bts_numpy import MAX_DEPTH, MIN_DEPTH, compute_errors  # noqa: E402  (as the file benchmark runs them)

NAMES = ["silog", "log10", "abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3"]


# The Eigen crop as a boolean mask, built once (a plain evaluation does not
# rebuild it per image).
CROP = np.zeros((480, 640), bool)
CROP[45:471, 41:601] = True


def plain_eval(gts, preds):
    """The plain numpy form of BTS's rule, as a user writes it on arrays as
    loaded: np.clip, boolean masks, float32 throughout, the crop mask once."""
    measures = np.zeros((len(gts), 9), np.float32)
    for i, (gt, pred) in enumerate(zip(gts, preds)):
        pred = np.clip(pred, MIN_DEPTH, MAX_DEPTH)
        valid = (gt > MIN_DEPTH) & (gt < MAX_DEPTH) & CROP
        measures[i] = compute_errors(gt[valid], pred[valid])
    return dict(zip(NAMES, measures.mean(0).tolist()))


def plain_p3depth(gts, preds):
    """The p3depth preset's plain numpy form: the crop mask once, boolean
    masks, the median scale in float64 as the preset computes it, np.clip."""
    measures = np.zeros((len(gts), 9))
    for i, (gt, pred) in enumerate(zip(gts, preds)):
        valid = (gt > MIN_DEPTH) & (gt < MAX_DEPTH) & CROP
        g, p = gt[valid].astype(np.float64), pred[valid].astype(np.float64)
        p = np.clip(p * (np.median(g) / np.median(p)), MIN_DEPTH, MAX_DEPTH)
        measures[i] = compute_errors(g, p)
    return dict(zip(NAMES, measures.mean(0).tolist()))


def eigen_valid(gt):
    valid = np.logical_and(gt > MIN_DEPTH, gt < MAX_DEPTH)
    eval_mask = np.zeros(valid.shape, bool)
    eval_mask[45:471, 41:601] = True
    return np.logical_and(valid, eval_mask)


def numpy_p3depth(gts, preds):
    """The P3Depth paper's protocol (the p3depth preset) written straightforwardly:
    Eigen crop, caps, per-image median scaling in float64, then the clip."""
    measures = np.zeros((len(gts), 9))
    for i, (gt, pred) in enumerate(zip(gts, preds)):
        valid = eigen_valid(gt)
        g, p = gt[valid].astype(np.float64), pred[valid].astype(np.float64)
        p = np.clip(p * (np.median(g) / np.median(p)), MIN_DEPTH, MAX_DEPTH)
        measures[i] = compute_errors(g, p)
    return dict(zip(NAMES, measures.mean(0).tolist()))


def numpy_eval(gts, preds):
    """BTS's NYU evaluation on arrays already decoded (metres, float32)."""
    measures = np.zeros((len(gts), 9), np.float32)
    for i, (gt, pred) in enumerate(zip(gts, preds)):
        pred = pred.copy()
        pred[pred < MIN_DEPTH] = MIN_DEPTH
        pred[pred > MAX_DEPTH] = MAX_DEPTH
        pred[np.isinf(pred)] = MAX_DEPTH
        valid = eigen_valid(gt)
        measures[i] = compute_errors(gt[valid], pred[valid])
    return dict(zip(NAMES, measures.mean(0).tolist()))


def best_of(repeats, fn):
    times, out = [], None
    for _ in range(repeats):
        t = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t)
    return min(times), out


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=654)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--protocol", default="bts", choices=["bts", "p3depth"])
    ap.add_argument("--reference", default="plain", choices=["plain", "script"],
                    help="plain: np.clip, boolean masks, the crop mask once (the goals' reference); "
                         "script: BTS's eval_with_pngs.py steps, the crop mask per image")
    args = ap.parse_args()

    gt0 = p3d_tools.read_depth(ROOT / "fixtures/eval/nyu/gt/sync_depth_00000.png")
    pred0 = p3d_tools.read_depth(ROOT / "fixtures/eval/nyu/pred/rgb_00000.png")
    gts = [gt0.copy() for _ in range(args.n)]
    preds = [pred0.copy() for _ in range(args.n)]
    batch_gt, batch_pred = np.stack(gts), np.stack(preds)

    def run_add():
        ev = p3d_tools.Evaluator("nyu", args.protocol)
        for g, p in zip(gts, preds):
            ev.add(g, p)
        return ev.result()["metrics"]

    def run_batch():
        ev = p3d_tools.Evaluator("nyu", args.protocol)
        ev.add_batch(batch_gt, batch_pred)
        return ev.result()["metrics"]

    reference = {
        ("bts", "plain"): plain_eval,
        ("p3depth", "plain"): plain_p3depth,
        ("bts", "script"): numpy_eval,
        ("p3depth", "script"): numpy_p3depth,
    }[args.protocol, args.reference]
    t_np, m_np = best_of(args.repeats, lambda: reference(gts, preds))
    t_add, m_add = best_of(args.repeats, run_add)
    t_batch, m_batch = best_of(args.repeats, run_batch)
    assert m_add == m_batch
    for k in NAMES:  # numpy sums in float32 pairwise, the preset in its own order
        assert abs(m_np[k] - m_add[k]) <= 1e-5 * max(1.0, abs(m_add[k])), (k, m_np[k], m_add[k])

    small_gt = np.full((10, 10), 2.0, np.float32)
    small_pred = small_gt * 1.1
    calls = 20000
    t_small, _ = best_of(args.repeats, lambda: [
        p3d_tools.evaluate(small_gt, small_pred, "nyu", "bts", crop="none") for _ in range(calls)])

    threads = os.environ.get("RAYON_NUM_THREADS") or str(os.cpu_count())
    print(f"{args.n} NYU pairs in memory (float32), protocol {args.protocol}, reference {args.reference}, "
          f"best of {args.repeats}; load average {os.getloadavg()[0]:.2f}; "
          f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPUs, numpy {np.__version__}")
    print()
    print("| run | time | per pair | vs numpy |")
    print("|---|---:|---:|---:|")
    print(f"| numpy compute_errors ({args.reference}, 1 thread) | {t_np:.3f} s | {t_np / args.n * 1e3:.2f} ms | 1.0x |")
    print(f"| `Evaluator.add` (1 thread) | {t_add:.3f} s | {t_add / args.n * 1e3:.2f} ms | "
          f"**{t_np / t_add:.1f}x** |")
    print(f"| `Evaluator.add_batch` ({threads} threads) | {t_batch:.3f} s | "
          f"{t_batch / args.n * 1e3:.2f} ms | **{t_np / t_batch:.1f}x** ({t_add / t_batch:.2f}x `add`) |")
    print()
    print(f"`evaluate` on a 10x10 image: **{t_small / calls * 1e6:.1f} us** per call "
          f"(best of {args.repeats} x {calls} calls)")


if __name__ == "__main__":
    main()
