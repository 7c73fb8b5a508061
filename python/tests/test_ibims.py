"""evaluate_ibims equals `p3d-tools eval --dataset ibims --json` on the golden
iBims-1 scenes, and with it the official script's values (tests/ibims_golden.rs)."""
import json

import pytest

import p3d_tools

from conftest import FIXTURES, run_cli

ROOT = FIXTURES / "ibims"


@pytest.mark.parametrize("case", ["near_perfect", "noisy_f64", "holes", "constant"])
def test_evaluate_ibims_equals_the_cli(case):
    gt, pred = ROOT / "gt", ROOT / f"pred_{case}"
    doc = p3d_tools.evaluate_ibims(str(gt), str(pred), bootstrap=50)
    cli = json.loads(run_cli("eval", "--dataset", "ibims", "--gt", gt, "--pred", pred, "--bootstrap", "50", "--json", "-", "-q"))
    assert doc == cli
    expected = json.loads((ROOT / "expected.json").read_text())["cases"][case]["mean"]
    for name in ("rel", "rms", "dbe_com", "dde_p"):
        assert doc["metrics"][name] == expected[name]


def test_evaluate_ibims_refuses_a_missing_folder(tmp_path):
    with pytest.raises(ValueError, match="gt: .* is not a folder"):
        p3d_tools.evaluate_ibims(str(tmp_path / "nope"), str(tmp_path))
    with pytest.raises(ValueError, match="bootstrap"):
        p3d_tools.evaluate_ibims(str(ROOT / "gt"), str(ROOT / "pred_noisy"), bootstrap=0)
