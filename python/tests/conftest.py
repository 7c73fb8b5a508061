"""Shared helpers: the fixtures folder, the CLI binary and its JSON output."""
import json
import os
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
FIXTURES = ROOT / "fixtures"
# The CLI the package is compared with; built by `cargo build --release`.
BIN = os.environ.get("P3D_TOOLS_BIN", "/var/tmp/p3d-target/release/p3d-tools")


def require_bin():
    """The tests compare with the CLI: without it they fail (a skipped parity
    test would pass for nothing)."""
    if not Path(BIN).exists():
        pytest.fail(f"the p3d-tools binary is not at {BIN}: build it (make build) or set P3D_TOOLS_BIN")


def run_cli(*args):
    """Run the CLI; return its stdout (the tests ask for --json -)."""
    require_bin()
    out = subprocess.run([BIN, *map(str, args)], capture_output=True, text=True)
    assert out.returncode == 0, f"{args}: exit {out.returncode}: {out.stderr}"
    return out.stdout


def cli_json(*args):
    return json.loads(run_cli("eval", "--quiet", "--json", "-", *args))


@pytest.fixture
def nyu_pair():
    """The NYU fixture frame as float32 metres: (gt, pred)."""
    import p3d_tools

    root = FIXTURES / "eval" / "nyu"
    return (
        p3d_tools.read_depth(root / "gt" / "sync_depth_00000.png"),
        p3d_tools.read_depth(root / "pred" / "rgb_00000.png"),
    )
