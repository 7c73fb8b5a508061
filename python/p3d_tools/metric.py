"""A ``torchmetrics.Metric`` over ``p3d_tools.Evaluator`` for Lightning and
torchmetrics users: ``update`` / ``compute`` / ``reset``, with its own sync
across ranks (every rank's images gathered and merged, counted once where a
``DistributedSampler`` padded with a repeated image), so that ``compute``
returns the ``p3d-tools eval --json`` document of all the images, the same
bits as one process would give.

Importing this module needs torchmetrics (and so torch); ``import p3d_tools``
never imports it.

Example (a LightningModule)::

    from p3d_tools.metric import DepthMetric
    self.val_depth = DepthMetric("nyu", "p3depth")
    # validation_step: ids name the images, so that ranks' padding counts once
    self.val_depth.update(gt, pred, ids=batch["index"])
    # on_validation_epoch_end:
    doc = self.val_depth.compute(); self.log("abs_rel", doc["metrics"]["abs_rel"])
    self.val_depth.reset()
"""
import copy

import torchmetrics

from . import DEFAULT_SEED, Evaluator
from .distributed import gather

__all__ = ["DepthMetric"]


class DepthMetric(torchmetrics.Metric):
    """``Evaluator(dataset, protocol, **flags)`` as a torchmetrics Metric.

    compute() returns the document (``Evaluator.result(bootstrap, ci,
    seed)``) over every rank's images; process_group picks the ranks
    (default: all). update(gt, pred, ids=None): B x H x W or B x 1 x H x W
    tensors (any device; moved to the CPU) or arrays, ids one per image
    (strings, ints or a tensor of dataset indices); give ids under DDP.

    Example:
        >>> m = DepthMetric("nyu", "bts")
        >>> m.update(gt, pred, ids=torch.arange(len(gt)))
        >>> m.compute()["metrics"]["abs_rel"]
    """

    full_state_update = False
    is_differentiable = False
    higher_is_better = None

    def __init__(self, dataset="nyu", protocol=None, *, bootstrap=None, ci=95.0, seed=DEFAULT_SEED,
                 process_group=None, **flags):
        super().__init__(process_group=process_group)
        self._args = (dataset, protocol, flags)
        self._result_args = (bootstrap, ci, seed)
        self._ev = Evaluator(dataset, protocol, **flags)

    @staticmethod
    def _arrays(x):
        if hasattr(x, "detach"):
            x = x.detach().cpu().numpy()
        if x.ndim == 4 and x.shape[1] == 1:
            x = x[:, 0]
        return x

    def update(self, gt, pred, ids=None):
        if ids is not None:
            if hasattr(ids, "tolist"):
                ids = ids.tolist()
            ids = [str(i) for i in ids]
        self._ev.add_batch(self._arrays(gt), self._arrays(pred), ids=ids)

    def compute(self):
        return dict(self._ev.result(*self._result_args))

    # torchmetrics syncs tensor states; this metric's state is the Evaluator,
    # gathered as a Python object and merged (order-free, padding counted once).
    def _sync_dist(self, dist_sync_fn=None, process_group=None):
        self._ev = gather(self._ev, group=process_group or self.process_group)

    def _copy_state_dict(self):
        # sync() keeps this to restore after compute (unsync), so that each rank
        # goes on accumulating its own images only.
        cache = super()._copy_state_dict()
        cache["_ev"] = copy.copy(self._ev)
        return cache

    def reset(self):
        super().reset()
        dataset, protocol, flags = self._args
        self._ev = Evaluator(dataset, protocol, **flags)
