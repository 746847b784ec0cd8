"""Adaptive segment lengths and the rate–distortion quantiser: encoder choices the decoder never sees,
checked against the direct computations they stand for and against the encoder without them."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import bstcodec
from bstcodec.coding import tablemodel
from bstcodec.coding.entropy import FIXED_TABLE, N_TABLES, cost_table, tokens_of
from bstcodec.format import bitstream
from bstcodec.format.values import SHAPE_IDENTITY
from bstcodec.model import bilinear, budget
from bstcodec.model.encoder import Plan, prepare, rdo_quantise, rdo_tables
from bstcodec.model.quantisation import quantise, rdo_levels
from bstcodec.model.segmentation import Pricing, segment_costs, tree_lengths, truncate_rows

seeds = st.integers(0, 2**31 - 1)


def _model(w: np.ndarray, length: int, step: float) -> tuple[tablemodel.TableModel, int]:
    lengths = bilinear.segment_lengths(w.shape[0], length)
    q = quantise(bilinear.transform(w, lengths), step, 0.4)
    model, _ = tablemodel.fit(
        [truncate_rows(b) for b in bilinear.split_segments(q, lengths)], lengths, w.shape[1], 4, 8
    )
    return model, 30


@given(seed=seeds, frames=st.integers(2, 700), base=st.sampled_from([8, 12, 16]), step=st.floats(0.05, 5.0))
def test_a_pruned_tree_covers_the_frames_and_costs_what_its_segments_cost(seed, frames, base, step):
    """The lengths sum to F; all but the last are base * 2**j; the estimate is the segments' own costs
    and no more than the tree's leaves' or its root's."""
    rng = np.random.default_rng(seed)
    w = np.cumsum(rng.normal(0, rng.uniform(0.1, 5), (frames, int(rng.integers(1, 7)))), axis=0)
    model, t_gain = _model(w, max(base, 32), step)
    ((lengths, bits),) = tree_lengths(w, base, [Pricing(step, model, t_gain)], 0.4)
    assert int(lengths.sum()) == frames and (lengths > 0).all()
    powers = lengths[:-1] // base
    assert (lengths[:-1] % base == 0).all() and (powers & (powers - 1) == 0).all()
    assert np.isclose(bits, segment_costs(w, lengths, step, 0.4, model, t_gain).sum(), rtol=1e-9)
    leaves = segment_costs(w, bilinear.segment_lengths(frames, base), step, 0.4, model, t_gain).sum()
    root = segment_costs(w, np.array([frames]), step, 0.4, model, t_gain).sum()
    assert bits <= min(leaves, root) * (1 + 1e-12)


@pytest.mark.parametrize("step", [0.5, 0.004, 40.0])
def test_segment_costs_are_the_coded_size_of_each_segment(step):
    """A segment's estimate is its Kt, gains and coefficients under the tables the format gives them
    (levels from 0 to beyond 2**16, and segments with no non-zero level)."""
    rng = np.random.default_rng(3)
    w = np.cumsum(rng.normal(0, 2, (300, 5)), axis=0)
    w[200:] = 0.0  # (a last segment with no level at all)
    lengths = np.array([64, 136, 100])
    model, t_gain = _model(w, 64, step)
    costs = segment_costs(w, lengths, step, 0.4, model, t_gain)
    q = quantise(bilinear.transform(w, lengths), step, 0.4)
    assert q.max() > 1 << 16 if step < 0.01 else True
    blocks = [truncate_rows(b) for b in bilinear.split_segments(q, lengths)]
    gains = tablemodel.fit_gains(blocks, lengths, model)
    table = cost_table()
    assert blocks[-1].size == 0
    for s, block in enumerate(blocks):
        direct = table[FIXED_TABLE, tokens_of(np.array([len(block)]))].sum()
        direct += table[t_gain, tokens_of(gains[s])].sum()
        tables = tablemodel.coef_tables(model, gains[s], block.shape[0], int(lengths[s]))
        direct += table[tables.ravel(), tokens_of(block.ravel())].sum()
        assert np.isclose(costs[s], direct, rtol=1e-12)


