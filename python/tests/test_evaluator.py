"""Evaluator over a batch: the per-image calls, the CLI on the same files, the
CLI's bootstrap intervals, and the GIL released while scoring."""
import threading
import time

import numpy as np
import pytest

import p3d_tools
from conftest import FIXTURES, cli_json

IDS = ["00000", "00001", "00002", "00003", "00004"]


@pytest.fixture
def batch(nyu_pair, tmp_path):
    """Five pairs derived from the NYU frame, written as the CLI's PNGs and
    read back (so both sides score the same stored values): gt/, pred/, arrays."""
    gt, pred = nyu_pair
    rng = np.random.default_rng(3)
    (tmp_path / "gt").mkdir()
    (tmp_path / "pred").mkdir()
    gts, preds = [], []
    for k, id in enumerate(IDS):
        g = np.roll(gt, 7 * k, axis=1)
        p = np.roll(pred, 7 * k, axis=1) * np.float32(1 + 0.05 * k) + rng.normal(0, 0.02, gt.shape).astype(np.float32)
        p3d_tools.write_depth(tmp_path / "gt" / f"sync_depth_{id}.png", g)
        p3d_tools.write_depth(tmp_path / "pred" / f"rgb_{id}.png", np.clip(p, 0, None))
        gts.append(p3d_tools.read_depth(tmp_path / "gt" / f"sync_depth_{id}.png"))
        preds.append(p3d_tools.read_depth(tmp_path / "pred" / f"rgb_{id}.png"))
    return tmp_path, np.stack(gts), np.stack(preds)


@pytest.mark.parametrize("protocol", ["p3depth", "bts", "zoedepth", "all"])
def test_batch_equals_per_image_calls_and_the_cli(batch, protocol):
    root, gts, preds = batch
    ev = p3d_tools.Evaluator("nyu", protocol)
    ev.add_batch(gts, preds, ids=IDS)
    assert len(ev) == len(IDS)
    rows = ev.per_image()
    singles = [p3d_tools.evaluate(g, p, "nyu", protocol) for g, p in zip(gts, preds)]
    if protocol == "all":
        singles = [dict(id=id, protocol=name, **s[name]) for id, s in zip(IDS, singles) for name in s]
    else:
        singles = [dict(id=id, **s) for id, s in zip(IDS, singles)]
    assert rows == singles
    want = cli_json("--dataset", "nyu", "--protocol", protocol, "--gt", root / "gt", "--pred", root / "pred")
    assert ev.result() == want
    # add() one by one gives the same document as one batch.
    one = p3d_tools.Evaluator("nyu", protocol)
    for id, g, p in zip(IDS, gts, preds):
        one.add(g, p, id=id)
    assert one.result() == want


def test_batch_of_a_list_and_flags(batch):
    root, gts, preds = batch
    flags = dict(min_depth=0.5, max_depth=8, scale="median", crop="eigen-nyu-toolbox", depth_bands="0,2,4,10")
    ev = p3d_tools.Evaluator("nyu", "bts", **flags)
    ev.add_batch(list(gts), list(preds[..., None]), ids=IDS)
    want = cli_json(
        "--dataset", "nyu", "--protocol", "bts", "--gt", root / "gt", "--pred", root / "pred",
        "--min-depth", 0.5, "--max-depth", 8, "--scale", "median", "--crop", "eigen-nyu-toolbox",
        "--depth-bands", "0,2,4,10",
    )
    assert ev.result() == want
    # The bands as a sequence of edges: the same configuration.
    ev2 = p3d_tools.Evaluator("nyu", "bts", **{**flags, "depth_bands": [0, 2, 4, 10]})
    ev2.add_batch(gts, preds, ids=IDS)
    assert ev2.result() == want


@pytest.mark.parametrize("n,ci,seed", [(200, 95, None), (500, 90, 7)])
def test_bootstrap_equals_the_cli(batch, n, ci, seed):
    root, gts, preds = batch
    ev = p3d_tools.Evaluator("nyu", "p3depth", depth_bands="0,3,10")
    ev.add_batch(gts, preds, ids=IDS)
    args = ["--dataset", "nyu", "--gt", root / "gt", "--pred", root / "pred", "--depth-bands", "0,3,10",
            "--bootstrap", n, "--ci", ci]
    kw = dict(bootstrap=n, ci=ci)
    if seed is not None:
        args += ["--seed", seed]
        kw["seed"] = seed
    want = cli_json(*args)
    got = ev.result(**kw)
    assert got == want
    assert got["bootstrap"]["seed"] == (seed if seed is not None else p3d_tools.DEFAULT_SEED)
    lo, hi = got["metrics_ci"]["abs_rel"]
    assert lo <= got["metrics"]["abs_rel"] <= hi


def test_gil_is_released_during_add_batch(nyu_pair):
    gt, pred = nyu_pair
    n = 48
    gts = np.broadcast_to(gt, (n,) + gt.shape)
    preds = np.broadcast_to(pred, (n,) + pred.shape)
    ticks = [0]
    stop = threading.Event()

    def count():
        while not stop.is_set():
            ticks[0] += 1

    ev = p3d_tools.Evaluator("nyu", "p3depth", scale="median")  # the median makes scoring slower
    t = threading.Thread(target=count)
    t.start()
    time.sleep(0.05)
    try:
        # Ticks counted while add_batch runs: the thread only runs when the GIL is free.
        before = ticks[0]
        start = time.perf_counter()
        ev.add_batch(gts, preds)
        elapsed = time.perf_counter() - start
        during = ticks[0] - before
    finally:
        stop.set()
        t.join()
    assert len(ev) == n
    # The copies (GIL held) are a small part of the call; scoring is the rest.
    assert during > 1000, f"the counter advanced {during} times during {elapsed:.3f}s of add_batch"


def test_kitti_devkit_on_arrays_equals_the_cli():
    """The benchmark server's metrics (the devkit's float32 arithmetic and
    its background interpolation) on arrays, as `eval --protocol kitti-devkit`."""
    root = FIXTURES / "kitti_devkit"
    names = sorted(p.stem for p in (root / "gt").glob("*.png"))
    ev = p3d_tools.Evaluator("kitti", "kitti-devkit")
    for n in names:
        ev.add(p3d_tools.read_depth(root / "gt" / f"{n}.png", scale=256),
               p3d_tools.read_depth(root / "pred_holes" / f"{n}.png", scale=256), id=n)
    want = cli_json("--dataset", "kitti", "--protocol", "kitti-devkit",
                    "--gt", root / "gt", "--pred", root / "pred_holes")
    got = ev.result()
    assert got["metrics"] == want["metrics"] and got["images"] == want["images"] == len(names)
    assert [r["id"] for r in ev.per_image()] == names
