"""Adaptive segment lengths: short DCT segments where the motion changes, long ones where it does not.

The format codes any segment lengths (``MODL`` stores each one, spec §6); a uniform length fits a
recording whose activity is even, but a tennis serve is a burst between two rests. The lengths
come from a dyadic tree: level j splits the recording into uniform segments of ``base * 2**j``
frames (the last one shorter), so that node i of level j covers nodes 2i and 2i + 1 of level
j - 1. Every node is costed as the coefficient coder would code it at a given step (its rows up
to the last non-zero one, with its own table gains under a fixed table model, plus its head);
pruning keeps a node whole when that costs less than the best of its two halves. The encoder
then solves the pruned lengths exactly beside the uniform ones, so the estimate only proposes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .. import threads
from ..coding import tablemodel
from ..coding.entropy import FIXED_TABLE, MAX_MAGNITUDE, best_table, cost_table, token_costs, tokens_of
from . import bilinear
from .quantisation import quantise

#: The trees are costed on at most this many values (frames x columns): a long recording's on its
#: leading columns only, so that each level's transient arrays stay a few times 32 MiB.
MAX_VALUES = 1 << 22


def truncate_rows(q: np.ndarray) -> np.ndarray:
    """Keep the rows up to the last non-zero one (a segment's ``Kt``)."""
    rows = np.flatnonzero(q.any(axis=1))
    return q[: int(rows[-1]) + 1 if rows.size else 0]


def segment_costs(
    w: np.ndarray,
    lengths: np.ndarray,
    step: float,
    rounding: float,
    model: tablemodel.TableModel,
    t_gain: int,
) -> np.ndarray:
    """Estimated bits of each segment of ``lengths`` when ``w`` (F x K) is coded with ``step``.

    A segment costs its Kt, its table gains (the cheapest for it under ``model``, as
    :func:`tablemodel.fit_gains` chooses them, coded with table ``t_gain``) and its coefficients
    under the tables they give.
    """
    return transformed_costs(bilinear.transform(w, lengths), lengths, Pricing(step, model, t_gain), rounding)


@dataclass(frozen=True)
class Pricing:
    """How the levels of one step are costed: the step, the table model and the gains' table."""

    step: float
    model: tablemodel.TableModel
    t_gain: int


def transformed_costs(c: np.ndarray, lengths: np.ndarray, pricing: Pricing, rounding: float) -> np.ndarray:
    """:func:`segment_costs` of ``c``, the transform of the data in segments of ``lengths``: every segment
    at once, one compiled pass over the coded values."""
    from .kernels import segment_gain_costs

    model = pricing.model
    n_seg = len(lengths)
    starts = np.concatenate([[0], np.cumsum(lengths)]).astype(np.int64)
    segment = np.repeat(np.arange(n_seg), lengths)
    row_band = tablemodel.band_of(np.arange(len(segment)) - starts[segment], lengths[segment])
    every = np.arange(tablemodel.N_BANDS)
    levels = np.ascontiguousarray(model.p[:, tablemodel.group(every, model.n_p)].T + model.b[:, None], dtype=np.int64)
    offsets = tablemodel.GAIN_OFFSETS
    table = cost_table()
    costs, kt = segment_gain_costs(
        c,
        starts,
        row_band,
        levels,
        tablemodel.group(every, model.n_g),
        model.n_g,
        offsets,
        token_costs(),
        pricing.step,
        rounding,
        float(MAX_MAGNITUDE),
    )
    present = costs.any(axis=1)  # (a key with a coded value: every token costs some bits)
    gains = np.where(present, offsets[np.argmin(costs, axis=1)], 0).reshape(n_seg, model.n_g)
    values = np.where(present, costs.min(axis=1), 0.0).reshape(n_seg, model.n_g).sum(axis=1)
    gain_bits = table[pricing.t_gain, tokens_of(gains.ravel())].reshape(gains.shape).sum(axis=1)
    return table[FIXED_TABLE, tokens_of(kt)] + gain_bits + values


def tree_lengths(w: np.ndarray, base: int, pricings: list[Pricing], rounding: float) -> list[tuple[np.ndarray, float]]:
    """Per pricing, the pruned dyadic segmentation of ``w``'s frames from leaves of ``base`` frames and its
    estimated bits (each level transformed once for all of them)."""
    n_frames = w.shape[0]
    levels, length = [], base
    while True:
        lengths = bilinear.segment_lengths(n_frames, length)
        c = bilinear.transform(w, lengths)
        levels.append((lengths, [transformed_costs(c, lengths, p, rounding) for p in pricings]))
        if len(lengths) == 1:
            break
        length *= 2
    return [_pruned(levels, i) for i in range(len(pricings))]


def _pruned(levels: list, which: int) -> tuple[np.ndarray, float]:
    """The cheapest segmentation of the tree ``levels`` under pricing ``which``, and its bits."""
    best = levels[0][1][which].copy()
    split: list[np.ndarray] = [np.zeros(len(best), dtype=bool)]
    for _, costs in levels[1:]:
        own = costs[which]
        halves = np.bincount(np.arange(len(best)) // 2, weights=best, minlength=len(own))
        split.append(halves < own)
        best = np.minimum(own, halves)
    out: list[int] = []

    def collect(level: int, node: int) -> None:
        if split[level][node]:
            for child in (2 * node, 2 * node + 1):
                if child < len(levels[level - 1][0]):
                    collect(level - 1, child)
        else:
            out.append(int(levels[level][0][node]))

    collect(len(levels) - 1, 0)
    return np.array(out, dtype=np.int64), float(best[0])


def adaptive_lengths(
    w: np.ndarray,
    uniform: np.ndarray,
    coefs: np.ndarray,
    steps: tuple[float, ...],
    rounding: float,
    groups: tuple[int, int],
    bases: tuple[int, ...],
    side_by_side: bool = False,
) -> list[np.ndarray]:
    """Segment lengths for ``w`` (F x K), one set per step of ``steps`` (distinct, those that estimate
    smaller than the ``uniform`` lengths), each pruned from a tree for each of ``bases`` (the cheapest
    kept) under the table model fitted to its step's levels at the uniform lengths (whose transform is
    ``coefs``; ``groups``: the model's band groups NP, NG). (Pruning again under the model refitted to
    the pruned lengths was tried: it did not pay for its time.)

    ``side_by_side``: the bases' trees on the codec's threads (:func:`bstcodec.threads.run_each`).

    Columns with no non-zero level at the finest step are left out (the encoder drops such PCA
    components), and at most MAX_VALUES // F columns costed (PCA: the leading, most energetic ones).
    """
    finest = quantise(coefs, min(steps), rounding)
    columns = np.flatnonzero(finest.any(axis=0))[: max(1, MAX_VALUES // max(w.shape[0], 1))]
    w, coefs = w[:, columns], coefs[:, columns]
    pricings, against = [], []
    for step in steps:
        q = quantise(coefs, step, rounding)
        blocks = [truncate_rows(b) for b in bilinear.split_segments(q, uniform)]
        model, gains = tablemodel.fit(blocks, uniform, w.shape[1], *groups)
        pricings.append(Pricing(step, model, best_table(gains.ravel())))
        against.append(float(transformed_costs(coefs, uniform, pricings[-1], rounding).sum()))
    # The trees of the bases are independent (transforms and compiled costings, most of the work,
    # release the GIL): on a long recording they are built side by side on the codec's threads.
    trees = threads.run_each(lambda base: tree_lengths(w, base, pricings, rounding), list(bases), side_by_side)
    for tree in trees:
        if isinstance(tree, Exception):
            raise tree
    found: list[np.ndarray] = []
    for i in range(len(steps)):
        lengths, bits = min((tree[i] for tree in trees), key=lambda x: x[1])
        if (
            bits < against[i]
            and not np.array_equal(lengths, uniform)
            and not any(np.array_equal(lengths, f) for f in found)
        ):
            found.append(lengths)
    return found