def _burst(frames: int = 1200, markers: int = 8, seed: int = 5) -> bstcodec.Motion:
    """Markers at rest (slow drift, 0.05 mm noise) but for a fast movement in frames 500-640."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None, None]
    points = rng.uniform(-500, 500, (1, markers, 3)) + 5 * np.sin(
        2 * np.pi * t / frames + rng.uniform(0, 6, (1, markers, 3))
    )
    burst = (t >= 500) & (t < 640)
    points = points + np.where(burst, 80 * np.sin(2 * np.pi * t / rng.uniform(9, 15, (1, markers, 3))), 0.0)
    return bstcodec.Motion(points + rng.normal(0, 0.05, points.shape), [f"m{i}" for i in range(markers)], 200.0)


@pytest.mark.parametrize("rmse", [0.5, 2.0])
def test_a_burst_between_rests_gets_short_segments_and_a_smaller_file(rmse, monkeypatch):
    motion = _burst()
    data = bstcodec.encode(motion, rmse=rmse)
    assert bstcodec.error_of(motion, bstcodec.decode(data))[0] <= rmse
    lengths = bitstream.read(data).coded.segment_lengths
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    inside = lengths[(starts + lengths > 500) & (starts < 640)]
    assert len(set(lengths.tolist())) > 1 and inside.max() < lengths.max()
    monkeypatch.setattr(budget.Solver, "_adaptive_plans", lambda self, shape, length, step: [])
    uniform = bstcodec.encode(motion, rmse=rmse)
    assert len(set(bitstream.read(uniform).coded.segment_lengths[:-1].tolist())) == 1
    assert len(data) < len(uniform)


def test_a_fixed_segment_length_is_kept():
    motion = _burst()
    lengths = bitstream.read(bstcodec.encode(motion, rmse=1.0, segment=100)).coded.segment_lengths
    assert (lengths[:-1] == 100).all()


@given(seed=seeds, step=st.floats(0.01, 10.0), weight=st.floats(0.0, 1.0))
def test_rate_distortion_levels_never_cost_more_than_the_dead_zone_levels(seed, step, weight):
    """Each level is 0, floor(|c|/step) or one more, with c's sign; its cost (squared error in steps
    plus weight x bits) is no more than the dead-zone quantiser's, which is one of those levels."""
    rng = np.random.default_rng(seed)
    c = rng.laplace(0, rng.uniform(0.01, 30), size=int(rng.integers(1, 500)))
    tables = rng.integers(0, N_TABLES, size=c.shape)
    q, error = rdo_levels(c, step, tables, weight)
    a = np.abs(c) / step
    assert np.isclose(error, float(((np.abs(c) - np.abs(q) * step) ** 2).sum()), rtol=1e-9, atol=1e-12)
    assert ((q == 0) | (np.abs(q) == np.floor(a)) | (np.abs(q) == np.floor(a) + 1)).all()
    assert (np.sign(q) * np.sign(c) >= 0).all()

    def cost(levels):
        return (a - np.abs(levels)) ** 2 + weight * cost_table()[tables, tokens_of(levels)]

    assert (cost(q) <= cost(quantise(c, step, 0.4)) + 1e-12).all()


@pytest.mark.parametrize("runs", [False, True])
def test_rate_distortion_error_is_the_levels_error(runs):
    """rdo_quantise's error is that of its levels (Parseval, as coef_error), dense or mask-adaptive runs."""
    rng = np.random.default_rng(11)
    points = np.cumsum(rng.normal(0, 4, (300, 6, 3)), axis=0)
    points[40:90, 2] = np.nan
    analysis = bilinear.analyse(points)
    plan = Plan(segment=64, shape=SHAPE_IDENTITY, runs=runs)
    stage = prepare(analysis, plan, 1.0, 1.0)
    q, error = rdo_quantise(stage, 1.5, rdo_tables(stage, quantise(stage.coefs, 1.5, 0.4)))
    assert q.shape == stage.coefs.shape
    assert np.isclose(error, stage.outside + float(((stage.coefs - q * 1.5) ** 2).sum()), rtol=1e-12)


@pytest.mark.parametrize("rule", ["adaptive", "rdo"])
def test_the_sweep_tool_turns_each_lever_off(rule):
    """tools/rule_sweep.py's A/B switches: with the lever off the burst's file is larger (uniform lengths
    without ``adaptive``), and setting the default back gives the same bytes again."""
    from tools import rule_sweep

    motion = _burst()
    data = bstcodec.encode(motion, rmse=1.0)
    try:
        rule_sweep.set_default(rule, 0)
        off = bstcodec.encode(motion, rmse=1.0)
    finally:
        rule_sweep.set_default(rule, 1)
    assert len(off) > len(data) and bstcodec.encode(motion, rmse=1.0) == data
    if rule == "adaptive":
        assert len(set(bitstream.read(off).coded.segment_lengths[:-1].tolist())) == 1
