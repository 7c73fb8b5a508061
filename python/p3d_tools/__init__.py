"""p3d-tools from Python: the CLI's evaluation presets, depth I/O and the NYU
toolbox fill on numpy arrays, computed by the same Rust library as the
``p3d-tools`` binary, so both give bit-identical numbers.

Example (validation inside a training loop)::

    import p3d_tools
    ev = p3d_tools.Evaluator("nyu", "p3depth")
    for rgb, gt in val_loader:
        pred = model(rgb)
        ev.add_batch(gt.squeeze(1).numpy(), pred.squeeze(1).numpy())
    doc = ev.result(bootstrap=1000)   # the document of `p3d-tools eval --json`
    print(doc["metrics"]["abs_rel"], doc["metrics_ci"]["abs_rel"])
"""
from . import _native
from ._tables import Comparison, PerImage, Report
from ._native import (
    DEFAULT_SEED,
    P3Depth,
    __version__,
    crop,
    compare_evaluators as _compare_evaluators,
    evaluate,
    fill_depth,
    read_depth,
    read_rgb,
    resize_depth,
    write_depth,
)


class Evaluator(_native.Evaluator):
    __doc__ = _native.Evaluator.__doc__

    def result(self, bootstrap=None, ci=95.0, seed=DEFAULT_SEED):
        return Report(super().result(bootstrap, ci, seed))

    result.__doc__ = _native.Evaluator.result.__doc__

    def per_image(self):
        return PerImage(super().per_image())

    per_image.__doc__ = _native.Evaluator.per_image.__doc__


def evaluate_dirs(*args, **kwargs):
    return Report(_native.evaluate_dirs(*args, **kwargs))


evaluate_dirs.__doc__ = _native.evaluate_dirs.__doc__
evaluate_dirs.__wrapped__ = _native.evaluate_dirs


def compare(*args, **kwargs):
    return Comparison(_native.compare(*args, **kwargs))


compare.__doc__ = _native.compare.__doc__
compare.__wrapped__ = _native.compare


def compare_evaluators(*args, **kwargs):
    return Comparison(_compare_evaluators(*args, **kwargs))


compare_evaluators.__doc__ = _native.compare_evaluators.__doc__
compare_evaluators.__wrapped__ = _native.compare_evaluators


def evaluate_ibims(*args, **kwargs):
    return Report(_native.evaluate_ibims(*args, **kwargs))


evaluate_ibims.__doc__ = _native.evaluate_ibims.__doc__
evaluate_ibims.__wrapped__ = _native.evaluate_ibims

__all__ = [
    "Comparison",
    "DEFAULT_SEED",
    "Evaluator",
    "P3Depth",
    "PerImage",
    "Report",
    "__version__",
    "compare",
    "compare_evaluators",
    "crop",
    "evaluate",
    "evaluate_dirs",
    "evaluate_ibims",
    "fill_depth",
    "read_depth",
    "read_rgb",
    "resize_depth",
    "write_depth",
]
