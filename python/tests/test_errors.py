"""Bad inputs raise ValueError/TypeError/OSError naming the argument; none
crashes the interpreter."""
import numpy as np
import pytest

import p3d_tools

GT = np.full((48, 64), 2.0, np.float32)


@pytest.mark.parametrize(
    "call,exc,words",
    [
        (lambda: p3d_tools.evaluate(GT.astype(np.int32), GT), TypeError, ["gt", "dtype", "int32"]),
        (lambda: p3d_tools.evaluate(GT, GT.astype(np.complex64)), TypeError, ["pred", "dtype"]),
        (lambda: p3d_tools.evaluate(GT, np.zeros((48, 64, 3), np.float32)), ValueError, ["pred", "H x W", "(48, 64, 3)"]),
        (lambda: p3d_tools.evaluate(np.zeros(10, np.float32), GT), ValueError, ["gt", "(10)"]),
        (lambda: p3d_tools.evaluate(GT, GT[:40], "nyu", "bts"), ValueError, ["size mismatch"]),
        (lambda: p3d_tools.evaluate(np.zeros_like(GT), GT, crop="none"), ValueError, ["valid"]),
        (lambda: p3d_tools.evaluate(GT, GT, "nyuv2"), ValueError, ["dataset", "nyuv2", "kitti"]),
        (lambda: p3d_tools.evaluate(GT, GT, "nyu", "bst"), ValueError, ["protocol", "bst"]),
        (lambda: p3d_tools.evaluate(GT, GT, split="diagonal"), ValueError, ["split", "diagonal", "eigen"]),
        (lambda: p3d_tools.evaluate(GT, GT, crop="square"), ValueError, ["crop", "square"]),
        (lambda: p3d_tools.evaluate(GT, GT, scale="huge"), ValueError, ["scale", "median"]),
        (lambda: p3d_tools.evaluate(GT, GT, depth_bands="5,1"), ValueError, ["depth_bands"]),
        (lambda: p3d_tools.evaluate(GT, GT, depth_bands=object()), TypeError, ["depth_bands"]),
        (lambda: p3d_tools.evaluate(GT, GT, gt_scale=-1), ValueError, ["gt_scale"]),
        (lambda: p3d_tools.evaluate(GT, GT, "ibims"), ValueError, ["ibims"]),
        (lambda: p3d_tools.evaluate(GT, GT, frobnicate=1), TypeError, ["evaluate()", "frobnicate", "max_depth"]),
        (lambda: p3d_tools.evaluate(GT, GT, **{"max-depth": 5}), TypeError, ["did you mean max_depth"]),
        (lambda: p3d_tools.evaluate(GT, GT, max_depth="ten"), TypeError, ["max_depth must be a number", "str"]),
        (lambda: p3d_tools.evaluate(GT, GT, crop=5), TypeError, ["crop must be a string"]),
        (lambda: p3d_tools.evaluate(GT, GT, alignment_max_res=-1), TypeError, ["alignment_max_res"]),
        (lambda: p3d_tools.Evaluator("nyu", maxdepth=5), TypeError, ["Evaluator()", "maxdepth"]),
        (lambda: p3d_tools.evaluate(GT, GT, "kitti", "kitti-devkit", depth_bands="0,5,10"), ValueError, ["kitti-devkit"]),
        (lambda: p3d_tools.Evaluator("nyu").result(), ValueError, ["nothing to evaluate"]),
        (lambda: p3d_tools.Evaluator("nyu").add_batch(GT, GT), ValueError, ["gts", "B x H x W"]),
        (lambda: p3d_tools.Evaluator("nyu").add_batch(np.stack([GT] * 3), np.stack([GT] * 2)), ValueError, ["gts has 3", "preds has 2"]),
        (lambda: p3d_tools.Evaluator("nyu").add_batch(np.stack([GT] * 2), np.stack([GT] * 2), ids=["a"]), ValueError, ["ids"]),
        (lambda: p3d_tools.Evaluator("nyu").add_batch([GT, GT], [GT, GT.astype(np.int8)]), TypeError, ["preds[1]"]),
        (lambda: p3d_tools.Evaluator("nyu").add_batch(5, 5), TypeError, ["gts"]),
        (lambda: p3d_tools.read_depth("/nonexistent/d.png"), OSError, ["/nonexistent/d.png"]),
        (lambda: p3d_tools.read_depth("d.tiff"), ValueError, ["d.tiff"]),
        (lambda: p3d_tools.read_depth("d.png", scale=0), ValueError, ["scale"]),
        (lambda: p3d_tools.fill_depth(np.zeros((48, 64), np.uint8), GT), ValueError, ["rgb", "H x W x 3"]),
        (lambda: p3d_tools.fill_depth(np.zeros((48, 64, 3), np.float32), GT), TypeError, ["rgb", "uint8"]),
        (lambda: p3d_tools.fill_depth(np.zeros((40, 64, 3), np.uint8), GT), ValueError, ["rgb is 40x64", "depth is 48x64"]),
        (lambda: p3d_tools.fill_depth(np.zeros((48, 64, 3), np.uint8), np.zeros_like(GT)), ValueError, ["no valid pixel"]),
        (lambda: p3d_tools.crop(GT, "eigen-nyu"), ValueError, ["480x640"]),
        (lambda: p3d_tools.crop(GT, "round"), ValueError, ["name", "round"]),
    ],
)
def test_bad_input(call, exc, words):
    with pytest.raises(exc) as info:
        call()
    for w in words:
        assert w in str(info.value), f"{w!r} not in {info.value!r}"


def test_failed_batch_keeps_nothing():
    ev = p3d_tools.Evaluator("nyu", "bts")
    ev.add(GT, GT * 1.1, id="kept")
    with pytest.raises(ValueError, match="image b: .*size mismatch"):
        ev.add_batch([GT, GT], [GT, GT[:40]], ids=["a", "b"])
    assert len(ev) == 1
    assert ev.result()["images"] == 1


def test_bad_result_arguments():
    ev = p3d_tools.Evaluator("nyu")
    ev.add(GT, GT)
    with pytest.raises(ValueError, match="ci"):
        ev.result(bootstrap=10, ci=100)
    with pytest.raises(ValueError, match="bootstrap"):
        ev.result(bootstrap=0)
    with pytest.raises((OverflowError, TypeError)):
        ev.result(bootstrap=-1)
