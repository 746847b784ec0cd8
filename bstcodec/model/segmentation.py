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

import numpy as np

from ..coding import tablemodel
from ..coding.entropy import FIXED_TABLE, best_table, cost_table, tokens_of
from . import bilinear
from .quantisation import quantise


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

    A segment costs its Kt, its table gains (fitted for it under ``model``, coded with table
    ``t_gain``) and its coefficients under the tables they give.
    """
    q = quantise(bilinear.transform(w, lengths), step, rounding)
    blocks = [truncate_rows(b) for b in bilinear.split_segments(q, lengths)]
    gains = tablemodel.fit_gains(blocks, lengths, model)
    kt = np.array([b.shape[0] for b in blocks], dtype=np.int64)
    table = cost_table()
    bits = table[FIXED_TABLE, tokens_of(kt)] + table[t_gain, tokens_of(gains.ravel())].reshape(gains.shape).sum(axis=1)
    if kt.sum():
        coded = np.concatenate(blocks)
        tables = tablemodel.segment_tables(model, gains, kt, lengths)
        row_bits = table[tables, tokens_of(coded.ravel()).reshape(coded.shape)].sum(axis=1)
        bits += np.bincount(np.repeat(np.arange(len(kt)), kt), weights=row_bits, minlength=len(kt))
    return bits


def tree_lengths(
    w: np.ndarray,
    base: int,
    step: float,
    rounding: float,
    model: tablemodel.TableModel,
    t_gain: int,
) -> tuple[np.ndarray, float]:
    """The pruned dyadic segmentation of ``w``'s frames from leaves of ``base`` frames, and its estimated bits."""
    n_frames = w.shape[0]
    levels, length = [], base
    while True:
        lengths = bilinear.segment_lengths(n_frames, length)
        levels.append((lengths, segment_costs(w, lengths, step, rounding, model, t_gain)))
        if len(lengths) == 1:
            break
        length *= 2
    best = levels[0][1].copy()
    split: list[np.ndarray] = [np.zeros(len(best), dtype=bool)]
    for _, own in levels[1:]:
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
    step: float,
    rounding: float,
    groups: tuple[int, int],
    bases: tuple[int, ...],
) -> np.ndarray | None:
    """Segment lengths for ``w`` (F x K) pruned from a tree for each of ``bases`` (the cheapest kept),
    under the table model fitted to the ``uniform`` lengths (whose transform is ``coefs``; ``groups``:
    the model's band groups NP, NG); None when they estimate no smaller than those. (Pruning again
    under the model refitted to the pruned lengths moved the files of seven long shared recordings
    by -0.8 to +0.1 %.)"""
    q = quantise(coefs, step, rounding)
    model, gains = tablemodel.fit(
        [truncate_rows(b) for b in bilinear.split_segments(q, uniform)], uniform, w.shape[1], *groups
    )
    t_gain = best_table(gains.ravel())
    against = float(segment_costs(w, uniform, step, rounding, model, t_gain).sum())
    lengths, bits = min((tree_lengths(w, b, step, rounding, model, t_gain) for b in bases), key=lambda x: x[1])
    return None if bits >= against or np.array_equal(lengths, uniform) else lengths
