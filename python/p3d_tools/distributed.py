"""Evaluation across torch.distributed ranks: every rank's ``Evaluator`` is
gathered and merged, so the result is the document one process given all the
images would return, bit for bit (the scores are a set keyed by image id,
summed in id order). A ``DistributedSampler`` pads its last batch by
repeating images; those come back with the same scores and count once.

torch is imported only when these functions run: ``import p3d_tools`` never
needs it.

Example (validation on every rank of a DDP job)::

    import p3d_tools, p3d_tools.distributed
    ev = p3d_tools.Evaluator("nyu", "p3depth")
    for idx, rgb, gt in val_loader:             # the sampler's indices as ids
        ev.add_batch(gt[:, 0].numpy(), model(rgb)[:, 0].numpy(), ids=[str(int(i)) for i in idx])
    doc = p3d_tools.distributed.result(ev, bootstrap=1000)   # the same on every rank
"""
from . import DEFAULT_SEED

__all__ = ["gather", "result"]


def _dist():
    try:
        import torch.distributed as dist
    except ImportError as e:  # torch is optional for the package
        raise ImportError("p3d_tools.distributed needs torch (pip install torch)") from e
    if not dist.is_available() or not dist.is_initialized():
        raise RuntimeError(
            "p3d_tools.distributed: torch.distributed is not initialised; call "
            "torch.distributed.init_process_group first (or merge Evaluators with ev.merge)"
        )
    return dist


def gather(evaluator, group=None, dst=None):
    """Every rank's images merged into one Evaluator.

    group: the process group (default: the default group); any backend, the
    states travel as Python objects (all_gather_object / gather_object).
    dst: None to return the merged Evaluator on every rank; a (global) rank
    to return it there only, None on the others. Every rank must call it.
    Raises ValueError on every rank (so that none waits forever) when the
    ranks scored under different settings or one id has different scores.

    Example:
        >>> merged = p3d_tools.distributed.gather(ev)
        >>> len(merged)          # distinct images over all ranks
    """
    dist = _dist()
    state = evaluator.state_dict()
    world = dist.get_world_size(group)
    if dst is None:
        states = [None] * world
        dist.all_gather_object(states, state, group=group)
    else:
        mine = dist.get_rank() == dst
        states = [None] * world if mine else None
        dist.gather_object(state, states, dst=dst, group=group)
        if not mine:
            return None
    cls = type(evaluator)
    merged = cls.from_state(states[0])
    for s in states[1:]:
        merged.merge(cls.from_state(s))
    return merged


def result(evaluator, group=None, dst=None, bootstrap=None, ci=95.0, seed=DEFAULT_SEED):
    """The ``eval --json`` document of every rank's images (``gather`` then
    ``result``): on every rank with dst=None, else on rank dst (None on the
    others). bootstrap, ci, seed as ``Evaluator.result``.

    Example:
        >>> doc = p3d_tools.distributed.result(ev, dst=0, bootstrap=1000)
    """
    merged = gather(evaluator, group=group, dst=dst)
    return None if merged is None else merged.result(bootstrap, ci, seed)
