"""P3Depth.predict against `p3d-tools infer` on the deterministic test weights."""
import struct
import zlib

import numpy as np
import pytest

import p3d_tools
from conftest import FIXTURES, run_cli


@pytest.fixture(scope="module")
def weights(tmp_path_factory):
    path = tmp_path_factory.mktemp("weights") / "testweights.safetensors"
    p3d_tools._native._write_testweights(FIXTURES / "model" / "p3depth_forward.safetensors", path)
    return path


@pytest.fixture(scope="module")
def model(weights):
    return p3d_tools.P3Depth(weights, threads=4)


def write_png(path, rgb):
    """A minimal 8-bit RGB PNG writer (no imaging library needed)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(kind, data):
        body = kind + data
        return struct.pack(">I", len(data)) + body + struct.pack(">I", zlib.crc32(body))

    png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
    png += chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
    path.write_bytes(png)


def synthetic(h, w):
    y, x = np.mgrid[0:h, 0:w]
    return np.stack([x * 255 // w, y * 255 // h, (x + y) % 256], axis=-1).astype(np.uint8)


def test_whole_image_equals_infer_with_every_extra(model, weights, tmp_path):
    rgb = synthetic(106, 140)
    write_png(tmp_path / "room.png", rgb)
    assert np.array_equal(p3d_tools.read_rgb(tmp_path / "room.png"), rgb)
    run_cli("infer", "--quiet", "--prepared-cache", "off", "--checkpoint", weights,
            "--input", tmp_path / "room.png", "--out", tmp_path / "room.npy",
            "--save", "confidence,offsets,planes,init")
    out = model.predict(rgb)
    assert out["depth"].shape == (106, 140) and out["depth"].dtype == np.float32
    assert np.array_equal(out["depth"], np.load(tmp_path / "room.npy"))
    assert np.array_equal(out["depth_init"], np.load(tmp_path / "room.init.npy"))
    assert np.array_equal(out["confidence"], np.load(tmp_path / "room.confidence.npy"))
    assert np.array_equal(out["offsets"], np.load(tmp_path / "room.offsets.npy"))
    assert np.array_equal(out["planes"], np.load(tmp_path / "room.planes.npy"))
    assert out["planes"].shape == (108, 140, 4) and out["offsets"].shape == (108, 140, 2)
    # Any strides: a non-contiguous view gives the same bits.
    padded = np.zeros((106, 280, 3), np.uint8)
    padded[:, ::2] = rgb
    assert np.array_equal(model.predict(padded[:, ::2])["depth"], out["depth"])


def test_nyu_framing_equals_infer(model, weights, tmp_path):
    src = FIXTURES / "inpaint" / "nyu" / "rgb_00000.png"
    run_cli("infer", "--quiet", "--prepared-cache", "off", "--checkpoint", weights,
            "--input", src, "--out", tmp_path / "d.npy", "--dataset", "nyu")
    out = model.predict(p3d_tools.read_rgb(src), dataset="nyu")
    want = np.load(tmp_path / "d.npy")
    assert out["depth"].shape == (480, 640)
    assert np.array_equal(out["depth"], want)
    assert out["depth"][0, 0] == 0 and out["depth"][100, 100] > 0


def test_bad_inputs(model, weights, tmp_path):
    with pytest.raises(ValueError, match="480x640"):
        model.predict(synthetic(100, 120), dataset="nyu")
    with pytest.raises(ValueError, match="dataset"):
        model.predict(synthetic(100, 120), dataset="mars")
    with pytest.raises((TypeError, ValueError), match="rgb"):
        model.predict(np.zeros((10, 10), np.float32))
    with pytest.raises(OSError, match="no such file"):
        p3d_tools.P3Depth(tmp_path / "missing.ckpt")
    (tmp_path / "bad.safetensors").write_bytes(b"not weights")
    with pytest.raises(ValueError, match="loading"):
        p3d_tools.P3Depth(tmp_path / "bad.safetensors")
    with pytest.raises(ValueError, match="threads"):
        p3d_tools.P3Depth(weights, threads=0)
    assert model.max_depth == 10.0 and "P3Depth(" in repr(model)
