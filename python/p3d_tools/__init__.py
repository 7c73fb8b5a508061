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
import functools

from . import _native
from ._tables import Comparison, PerImage, Report
from ._native import (
    DEFAULT_SEED,
    P3Depth,
    __version__,
    crop,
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


def _returning(kind, native):
    """`native` with its result wrapped in `kind` (a table in Jupyter, a
    DataFrame on request); its name, docstring and signature kept."""

    @functools.wraps(native)
    def call(*args, **kwargs):
        return kind(native(*args, **kwargs))

    return call


evaluate_dirs = _returning(Report, _native.evaluate_dirs)
evaluate_ibims = _returning(Report, _native.evaluate_ibims)
compare = _returning(Comparison, _native.compare)
compare_evaluators = _returning(Comparison, _native.compare_evaluators)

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
