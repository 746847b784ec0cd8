"""From an analysed recording and a plan (steps, sizes) to the values a file stores.

The data flows one way: :class:`~bstcodec.model.Analysis` → shape basis and
coefficients (model) → integers (quantisation) → table choice (entropy coding)
→ :class:`~bstcodec.bitstream.Coded`, which :mod:`bstcodec.bitstream` writes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from . import model
from .bitstream import (
    FLAG_PAPER,
    N_BANDS,
    SHAPE_IDENTITY,
    SHAPE_STORED,
    TABLE_MAP_START,
    Coded,
    Header,
    coef_bands,
)
from .entropy import best_tables
from .quantisation import ROUND_NEAREST, basis_exponents, quantise


@dataclass(frozen=True)
class Plan:
    """Everything the encoder decides besides the data.

    Attributes
    ----------
    coef_step
        Quantiser step Δ of the coefficients (mm).
    segment
        DCT segment length in frames (the frame count for one global DCT).
    shape
        ``SHAPE_STORED`` (PCA basis in the file) or ``SHAPE_IDENTITY`` (no basis).
    rounding
        Quantiser rounding offset (0.5 = nearest; less = dead zone).
    basis_factor
        Basis column k gets step ``basis_factor * Δ / sigma_k``.
    mean_factor
        Mean shape step is ``mean_factor * Δ / sqrt(F)``.
    ks, kt
        Fixed rectangular model size (the paper's model); ``None`` lets the
        quantiser decide which coefficients survive.
    """

    coef_step: float
    segment: int
    shape: int = SHAPE_STORED
    rounding: float = ROUND_NEAREST
    basis_factor: float = 1.0
    mean_factor: float = 1.0
    ks: int | None = None
    kt: int | None = None

    @property
    def paper(self) -> bool:
        return self.ks is not None

    def with_step(self, step: float) -> Plan:
        return replace(self, coef_step=float(step))


def build(analysis: model.Analysis, plan: Plan, header: Header, labels: list[str]) -> Coded:
    """Quantise the model of ``analysis`` under ``plan``."""
    step = plan.coef_step
    f, d = analysis.n_frames, analysis.dim
    lengths = model.segment_lengths(f, plan.segment)
    mean_step = plan.mean_factor * step / math.sqrt(f)
    mean_q = quantise(analysis.mean, mean_step)
    xc = analysis.x - mean_q * mean_step

    if plan.shape == SHAPE_IDENTITY:
        ks = d
        w = xc
        basis_exp = np.zeros(0, dtype=np.int64)
        basis_q = np.zeros((d, 0), dtype=np.int64)
    else:
        energy, vectors = analysis.pca
        ks = plan.ks if plan.paper else _needed_components(xc @ vectors, lengths, plan)
        basis_exp = basis_exponents(energy[:ks], step, plan.basis_factor)
        steps = np.ldexp(step, basis_exp)
        basis_q = quantise(vectors[:, :ks], steps[None, :])
        basis = basis_q * steps
        w = xc @ np.linalg.pinv(basis.T) if ks else np.zeros((f, 0))

    coefs = [quantise(c, step, plan.rounding) for c in model.transform(w, lengths)]
    coefs = [_truncate_rows(q, plan.kt) for q in coefs]
    table_map = _choose_tables(coefs, lengths, ks)
    return Coded(
        header=header,
        labels=labels,
        modelled=analysis.modelled,
        mask=analysis.valid,
        segment_lengths=lengths,
        shape_kind=plan.shape,
        ks=ks,
        coef_step=step,
        table_map=table_map,
        mean_step=mean_step,
        mean_q=mean_q,
        basis_step=step,
        basis_exp=basis_exp,
        basis_q=basis_q,
        coefs=coefs,
        gains=np.zeros(len(lengths), dtype=np.int64),
        flags=FLAG_PAPER if plan.paper else 0,
    )


def _needed_components(w: np.ndarray, lengths: np.ndarray, plan: Plan) -> int:
    """Number of leading PCA components with a non-zero quantised coefficient."""
    nonzero = np.zeros(w.shape[1], dtype=bool)
    for c in model.transform(w, lengths):
        nonzero |= (np.abs(c) / plan.coef_step + plan.rounding >= 1).any(axis=0)
    idx = np.flatnonzero(nonzero)
    return int(idx[-1]) + 1 if idx.size else 0


def _truncate_rows(q: np.ndarray, kt: int | None) -> np.ndarray:
    """Keep the first ``kt`` rows (paper model) or up to the last non-zero row."""
    if kt is not None:
        return q[: min(kt, q.shape[0])]
    rows = np.flatnonzero(q.any(axis=1))
    return q[: int(rows[-1]) + 1 if rows.size else 0]


def _choose_tables(coefs: list[np.ndarray], lengths: np.ndarray, ks: int) -> np.ndarray:
    """Cheapest table per (component, band); unused entries repeat their left neighbour."""
    table_map = np.zeros((ks, N_BANDS), dtype=np.int64)
    if ks == 0:
        return table_map
    values, groups = [], []
    for q, length in zip(coefs, lengths):
        if q.size:
            bands = coef_bands(q.shape[0], int(length))
            values.append(q.ravel())
            groups.append((np.arange(ks)[None, :] * N_BANDS + bands[:, None]).ravel())
    if not values:
        return table_map + TABLE_MAP_START
    tables, _ = best_tables(np.concatenate(values), np.concatenate(groups), ks * N_BANDS)
    used = np.zeros(ks * N_BANDS, dtype=bool)
    used[np.unique(np.concatenate(groups))] = True
    return _fill_unused(tables, used).reshape(ks, N_BANDS)


def _fill_unused(tables: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Replace unused entries by the previous used one (cheapest to code as deltas)."""
    idx = np.where(used, np.arange(len(tables)), -1)
    np.maximum.accumulate(idx, out=idx)
    return np.where(idx >= 0, tables[np.maximum(idx, 0)], TABLE_MAP_START)


def reconstruct(coded: Coded) -> np.ndarray:
    """The decoder's (F, 3Pm) reconstruction of the modelled markers."""
    return model.synthesize_modelled(coded)
