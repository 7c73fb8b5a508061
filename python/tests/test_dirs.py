"""evaluate_dirs against `p3d-tools eval --json` on the same files."""
import json
import subprocess

import numpy as np
import pytest

import p3d_tools
from conftest import BIN, FIXTURES, cli_json

NYU = FIXTURES / "eval" / "nyu"
KITTI = FIXTURES / "eval" / "kitti"


@pytest.mark.parametrize("protocol", ["p3depth", "bts", "all"])
def test_nyu_directories_equal_the_cli(protocol):
    doc = p3d_tools.evaluate_dirs(NYU / "gt", NYU / "pred", dataset="nyu", protocol=protocol)
    assert doc == cli_json("--dataset", "nyu", "--protocol", protocol,
                           "--gt", NYU / "gt", "--pred", NYU / "pred")


def test_kitti_with_flags_and_bootstrap_equal_the_cli():
    doc = p3d_tools.evaluate_dirs(KITTI / "gt", KITTI / "pred_kb", dataset="kitti", protocol="bts",
                                  split="eigen", max_depth=50, bootstrap=200, ci=90, seed=3)
    want = cli_json("--dataset", "kitti", "--protocol", "bts", "--split", "eigen", "--max-depth", "50",
                    "--bootstrap", "200", "--ci", "90", "--seed", "3",
                    "--gt", KITTI / "gt", "--pred", KITTI / "pred_kb")
    assert doc == want and "metrics_ci" in doc


def test_two_files_equal_the_cli():
    gt, pred = NYU / "gt" / "sync_depth_00000.png", NYU / "pred" / "rgb_00000.png"
    doc = p3d_tools.evaluate_dirs(gt, pred, dataset="nyu", protocol="zoedepth")
    assert doc == cli_json("--dataset", "nyu", "--protocol", "zoedepth", "--gt", gt, "--pred", pred)


def test_a_pairs_list_with_a_failure_equals_the_cli(tmp_path):
    gt, pred = NYU / "gt" / "sync_depth_00000.png", NYU / "pred" / "rgb_00000.png"
    small = tmp_path / "tiny.npy"
    np.save(small, np.ones((4, 4), np.float32))
    lst = tmp_path / "pairs.csv"
    lst.write_text(f"id,gt,pred\n0,{gt},{pred}\n1,{gt},{small}\n")
    doc = p3d_tools.evaluate_dirs(pairs=lst, dataset="nyu")
    out = subprocess.run([BIN, "eval", "--quiet", "--json", "-", "--dataset", "nyu", "--pairs", str(lst)],
                         capture_output=True, text=True)
    assert out.returncode != 0, "one image failed: the CLI says so in its status, and still writes its JSON"
    want = json.loads(out.stdout)
    assert doc == want
    assert len(doc["failed"]) == 1 and doc["failed"][0]["id"] == "1"


def test_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match="give gt and pred"):
        p3d_tools.evaluate_dirs(NYU / "gt")
    with pytest.raises(OSError, match="no such file"):
        p3d_tools.evaluate_dirs(tmp_path / "nope", NYU / "pred")
    with pytest.raises(ValueError, match="both be files or both be directories"):
        p3d_tools.evaluate_dirs(NYU / "gt", NYU / "pred" / "rgb_00000.png")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="nothing to evaluate"):
        p3d_tools.evaluate_dirs(NYU / "gt", tmp_path / "empty")
    with pytest.raises(ValueError, match="protocol"):
        p3d_tools.evaluate_dirs(NYU / "gt", NYU / "pred", protocol="nope")
    with pytest.raises(ValueError, match="bootstrap"):
        p3d_tools.evaluate_dirs(NYU / "gt", NYU / "pred", bootstrap=0)
