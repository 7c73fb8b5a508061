"""compare and compare_evaluators against `p3d-tools compare --json`."""
import json
import subprocess

import numpy as np
import pytest

import p3d_tools
from conftest import BIN, FIXTURES, require_bin

KITTI = FIXTURES / "eval" / "kitti"


def cli_compare(*args):
    """`compare --json -`'s document and its exit status (1: images missing or failed)."""
    require_bin()
    out = subprocess.run([BIN, "compare", "--quiet", "--json", "-", *map(str, args)],
                         capture_output=True, text=True)
    assert out.returncode in (0, 1), f"{args}: exit {out.returncode}: {out.stderr}"
    return json.loads(out.stdout), out.returncode


@pytest.fixture(scope="module")
def two_sets(tmp_path_factory):
    """25 synthetic NYU-size frames (more than the 20 enumerated exactly, so the
    random sign patterns are used), two prediction sets; B lacks one image
    and A has one prediction of the wrong size."""
    root = tmp_path_factory.mktemp("sets")
    rng = np.random.default_rng(5)
    arrays = {"gt": {}, "a": {}, "b": {}}
    for name in arrays:
        (root / name).mkdir()
    for k in range(25):
        gt = rng.uniform(0.5, 9.0, (480, 640)).astype(np.float32)
        gt[rng.random(gt.shape) < 0.2] = 0
        a = (gt * rng.uniform(0.9, 1.15, gt.shape)).astype(np.float32)
        b = (gt * rng.uniform(0.95, 1.08, gt.shape)).astype(np.float32)
        i = f"{k:05d}"
        for name, arr in [("gt", gt), ("a", a), ("b", b)]:
            if name == "b" and k == 7:
                continue
            if name == "a" and k == 3:
                arr = arr[:240]
            np.save(root / name / f"{i}.npy", arr)
            arrays[name][i] = arr
    return root, arrays


@pytest.mark.parametrize("flags,cli", [
    ({}, []),
    ({"protocol": "bts", "depth_bands": "0,3,10", "bootstrap": 300, "ci": 90, "seed": 11,
      "permutations": 500, "top": 3, "names": ["base", "ours"]},
     ["--protocol", "bts", "--depth-bands", "0,3,10", "--bootstrap", "300", "--ci", "90", "--seed", "11",
      "--permutations", "500", "--top", "3", "--name", "base", "--name", "ours"]),
])
def test_directories_equal_the_cli(two_sets, flags, cli):
    root, _ = two_sets
    doc = p3d_tools.compare(root / "gt", root / "a", root / "b", dataset="nyu", **flags)
    want, status = cli_compare("--dataset", "nyu", "--gt", root / "gt", "--pred", root / "a",
                               "--pred", root / "b", *cli)
    assert status == 1
    assert doc == want
    assert doc["images"] == 23
    assert [m["id"] for m in doc["missing"]] == ["00007"]
    assert [f["id"] for f in doc["failed"]] == ["00003"] and "size" in doc["failed"][0]["reason"]


def test_kitti_files_with_a_split_equal_the_cli():
    # zoedepth, not monodepth2: monodepth2 resizes pred_kb's disparity as pip's OpenCV (IPP)
    # does, whose lerps turn its 861 holes (1/0 = inf) into NaN at 539 valid pixels, as
    # evaluate_depth.py would, so that image is not scored there.
    doc = p3d_tools.compare(KITTI / "gt", KITTI / "pred_kb", KITTI / "pred_full", dataset="kitti",
                            protocol="zoedepth", split="eigen")
    want, _ = cli_compare("--dataset", "kitti", "--protocol", "zoedepth", "--split", "eigen",
                          "--gt", KITTI / "gt", "--pred", KITTI / "pred_kb", "--pred", KITTI / "pred_full")
    assert doc == want and doc["metrics"]["abs_rel"]["permutation"] == "exact"


def test_two_evaluators_equal_compare_on_files(two_sets):
    """The same images in memory give the file pipeline's statistics; the
    image only one evaluator has is listed as missing. (ZoeDepth resizes
    A's short prediction of 00003, so it is scored in both pipelines.)"""
    root, arrays = two_sets
    ev_a, ev_b = p3d_tools.Evaluator("nyu", "zoedepth"), p3d_tools.Evaluator("nyu", "zoedepth")
    for name, ev in [("a", ev_a), ("b", ev_b)]:
        ids = sorted(arrays[name])
        ev.add_batch([arrays["gt"][i] for i in ids], [arrays[name][i] for i in ids], ids=ids)
    doc = p3d_tools.compare_evaluators(ev_a, ev_b, names=["base", "ours"], bootstrap=400, seed=2)
    want = p3d_tools.compare(root / "gt", root / "a", root / "b", dataset="nyu", protocol="zoedepth",
                             names=["base", "ours"], bootstrap=400, seed=2)
    for key in ["protocol", "dataset", "names", "images", "bootstrap", "metrics", "bands",
                "largest_differences"]:
        assert doc[key] == want[key], key
    assert doc["missing"] == [{"id": "00007", "missing_in": "ours"}]
    assert doc["failed"] == []
    m = doc["metrics"]["abs_rel"]
    assert doc["images"] == 24
    assert m["b"] < m["a"] and m["ci"][1] < 0 and m["p"] < 0.01 and m["b_better"] >= 23


def test_bad_arguments(two_sets):
    root, arrays = two_sets
    gt, a, b = root / "gt", root / "a", root / "b"
    with pytest.raises(ValueError, match="pred_a and pred_b"):
        p3d_tools.compare(gt, a)
    with pytest.raises(ValueError, match="all"):
        p3d_tools.compare(gt, a, b, protocol="all")
    with pytest.raises(ValueError, match="names: give two names"):
        p3d_tools.compare(gt, a, b, names=["x"])
    with pytest.raises(ValueError, match="both sets are called"):
        p3d_tools.compare(gt, a, b, names=["x", "x"])
    with pytest.raises(ValueError, match="permutations"):
        p3d_tools.compare(gt, a, b, permutations=0)
    with pytest.raises(ValueError, match="ci"):
        p3d_tools.compare(gt, a, b, ci=100)
    with pytest.raises(OSError, match="prediction set B: .*nope"):
        p3d_tools.compare(gt, a, root / "nope")
    ev_nyu, ev_bts = p3d_tools.Evaluator("nyu"), p3d_tools.Evaluator("nyu", "bts")
    i = "00000"
    for ev in (ev_nyu, ev_bts):
        ev.add(arrays["gt"][i], arrays["a"][i], id=i)
    with pytest.raises(ValueError, match="score differently"):
        p3d_tools.compare_evaluators(ev_nyu, ev_bts)
    ev_all = p3d_tools.Evaluator("nyu", "all")
    with pytest.raises(ValueError, match="several presets"):
        p3d_tools.compare_evaluators(ev_all, ev_nyu)
    # An id given twice with other scores is refused when it is added (the
    # Evaluator is a set of ids), so compare never meets it.
    twice = p3d_tools.Evaluator("nyu")
    twice.add(arrays["gt"][i], arrays["a"][i], id=i)
    with pytest.raises(ValueError, match="given twice with different scores"):
        twice.add(arrays["gt"][i], arrays["b"][i], id=i)
    empty = p3d_tools.Evaluator("nyu")
    with pytest.raises(ValueError, match="no scored image in common"):
        p3d_tools.compare_evaluators(ev_nyu, empty)
    with pytest.raises(TypeError):
        p3d_tools.compare_evaluators(ev_nyu, "not an evaluator")
