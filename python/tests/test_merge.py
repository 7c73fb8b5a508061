"""Evaluators that leave their process: merge, pickle, copy and state_dict,
with result() a function of the set of (id, scores), equal to the CLI's
document on the same files whatever the order or the split."""
import copy
import pickle

import numpy as np
import pytest

import p3d_tools
from conftest import cli_json

IDS = [f"{k:05d}" for k in range(7)]
FLAGS = dict(depth_bands="0,2,4,10")


@pytest.fixture
def images(nyu_pair, tmp_path):
    """Seven pairs with different errors, written as the CLI's PNGs and read
    back (both sides score the same stored values)."""
    gt, pred = nyu_pair
    rng = np.random.default_rng(5)
    (tmp_path / "gt").mkdir()
    (tmp_path / "pred").mkdir()
    out = []
    for k, id in enumerate(IDS):
        g = np.roll(gt, 11 * k, axis=1)
        p = np.roll(pred, 11 * k, axis=1) * np.float32(1 + 0.03 * k)
        p = np.clip(p + rng.normal(0, 0.03, gt.shape).astype(np.float32), 0, None)
        p3d_tools.write_depth(tmp_path / "gt" / f"sync_depth_{id}.png", g)
        p3d_tools.write_depth(tmp_path / "pred" / f"rgb_{id}.png", p)
        out.append(
            (
                id,
                p3d_tools.read_depth(tmp_path / "gt" / f"sync_depth_{id}.png"),
                p3d_tools.read_depth(tmp_path / "pred" / f"rgb_{id}.png"),
            )
        )
    return tmp_path, out


def filled(items, protocol="bts"):
    ev = p3d_tools.Evaluator("nyu", protocol, **FLAGS)
    for id, g, p in items:
        ev.add(g, p, id=id)
    return ev


@pytest.mark.parametrize("protocol", ["bts", "all"])
def test_any_order_and_any_split_give_the_cli_document(images, protocol):
    root, items = images
    want = cli_json(
        "--dataset", "nyu", "--protocol", protocol, "--depth-bands", FLAGS["depth_bands"],
        "--bootstrap", "200", "--gt", root / "gt", "--pred", root / "pred",
    )
    rng = np.random.default_rng(0)
    for _ in range(4):
        order = [items[k] for k in rng.permutation(len(items))]
        # Three "ranks", each with a slice, merged in a random order.
        parts = [filled(order[r::3], protocol) for r in range(3)]
        head, *rest = [parts[k] for k in rng.permutation(3)]
        for other in rest:
            head.merge(other)
        assert len(head) == len(items)
        assert head.result(bootstrap=200) == want
        ids = [r["id"] for r in head.per_image()]
        assert ids == sorted(ids)
    # add_batch in pieces, in another order.
    ev = p3d_tools.Evaluator("nyu", protocol, **FLAGS)
    for chunk in (items[4:], items[:4]):
        ev.add_batch([g for _, g, _ in chunk], [p for _, _, p in chunk], ids=[id for id, _, _ in chunk])
    assert ev.result(bootstrap=200) == want


def test_pickle_copy_and_state_round_trip_bit_for_bit(images):
    _, items = images
    ev = p3d_tools.Evaluator("nyu", "all", min_depth=0.5, **FLAGS)
    for id, g, p in items:
        ev.add(g, p, id=id)
    state = ev.state_dict()
    assert set(state) == {"version", "dataset", "protocol", "flags", "scores"}
    assert isinstance(state["scores"], bytes)
    for back in (
        pickle.loads(pickle.dumps(ev)),
        copy.copy(ev),
        copy.deepcopy(ev),
        p3d_tools.Evaluator.from_state(state),
        p3d_tools.Evaluator.from_state(pickle.loads(pickle.dumps(state))),
    ):
        assert back is not ev and type(back) is p3d_tools.Evaluator
        assert isinstance(back.result(), p3d_tools.Report)
        assert back.state_dict() == state
        assert back.result(bootstrap=50) == ev.result(bootstrap=50)
        assert back.per_image() == ev.per_image()
    # A copy is independent of its original.
    c = copy.copy(ev)
    c.add(items[0][1], items[0][2], id="extra")
    assert len(c) == len(ev) + 1


def test_padding_duplicates_count_once_and_different_scores_are_refused(images):
    _, items = images
    ev = filled(items)
    want = ev.result()
    # DistributedSampler pads by repeating the first images: same id, same scores.
    padded = filled(items[:2])
    ev.merge(padded)
    ev.add(items[0][1], items[0][2], id=items[0][0])
    ev.add_batch([items[1][1]], [items[1][2]], ids=[items[1][0]])
    assert len(ev) == len(items)
    assert ev.result() == want
    # The same id with another image's scores: refused, naming it, nothing kept.
    with pytest.raises(ValueError, match=r"image 00000 is given twice with different scores"):
        ev.add(items[3][1], items[3][2], id="00000")
    other = filled([("00005", items[0][1], items[0][2]), ("new", items[1][1], items[1][2])])
    with pytest.raises(ValueError, match=r"image 00005 is given twice"):
        ev.merge(other)
    with pytest.raises(ValueError, match=r"image 00001 is given twice"):
        ev.add_batch([items[2][1], items[5][1]], [items[2][2], items[5][2]], ids=["fresh", "00001"])
    assert len(ev) == len(items) and "new" not in [r["id"] for r in ev.per_image()]
    assert ev.result() == want


def test_merge_and_from_state_refuse_what_does_not_fit(images):
    _, items = images
    ev = filled(items[:2])
    with pytest.raises(ValueError, match="different settings"):
        ev.merge(filled(items[2:3], protocol="p3depth"))
    with pytest.raises(TypeError):
        ev.merge("not an evaluator")
    with pytest.raises(TypeError, match="state must be the dict"):
        p3d_tools.Evaluator.from_state(b"bytes")
    state = ev.state_dict()
    for bad, why in [
        ({**state, "version": 99}, "version 99"),
        ({**state, "scores": state["scores"][:-3]}, "not a p3d-tools score state"),
        ({**state, "scores": b"junk"}, "not a p3d-tools score state"),
        ({k: v for k, v in state.items() if k != "flags"}, 'no "flags" entry'),
        ({**state, "protocol": "nope"}, "protocol"),
    ]:
        with pytest.raises(ValueError, match=why):
            p3d_tools.Evaluator.from_state(bad)
    # Scores of "all" (several presets an image) under a one-preset state.
    several = p3d_tools.Evaluator("nyu", "all", **FLAGS)
    several.add(items[0][1], items[0][2], id="a")
    with pytest.raises(ValueError, match="protocol"):
        p3d_tools.Evaluator.from_state({**state, "scores": several.state_dict()["scores"]})
