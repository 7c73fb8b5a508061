"""Every key of fixtures/eval/expected.json through `evaluate` on arrays equals
the CLI's `eval --json` on the same files, bit for bit (and the reference
code bases' figures to the golden tolerance)."""
import json

import numpy as np
import pytest

import p3d_tools
from conftest import FIXTURES, cli_json

EXPECTED = json.loads((FIXTURES / "eval" / "expected.json").read_text())
METRICS = ["silog", "log10", "abs_rel", "sq_rel", "rmse", "rmse_log", "d1", "d2", "d3"]


def case(key):
    """The files and flags of a golden key, as tests/eval_golden.rs maps them."""
    group, protocol = key.split("/")
    root = FIXTURES / "eval"
    flags = {}
    if group in ("nyu", "diode", "scannet", "eth3d"):
        dataset, gt = group, root / "nyu/gt/sync_depth_00000.png"
        pred = root / ("nyu/pred_disp/rgb_00000.npy" if protocol == "marigold-disparity" else "nyu/pred/rgb_00000.png")
    else:
        dataset, gt = "kitti", root / "kitti/gt/0000000005.png"
        pred = root / ("kitti/pred_full" if protocol.startswith("monodepth2") else "kitti/pred_kb") / "0000000005.png"
        default = {"bts": "garg", "zoedepth": "garg", "monodepth2": "garg", "monodepth2-benchmark": "benchmark"}.get(
            protocol, "eigen"
        )
        split = group.removeprefix("kitti-") if hasattr(str, "removeprefix") else group[len("kitti-"):]
        if split != default:
            flags["split"] = split
    return dataset, protocol, gt, pred, flags


def cli_args(dataset, protocol, gt, pred, flags):
    args = ["--dataset", dataset, "--protocol", protocol, "--gt", gt.parent, "--pred", pred.parent]
    for k, v in flags.items():
        args += ["--" + k.replace("_", "-"), v]
    return args


def arrays(dataset, gt, pred):
    png = 256 if dataset == "kitti" else 1000
    return p3d_tools.read_depth(gt, scale=png), p3d_tools.read_depth(pred, scale=png)


@pytest.mark.parametrize("key", sorted(EXPECTED))
def test_evaluate_equals_the_cli(key):
    dataset, protocol, gt, pred, flags = case(key)
    want = cli_json(*cli_args(dataset, protocol, gt, pred, flags))
    g, p = arrays(dataset, gt, pred)
    got = p3d_tools.evaluate(g, p, dataset, protocol, **flags)
    assert got == {**want["metrics"], "valid_pixels": want["valid_pixels"]}
    # The Evaluator's document is the CLI's, key for key.
    ev = p3d_tools.Evaluator(dataset, protocol, **flags)
    ev.add(g, p)
    assert ev.result() == want
    for m in METRICS:
        ref = EXPECTED[key]["mean"][m]
        assert abs(got[m] - ref) <= 1e-5 * max(abs(ref), 1e-12), (key, m)


@pytest.mark.parametrize("key", ["nyu/bts", "kitti-garg/bts", "nyu/p3depth"])
def test_uint16_input_equals_the_files(key):
    """Stored integers with the dataset's scale give the PNG reader's metres."""
    dataset, protocol, gt, pred, flags = case(key)
    g, p = arrays(dataset, gt, pred)
    g16 = p3d_tools.read_depth(gt, scale=1).astype(np.uint16)
    p16 = p3d_tools.read_depth(pred, scale=1).astype(np.uint16)
    assert p3d_tools.evaluate(g16, p16, dataset, protocol, **flags) == p3d_tools.evaluate(g, p, dataset, protocol, **flags)


def test_layouts_give_the_same_numbers(nyu_pair):
    gt, pred = nyu_pair
    want = p3d_tools.evaluate(gt, pred)
    for g, p in [
        (gt[:, :, None], pred[:, :, None]),  # H x W x 1
        (np.asfortranarray(gt), np.asfortranarray(pred)),  # column-major
        (gt[::-1][::-1], pred[::-1][::-1]),  # negative strides, twice: same image
        (np.ascontiguousarray(gt.T).T, np.ascontiguousarray(pred.T).T),  # transposed view
        (gt.astype(np.float64), pred.astype(np.float64)),
        (gt.tolist(), pred.tolist()),  # anything numpy.asarray takes (float64 lists)
    ]:
        assert p3d_tools.evaluate(g, p) == want
    big = np.zeros((480, 1280), np.float32)
    big[:, ::2] = gt
    assert p3d_tools.evaluate(big[:, ::2], pred) == want  # strided columns


def test_protocol_all_equals_the_cli(nyu_pair):
    root = FIXTURES / "eval" / "nyu"
    want = cli_json("--dataset", "nyu", "--protocol", "all", "--gt", root / "gt", "--pred", root / "pred")
    gt, pred = nyu_pair
    got = p3d_tools.evaluate(gt, pred, "nyu", "all")
    assert list(got) == [r["protocol"] for r in want["results"]]
    for r in want["results"]:
        assert got[r["protocol"]] == {**r["metrics"], "valid_pixels": r["valid_pixels"]}
    ev = p3d_tools.Evaluator("nyu", "all")
    ev.add(gt, pred)
    assert ev.result() == want
