"""A real 2-process gloo group on CPU (torch.multiprocessing.spawn): each
rank scores what its DistributedSampler gives it (the padding repeats an
image), and the gathered document equals one process's, bit for bit."""
import pickle

import numpy as np
import pytest
import torch
import torch.distributed as dist
import torch.multiprocessing as mp
from torch.utils.data import DistributedSampler

import p3d_tools
import p3d_tools.distributed

WORLD = 2
N = 5  # odd: the sampler pads rank 1's share with image 0 again


def pairs():
    rng = np.random.default_rng(9)
    out = []
    for k in range(N):
        g = (1.0 + rng.random((120, 160)) * (2 + k)).astype(np.float32)
        p = (g * (1 + 0.04 * k) + rng.normal(0, 0.05, g.shape)).astype(np.float32)
        out.append((str(k), g, np.clip(p, 0.01, None)))
    return out


def _worker(rank, store, out_dir):
    dist.init_process_group("gloo", init_method=f"file://{store}", rank=rank, world_size=WORLD)
    try:
        data = pairs()
        sampler = DistributedSampler(range(N), num_replicas=WORLD, rank=rank, shuffle=True, seed=3)
        mine = list(sampler)
        ev = p3d_tools.Evaluator("generic", "bts", crop="none", min_depth=1e-3, max_depth=10)
        # Half one by one, half as a batch, in the sampler's order.
        for i in mine[:1]:
            ev.add(data[i][1], data[i][2], id=data[i][0])
        rest = mine[1:]
        ev.add_batch([data[i][1] for i in rest], [data[i][2] for i in rest], ids=[data[i][0] for i in rest])
        every = p3d_tools.distributed.result(ev, bootstrap=100)
        on_zero = p3d_tools.distributed.result(ev, dst=0, bootstrap=100)
        group = dist.new_group([0, 1])
        merged = p3d_tools.distributed.gather(ev, group=group)
        # A rank that scored an id differently: every rank raises, none hangs.
        bad = p3d_tools.Evaluator("generic", "bts", crop="none", min_depth=1e-3, max_depth=10)
        i = rank  # both ranks name their own image "clash"
        bad.add(data[i][1], data[i][2], id="clash")
        try:
            p3d_tools.distributed.gather(bad)
            clash = None
        except ValueError as e:
            clash = str(e)
        # The torchmetrics wrapper, syncing itself; then still this rank's own.
        from p3d_tools.metric import DepthMetric

        metric = DepthMetric("generic", "bts", bootstrap=100, crop="none", min_depth=1e-3, max_depth=10)
        metric.update(torch.from_numpy(np.stack([data[i][1] for i in mine])[:, None]),
                      torch.from_numpy(np.stack([data[i][2] for i in mine])[:, None]),
                      ids=torch.tensor(mine))
        from_metric = metric.compute()
        local = len(metric._ev)
        with open(f"{out_dir}/rank{rank}.pkl", "wb") as f:
            pickle.dump(
                dict(mine=mine, every=dict(every), on_zero=on_zero and dict(on_zero),
                     merged=len(merged), type=type(merged).__name__, clash=clash,
                     metric=from_metric, metric_local=local), f)
    finally:
        dist.destroy_process_group()


def test_two_gloo_ranks_with_padding_equal_one_process(tmp_path):
    mp.spawn(_worker, args=(str(tmp_path / "store"), str(tmp_path)), nprocs=WORLD, join=True)
    got = [pickle.loads((tmp_path / f"rank{r}.pkl").read_bytes()) for r in range(WORLD)]
    # The sampler really padded: WORLD * ceil(N / WORLD) indices, one repeated.
    seen = got[0]["mine"] + got[1]["mine"]
    assert len(seen) == 6 and len(set(seen)) == N
    one = p3d_tools.Evaluator("generic", "bts", crop="none", min_depth=1e-3, max_depth=10)
    for id, g, p in pairs():
        one.add(g, p, id=id)
    want = dict(one.result(bootstrap=100))
    for r in got:
        assert r["every"] == want
        assert r["merged"] == N and r["type"] == "Evaluator"
        assert r["clash"] is not None and "image clash is given twice with different scores" in r["clash"]
    assert got[0]["on_zero"] == want and got[1]["on_zero"] is None
    for r in got:
        assert r["metric"] == want
        # After compute the metric holds this rank's images again (torchmetrics' unsync).
        assert r["metric_local"] == len(set(r["mine"]))


def test_the_metric_in_one_process_and_its_reset():
    from p3d_tools.metric import DepthMetric

    data = pairs()
    metric = DepthMetric("generic", "bts", crop="none", min_depth=1e-3, max_depth=10)
    one = p3d_tools.Evaluator("generic", "bts", crop="none", min_depth=1e-3, max_depth=10)
    for id, g, p in data:
        one.add(g, p, id=id)
    metric.update(torch.from_numpy(np.stack([g for _, g, _ in data])),
                  torch.from_numpy(np.stack([p for _, _, p in data])), ids=[id for id, _, _ in data])
    assert metric.compute() == dict(one.result())
    metric.reset()
    assert len(metric._ev) == 0


def test_without_an_initialised_group_it_says_so():
    ev = p3d_tools.Evaluator("nyu")
    with pytest.raises(RuntimeError, match="init_process_group"):
        p3d_tools.distributed.gather(ev)


def test_the_package_imports_without_torch():
    """torch stays optional: with it unimportable, p3d_tools and
    p3d_tools.distributed import, and gather says what it needs."""
    import subprocess
    import sys

    code = (
        "import sys; sys.modules['torch'] = None\n"
        "import p3d_tools, p3d_tools.distributed\n"
        "assert 'torch' not in [m for m in sys.modules if sys.modules[m] is not None]\n"
        "try:\n"
        "    p3d_tools.distributed.gather(p3d_tools.Evaluator('nyu'))\n"
        "except ImportError as e:\n"
        "    print(e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "needs torch" in out.stdout
