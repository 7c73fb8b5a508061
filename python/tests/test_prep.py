"""Depth I/O, the NYU fill against `p3d-tools inpaint`, the crops."""
import numpy as np
import pytest

import p3d_tools
from conftest import FIXTURES, run_cli


@pytest.mark.parametrize("ext", ["png", "npy", "exr", "pfm"])
def test_write_then_read(tmp_path, ext, nyu_pair):
    gt, _ = nyu_pair
    path = tmp_path / f"d.{ext}"
    p3d_tools.write_depth(path, gt)
    back = p3d_tools.read_depth(str(path))
    assert back.dtype == np.float32 and back.shape == gt.shape
    # The PNG stores millimetres (gt came from one); float formats store float32 metres.
    np.testing.assert_array_equal(back, gt)


def test_png_scale(tmp_path):
    a = np.array([[1.0, 2.5], [0.0, 80.0]], np.float32)
    p3d_tools.write_depth(tmp_path / "k.png", a, scale=256)
    raw = p3d_tools.read_depth(tmp_path / "k.png", scale=1)
    np.testing.assert_array_equal(raw, [[256, 640], [0, 20480]])
    np.testing.assert_array_equal(p3d_tools.read_depth(tmp_path / "k.png", scale=256), a)


@pytest.mark.parametrize("frame", ["nyu", "synthetic"])
def test_fill_depth_equals_the_cli(tmp_path, frame):
    root = FIXTURES / "inpaint" / frame
    rgb_path, raw_path = (
        (root / "rgb_00000.png", root / "raw_depth_00000.png")
        if frame == "nyu"
        else (root / "rgb.png", root / "depth_in_mm.png")
    )
    out = tmp_path / "filled.npy"
    run_cli("inpaint", "--rgb", rgb_path, "--depth", raw_path, "--out", out)
    rgb = p3d_tools.read_rgb(rgb_path)
    assert rgb.shape == (480, 640, 3) and rgb.dtype == np.uint8
    filled = p3d_tools.fill_depth(rgb, p3d_tools.read_depth(raw_path))
    assert filled.dtype == np.float64
    # The CLI's file holds the fill as float32.
    np.testing.assert_array_equal(filled.astype(np.float32), np.load(out))
    # uint16 millimetres directly: the same fill.
    raw16 = p3d_tools.read_depth(raw_path, scale=1).astype(np.uint16)
    np.testing.assert_array_equal(p3d_tools.fill_depth(rgb, raw16), filled)
    if frame == "nyu":
        # And the toolbox's own answer, to the fixture's tolerance.
        want = np.load(root / "filled_00000.npy")
        assert np.max(np.abs(filled - want)) < 1e-6


def test_crop():
    a = np.arange(480 * 640, dtype=np.float32).reshape(480, 640)
    c = p3d_tools.crop(a, "eigen-nyu")
    assert c.shape == (426, 560)
    np.testing.assert_array_equal(c, a[45:471, 41:601])
    assert p3d_tools.crop(np.zeros((480, 640, 3), np.uint8), "eigen-nyu-toolbox").shape == (427, 561, 3)
    assert p3d_tools.crop(np.zeros((375, 1242)), "kb").shape == (352, 1216)
    assert p3d_tools.crop(a, "none").shape == a.shape


def test_resize_depth_equals_the_cli(tmp_path):
    src = FIXTURES / "eval" / "nyu" / "gt" / "sync_depth_00000.png"
    for w, h in [(320, 240), (1000, 777), (33, 17)]:
        out = tmp_path / f"r{w}.png"
        run_cli("resize", "--to", f"{w}x{h}", src, out)
        got = p3d_tools.resize_depth(p3d_tools.read_depth(src), w, h)
        assert got.shape == (h, w) and got.dtype == np.float32
        assert np.array_equal(got, p3d_tools.read_depth(out))
        # uint16 stored integers at the PNG scale give the same map.
        raw = np.round(p3d_tools.read_depth(src) * 1000).astype(np.uint16)
        assert np.array_equal(p3d_tools.resize_depth(raw, w, h), got)
    # Float metres with NaN holes through .npy: the holes stay, bit for bit.
    a = np.linspace(0.5, 9.5, 48 * 64, dtype=np.float32).reshape(48, 64)
    a[5:9, 10:20] = np.nan
    np.save(tmp_path / "a.npy", a)
    run_cli("resize", "--to", "100x70", tmp_path / "a.npy", tmp_path / "b.npy")
    want = np.load(tmp_path / "b.npy")
    got = p3d_tools.resize_depth(a[:, :, None], 100, 70)
    assert np.array_equal(got, want, equal_nan=True) and np.isnan(got).any()
    with pytest.raises(ValueError, match="width and height"):
        p3d_tools.resize_depth(a, 0, 10)
