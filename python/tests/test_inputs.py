"""Inputs users have: float32 read in place, other dtypes and layouts
converted, objects that speak __array__ or only DLPack."""
import numpy as np
import pytest

import p3d_tools
from p3d_tools import _native


class ArrayOnly:
    """Like a torch CPU tensor: numpy.asarray takes it through __array__."""

    def __init__(self, a):
        self._a = a

    def __array__(self, dtype=None, copy=None):
        return self._a if dtype is None else self._a.astype(dtype)


class DLPackOnly:
    """A tensor that only exports DLPack (no __array__)."""

    def __init__(self, a):
        self._a = a

    def __dlpack__(self, **kwargs):
        return self._a.__dlpack__(**kwargs)

    def __dlpack_device__(self):
        return self._a.__dlpack_device__()


def test_float32_c_contiguous_is_read_in_place(nyu_pair):
    gt, _ = nyu_pair
    assert _native._scored_in_place(gt)
    assert _native._scored_in_place(gt[:, :, None])
    assert _native._scored_in_place(DLPackOnly(gt))
    # Converted: another dtype, another layout, a scale to divide by.
    assert not _native._scored_in_place(gt.astype(np.float64))
    assert not _native._scored_in_place(np.asfortranarray(gt))
    assert not _native._scored_in_place(gt[:, ::2])
    assert not _native._scored_in_place(gt, scale=1000.0)
    assert not _native._scored_in_place((gt * 1000).astype(np.uint16))


def test_array_and_dlpack_objects_give_the_same_numbers(nyu_pair):
    gt, pred = nyu_pair
    want = p3d_tools.evaluate(gt, pred, "nyu", "bts")
    assert p3d_tools.evaluate(ArrayOnly(gt), ArrayOnly(pred), "nyu", "bts") == want
    assert p3d_tools.evaluate(DLPackOnly(gt), DLPackOnly(pred), "nyu", "bts") == want
    ev = p3d_tools.Evaluator("nyu", "bts")
    ev.add_batch([DLPackOnly(gt), ArrayOnly(gt)], [DLPackOnly(pred), ArrayOnly(pred)])
    assert [r["abs_rel"] for r in ev.per_image()] == [want["abs_rel"]] * 2


def test_an_object_numpy_cannot_take_is_named():
    class Broken:
        def __dlpack__(self, **kwargs):
            raise BufferError("the tensor lives on cuda:0")

        def __dlpack_device__(self):
            return (2, 0)

    gt = np.ones((48, 64), np.float32)
    with pytest.raises(TypeError, match="pred must be a numpy array.*Broken.*from_dlpack"):
        p3d_tools.evaluate(gt, Broken())
