"""`kitti velodyne --npz` writes the gt_depths.npz monodepth2's export_gt_depth.py writes:
numpy reads it (allow_pickle=True, as evaluate_depth.py loads it) to arrays equal to
monodepth2's own file (fixtures/kitti_velodyne, a copy of shared/golden/kitti_velodyne)."""
import numpy as np

from conftest import FIXTURES, run_cli

ROOT = FIXTURES / "kitti_velodyne"


def _export(tmp_path, *extra):
    npz = tmp_path / "gt_depths.npz"
    run_cli(
        "kitti", "velodyne", "--quiet", "--raw", ROOT / "raw",
        "--split", ROOT / "splits" / "eigen" / "test_files.txt",
        "--out", tmp_path / "png", "--cam", "2", "--vel-depth", "--npz", npz, *extra,
    )
    return npz


def test_numpy_reads_our_npz_as_monodepth2s(tmp_path):
    ours = np.load(_export(tmp_path), allow_pickle=True)["data"]
    golden = np.load(ROOT / "expected" / "gt_depths.npz", allow_pickle=True)["data"]
    # Two map sizes: a 1-D object array of float32 maps, as np.array(list) made it.
    assert ours.dtype == golden.dtype == object
    assert ours.shape == golden.shape == (5,)
    for a, b in zip(ours, golden):
        assert a.dtype == b.dtype == np.float32
        assert a.shape == b.shape
        assert np.array_equal(a, b)
        assert a.tobytes() == b.tobytes()


def test_one_size_gives_a_plain_stack(tmp_path):
    # The first three frames share 375x1242: numpy's np.array gives (3, H, W) float32.
    split = tmp_path / "split.txt"
    lines = (ROOT / "splits" / "eigen" / "test_files.txt").read_text().splitlines()[:3]
    split.write_text("\n".join(lines) + "\n")
    npz = tmp_path / "gt3.npz"
    run_cli(
        "kitti", "velodyne", "--quiet", "--raw", ROOT / "raw", "--split", split,
        "--out", tmp_path / "png3", "--cam", "2", "--vel-depth", "--npz", npz,
    )
    ours = np.load(npz)["data"]  # no pickle needed
    golden = np.load(ROOT / "expected" / "gt_depths.npz", allow_pickle=True)["data"]
    assert ours.dtype == np.float32 and ours.shape == (3, 375, 1242)
    for k in range(3):
        assert np.array_equal(ours[k], golden[k])
