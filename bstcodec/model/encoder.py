"""From an analysed recording and a plan to the values a file stores.

The data flows one way: :class:`~bstcodec.model.bilinear.Analysis` → shape basis and
coefficients (model, :func:`prepare`) → integers (quantisation) → table choice
(entropy coding) → :class:`~bstcodec.format.values.Coded` (:func:`finish`).

Because the stored shape basis is exactly orthonormal (Householder coordinates)
and the DCT is orthonormal, the squared error over all entries of a quantised
model is, by Parseval, the energy outside the basis plus the coefficient
quantisation error: :func:`coef_error` evaluates a step without reconstructing.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from functools import cached_property

import numpy as np

from .. import threads
from ..coding import tablemodel
from ..coding.entropy import MAX_MAGNITUDE
from ..errors import BudgetError
from ..format.values import (
    FLAG_PAPER,
    FLAG_RUNS,
    GROUPED_KINDS,
    SHAPE_GROUPED,
    SHAPE_IDENTITY,
    SHAPE_SHARED,
    SHAPE_STORED,
    Coded,
    Header,
    Segment,
    Shape,
)
from ..motion import XYZ
from . import bilinear, runs
from .bases import block_diagonal
from .quantisation import basis_exponents, quantise, quantise_basis, rdo_levels, representable_step, stored_step
from .segmentation import truncate_rows

#: Rate–distortion slope used to drop PCA components that do not pay for their
#: basis column: keep component k only if the squared error it removes exceeds
#: RD_SLOPE * step² per bit it costs (high-rate slope of an entropy-coded
#: uniform quantiser: 2 ln 2 / 12).
RD_SLOPE = 2 * math.log(2) / 12
#: The rate–distortion quantiser's price of a bit, in squared steps (:func:`rdo_quantise`): the
#: high-rate slope again (`python tools/rule_sweep.py rdo_weight 0.1155,0.09,0.14,0.17`).
RDO_WEIGHT = RD_SLOPE
#: Estimated bits of a zero and (beyond log2 |q|) of a non-zero coefficient.
ZERO_BITS = 0.2
NONZERO_BITS = 2.5
#: Estimated bits of a basis entry beyond log2 of its range.
BASIS_ENTRY_BITS = 2.0
#: Largest share of the error budget the mean shape's quantisation may take.
MEAN_ERROR_SHARE = 0.05
#: A file of the mean alone takes a mean step within this factor of the rule's, found to this ratio.
MEAN_STEP_SPAN = 1 << 20
MEAN_STEP_TOLERANCE = 1.01
#: Default dead-zone rounding offset of the coefficient quantiser (0.5 = nearest).
DEADZONE_ROUNDING = 0.4


def segment_lengths_of(n_frames: int, segmentation: int | tuple[int, ...]) -> np.ndarray:
    """Segment lengths of ``n_frames`` frames: uniform segments of an int, or the lengths of a tuple."""
    if isinstance(segmentation, tuple):
        return np.array(segmentation, dtype=np.int64)
    return bilinear.segment_lengths(n_frames, segmentation)


@dataclass(frozen=True)
class Plan:
    """Everything the encoder decides besides the data and the step.

    Attributes
    ----------
    segment
        DCT segment length in frames (the frame count for one global DCT).
    shape
        ``SHAPE_STORED`` (PCA basis in the file) or ``SHAPE_IDENTITY`` (no basis).
    rounding
        Quantiser rounding offset (0.5 = nearest; less = dead zone).
    basis_factor
        Basis column k gets step ``basis_factor * Δ0 / sigma_k``.
    mean_factor
        Mean shape step is ``mean_factor * Δ0 / sqrt(F)``.
    n_p, n_g
        Band groups of the component levels and of the segment gains (tablemodel).
    ks, kt
        Fixed rectangular model size (the paper's model); ``None`` lets the
        quantiser and the rate–distortion pruning decide.
    components
        Number of PCA components, fixed beforehand (block-wise encoding);
        ``None`` lets the rate–distortion pruning decide.
    runs
        Identity basis only: transform each valid run of each coordinate alone
        (mask-adaptive runs, :mod:`bstcodec.model.runs`) instead of whole segments.
    groups
        Stored basis only: markers per group of consecutive markers, each group
        with its own PCA basis (a block-diagonal basis, ``SHAPE_GROUPED``).
    sources
        With ``groups``: per group 0, or s > 0 when group g uses group g - s's
        basis (one PCA of both groups' data; ``SHAPE_SHARED``).
    lengths
        The segment lengths (summing to the frame count) when they are not all ``segment``
        (:mod:`bstcodec.model.segmentation`); ``segment`` is then the uniform length they came from.
    """

    segment: int
    shape: int = SHAPE_STORED
    rounding: float = DEADZONE_ROUNDING
    basis_factor: float = 1.0
    mean_factor: float = 1.0
    n_p: int = 4
    n_g: int = 8
    ks: int | None = None
    kt: int | None = None
    components: int | None = None
    runs: bool = False
    groups: tuple[int, ...] | None = None
    sources: tuple[int, ...] | None = None
    lengths: tuple[int, ...] | None = None

    @property
    def paper(self) -> bool:
        return self.ks is not None

    @property
    def segmentation(self) -> int | tuple[int, ...]:
        """What the segment lengths follow from: ``lengths``, or the uniform ``segment``."""
        return self.segment if self.lengths is None else self.lengths

    def segment_lengths(self, n_frames: int) -> np.ndarray:
        """The lengths of the plan's segments of a recording of ``n_frames`` frames."""
        return segment_lengths_of(n_frames, self.segmentation)

    def replace(self, **changes) -> Plan:
        return replace(self, **changes)


@dataclass
class Stage:
    """A model whose mean and basis are quantised; the coefficients are not yet.

    ``coefs`` is F x Ks in :func:`bilinear.transform` layout, or with mask-adaptive
    runs the coefficients in file order (``layout``); ``outside`` the squared
    error of the (quantised-mean-centred) data outside the basis span.
    """

    analysis: bilinear.Analysis
    plan: Plan
    lengths: np.ndarray
    shape: Shape
    ks: int
    reference_step: float
    coefs: np.ndarray
    outside: float
    layout: runs.Layout | None = None

    @cached_property
    def magnitudes(self) -> tuple[np.ndarray, float]:
        """|coefs| and its largest value (for :func:`coef_error`)."""
        a = np.abs(self.coefs)
        return a, float(a.max(initial=0.0))


def _shift_dc(coefs: np.ndarray, shift: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """``coefs`` (transform layout) of data plus the constant row ``shift``, in place.

    The orthonormal DCT of a constant c over L frames is sqrt(L) c in its first (DC) row.
    """
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
    coefs[starts] += np.sqrt(lengths.astype(np.float64))[:, None] * shift[None, :]
    return coefs


def _on_basis(coefs: np.ndarray, vectors: np.ndarray, basis: np.ndarray) -> np.ndarray:
    """The transform of ``w @ basis`` from ``coefs``, the transform of ``w @ vectors``.

    The DCT acts on time and the basis on coordinates, so they commute: with the
    orthonormal ``vectors`` V, ``w @ basis`` is ``w @ V @ (Vᵀ basis)``. One product of
    the small matrices, one F x Ks product: no projection of the data and no transform.
    """
    return threads.matmul(coefs, vectors.T @ basis)


def prepare(
    analysis: bilinear.Analysis,
    plan: Plan,
    reference_step: float,
    target_all: float,
    full: np.ndarray | None = None,
    mean_step: float | None = None,
) -> Stage:
    """Quantise the mean and the shape basis for coefficient steps near ``reference_step``.

    The mean step is ``mean_factor * reference_step / sqrt(F)`` (an error δ in the
    mean costs F δ², like a DC coefficient error δ sqrt(F)), but no coarser than
    what keeps its error within MEAN_ERROR_SHARE of ``target_all``. ``full`` (the
    coefficients of the exactly centred data on the exact PCA basis, transform
    layout) lets the rate–distortion pruning choose Ks, and gives the
    coefficients on the quantised basis, without another transform (:func:`_on_basis`).
    """
    f, d = analysis.n_frames, analysis.dim
    lengths = plan.segment_lengths(f)
    reference_step = stored_step(reference_step)
    if mean_step is None:
        cap = math.sqrt(12 * MEAN_ERROR_SHARE * target_all / max(f * d, 1))
        mean_step = min(plan.mean_factor * reference_step / math.sqrt(f), cap)
        mean_step = representable_step(analysis.mean, mean_step if mean_step > 0 else 1.0)
    mean_step = stored_step(mean_step)
    mean_q = quantise(analysis.mean, mean_step)
    xc = analysis.x - mean_q * mean_step
    if plan.runs:  # every valid coordinate is a coefficient: nothing lies outside, gaps cost nothing
        lay = analysis.runs_layout(lengths)
        coefs = runs.analyse(xc, lay)
        shape = Shape(SHAPE_IDENTITY, mean_step, mean_q)
        return Stage(analysis, plan, lengths, shape, d, reference_step, coefs, 0.0, lay)
    if plan.shape == SHAPE_IDENTITY:
        ks, basis = d, None
        shape = Shape(SHAPE_IDENTITY, mean_step, mean_q)
        coefs = bilinear.transform(xc, lengths)
    elif plan.groups is not None:
        shape, basis, coefs = _grouped_basis(analysis, plan, lengths, reference_step, mean_step, mean_q)
        ks = basis.shape[1]
    else:
        energy, vectors = analysis.pca
        if plan.paper or plan.components is not None:
            ks = min(plan.ks if plan.paper else plan.components, d)
            full = None
        else:
            if full is None:
                full = bilinear.transform(analysis.centred @ vectors, lengths)
            ks = useful_components(full, energy, reference_step, plan)
        exps = basis_exponents(energy[:ks], reference_step, plan.basis_factor, d)
        coords, basis = quantise_basis(vectors[:, :ks], np.ldexp(reference_step, exps))
        shape = Shape(SHAPE_STORED, mean_step, mean_q, reference_step, exps, coords)
        if full is None:
            coefs = bilinear.transform(xc @ basis, lengths)
        else:  # xc is x - mean shifted by the mean's quantisation error
            coefs = _shift_dc(_on_basis(full, vectors, basis), (analysis.mean - mean_q * mean_step) @ basis, lengths)
    if plan.kt is not None:
        keep = np.concatenate([np.arange(n) < plan.kt for n in lengths])
        coefs[~keep] = 0.0
    outside = float(np.einsum("ij,ij->", xc, xc) - np.einsum("ij,ij->", coefs, coefs))
    n_markers = analysis.valid.shape[1]
    if plan.shape == SHAPE_IDENTITY:  # every marker is a group of its 3 columns
        drop_unseen(coefs, analysis.valid, lengths, np.arange(n_markers), np.repeat(np.arange(n_markers), XYZ))
    elif shape.kind in GROUPED_KINDS:
        starts = np.concatenate([[0], np.cumsum(shape.group_markers)[:-1]])
        drop_unseen(coefs, analysis.valid, lengths, starts, np.repeat(np.arange(len(starts)), shape.group_ks))
    elif n_markers:  # one group: a segment with no valid sample at all
        drop_unseen(coefs, analysis.valid, lengths, np.zeros(1, dtype=np.int64), np.zeros(ks, dtype=np.int64))
    return Stage(analysis, plan, lengths, shape, ks, reference_step, coefs, max(outside, 0.0))


def _grouped_basis(analysis, plan, lengths, reference_step, mean_step, mean_q) -> tuple[Shape, np.ndarray, np.ndarray]:
    """A PCA basis per marker group (or per set of groups sharing one), pruned and quantised;
    the D x Ks basis and the coefficients on it (transform layout).

    A shared basis is pruned on the coefficients of all its groups. The coefficients come
    from the cached transforms on the exact bases (:meth:`model.Analysis.grouped_coefs`),
    shifted by the mean's quantisation error.
    """
    bounds = XYZ * np.cumsum([0, *plan.groups])
    n = len(plan.groups)
    owner = np.arange(n) - np.asarray(plan.sources or [0] * n, dtype=np.int64)
    offset = analysis.mean - mean_q * mean_step
    pcas = analysis.grouped_pca(plan.groups, plan.sources)
    exact = analysis.grouped_coefs(plan.groups, plan.sources, lengths)
    # Group g's coefficients on its owner's exact basis, of the data centred on the quantised mean.
    own = [_shift_dc(exact[g].copy(), offset[bounds[g] : bounds[g + 1]] @ pcas[g][1], lengths) for g in range(n)]
    exps, coords, blocks, columns = [], [], {}, np.zeros(n, dtype=np.int64)
    for g, (energy, vectors) in enumerate(pcas):
        if owner[g] != g:
            continue
        users = np.flatnonzero(owner == g)
        k = useful_components(np.concatenate([own[u] for u in users]), energy, reference_step, plan)
        e = basis_exponents(energy[:k], reference_step, plan.basis_factor, int(bounds[g + 1] - bounds[g]))
        c, blocks[g] = quantise_basis(vectors[:, :k], np.ldexp(reference_step, e))
        exps.append(e)
        coords += c
        columns[g] = k
        for u in users[1:]:  # the basis is paid for: each user keeps what it needs
            columns[u] = useful_components(own[u][:, :k], energy[:k], reference_step, plan, stored=False)
    chosen = [blocks[int(o)][:, : columns[g]] for g, o in enumerate(owner)]
    basis = block_diagonal(chosen)
    coefs = np.concatenate([_on_basis(own[g], pcas[g][1], b) for g, b in enumerate(chosen)], axis=1)
    shape = Shape(
        SHAPE_SHARED if plan.sources else SHAPE_GROUPED,
        mean_step,
        mean_q,
        reference_step,
        np.concatenate(exps),
        coords,
        np.array(plan.groups, dtype=np.int64),
        columns,
        np.array(plan.sources or [], dtype=np.int64),
    )
    return shape, basis, coefs


def drop_unseen(
    coefs: np.ndarray, valid: np.ndarray, lengths: np.ndarray, group_starts: np.ndarray, column_group: np.ndarray
) -> None:
    """Zero, in place, the coefficients of marker groups missing for a whole segment.

    Coefficient column k describes only the markers of group ``column_group[k]``
    (consecutive markers from ``group_starts``): each marker alone for the
    identity basis, a subject for a grouped one, every marker for one basis.
    When none of a group's markers is valid in a segment, the decoded values of
    its columns there are never used (they come back missing): coding them would
    spend bits on the gap fill alone.
    """
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    seen = np.logical_or.reduceat(valid, starts, axis=0)  # (segments, markers)
    seen = np.logical_or.reduceat(seen, group_starts, axis=1)  # (segments, groups)
    unseen = ~seen[:, column_group]
    rows = np.repeat(np.arange(len(lengths)), lengths)
    coefs[unseen[rows]] = 0.0


def useful_components(full: np.ndarray, energy: np.ndarray, step: float, plan: Plan, stored: bool = True) -> int:
    """Number of leading PCA components worth their cost (rate–distortion pruning).

    Component k removes sum(c² - (c - ĉ)²) of squared error and costs its
    coefficients' bits plus D - k basis entries (none when the basis is
    already ``stored`` for another group); the prefix with the largest total
    (removed error - RD_SLOPE * step² * bits) wins.
    """
    from .kernels import component_gains

    d = full.shape[1]
    if d == 0:
        return 0
    gain, n_nonzero, log_bits = component_gains(np.ascontiguousarray(full), step, plan.rounding)
    bits = NONZERO_BITS * n_nonzero + ZERO_BITS * (full.shape[0] - n_nonzero) + log_bits
    entries = d - np.arange(d)
    if stored:
        entry_range = np.sqrt(np.maximum(energy, 0.0)) / (plan.basis_factor * step * np.sqrt(entries))
        bits = bits + entries * (np.log2(np.maximum(entry_range, 1.0)) + BASIS_ENTRY_BITS)
    benefit = np.cumsum(gain - RD_SLOPE * step * step * bits)
    best = int(np.argmax(benefit))
    return best + 1 if benefit[best] > 0 else 0


def coef_error(stage: Stage, step: float) -> float:
    """Squared error over all entries (gaps included) of coding ``stage`` with ``step``.

    The error of sign(c) floor(|c| / step + r) step is that of |c|: the
    magnitudes are taken once per stage, and no integers are formed.
    """
    from .kernels import quantisation_error

    a, peak = stage.magnitudes
    rounding = stage.plan.rounding
    if peak / step + rounding > MAX_MAGNITUDE:
        raise BudgetError("quantiser step too small for the data range (use a larger error budget)")
    return stage.outside + quantisation_error(a.ravel(), step, rounding)


def sum_of_squares(a: np.ndarray) -> float:
    """Sum of squares of a 1-D or 2-D array."""
    return float(np.einsum("ij,ij->", a, a) if a.ndim == 2 else np.einsum("i,i->", a, a))


def largest_mean_step(analysis: bilinear.Analysis, start: float, target: float) -> float | None:
    """The largest mean step (within MEAN_STEP_SPAN of ``start``, either way) whose mean alone, every
    frame the mean shape, keeps the squared error on the valid samples within ``target``; None when
    none does. Bisected on the exact error, from each column's valid count n, mean c and squared
    deviation E: a mean m errs by E + n (m - c)^2 in its column."""
    n, c, deviation = analysis.valid_moments
    if deviation > target:
        return None

    def fits(step: float) -> bool:
        step = representable_step(analysis.mean, step)
        mean = quantise(analysis.mean, step) * step
        return deviation + float(n @ (mean - c) ** 2) <= target

    lo = start
    while not fits(lo):
        lo /= 2
        if lo < start / MEAN_STEP_SPAN:
            return None
    hi = lo
    while hi < start * MEAN_STEP_SPAN and fits(hi * 2):
        hi *= 2
    lo, hi = hi, hi * 2
    while hi / lo > MEAN_STEP_TOLERANCE:
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return representable_step(analysis.mean, lo)


def _blocks(stage: Stage, q_all: np.ndarray) -> tuple[runs.Layout | None, list, list]:
    """The layout, per-segment blocks and table-fitting cells of the levels ``q_all`` (``stage.coefs``'s layout)."""
    plan, lay = stage.plan, stage.layout
    if lay is not None and not q_all.any():  # decodes as the mean either way; empty dense segments are smaller
        blocks = [np.zeros((0, stage.ks), dtype=np.int64) for _ in stage.lengths]
        return None, blocks, blocks
    if lay is not None:
        bounds = np.cumsum(lay.counts)[:-1]
        blocks = np.split(q_all, bounds)
        return lay, blocks, list(zip(blocks, np.split(lay.col, bounds), np.split(lay.band, bounds), strict=True))
    split = bilinear.split_segments(q_all, stage.lengths)
    blocks = [q[: plan.kt] for q in split] if plan.kt is not None else [truncate_rows(q) for q in split]
    return None, blocks, blocks


def _fit_tables(stage: Stage, cells: list) -> tuple[tablemodel.TableModel, np.ndarray]:
    plan = stage.plan
    return tablemodel.fit(cells, stage.lengths, stage.ks, min(plan.n_p, tablemodel.N_BANDS), plan.n_g)


def rdo_tables(stage: Stage, levels: np.ndarray) -> np.ndarray:
    """The table of each of ``stage.coefs`` (its layout) under the table model fitted to ``levels`` (its
    dead-zone levels at some step, or rate–distortion ones): the bits :func:`rdo_quantise` weighs."""
    lay, _, cells = _blocks(stage, levels)
    model, gains = _fit_tables(stage, cells)
    if lay is not None:
        bounds = np.cumsum(lay.counts)[:-1]
        parts = zip(gains, np.split(lay.col, bounds), np.split(lay.band, bounds), strict=True)
        return np.concatenate([tablemodel.entry_tables(model, g, col, band) for g, col, band in parts])
    if stage.layout is not None:  # every level 0 (runs need none): any table
        return np.full(stage.coefs.shape, tablemodel.P_START, dtype=np.uint8)
    return tablemodel.segment_tables(model, gains, stage.lengths, stage.lengths)


def rdo_quantise(stage: Stage, step: float, tables: np.ndarray) -> tuple[np.ndarray, float]:
    """The levels of ``stage.coefs`` by rate–distortion (:func:`quantisation.rdo_levels` with weight
    RDO_WEIGHT, the bits under ``tables``, from :func:`rdo_tables`), and their squared error over all
    entries (:func:`coef_error`'s measure)."""
    q, error = rdo_levels(stage.coefs, step, tables, RDO_WEIGHT)
    return q, stage.outside + error


def finish(
    stage: Stage,
    step: float,
    header: Header,
    labels: list[str],
    tables: tablemodel.TableModel | None = None,
    levels: np.ndarray | None = None,
) -> Coded:
    """Quantise the coefficients with ``step`` (or take their ``levels``) and choose their tables.

    With ``tables`` (a block of a longer recording) only the segment gains are fitted.
    """
    plan = stage.plan
    step = stored_step(step)
    q_all = quantise(stage.coefs, step, plan.rounding) if levels is None else levels
    lay, blocks, cells = _blocks(stage, q_all)
    if tables is None:
        tables, gains = _fit_tables(stage, cells)
    else:
        gains = tablemodel.fit_gains(cells, stage.lengths, tables)
    return Coded(
        header=header,
        labels=labels,
        modelled=stage.analysis.modelled,
        mask=stage.analysis.valid,
        coef_step=float(step),
        ks=stage.ks,
        shape=stage.shape,
        tables=tables,
        segments=[Segment(int(n), g, q) for n, g, q in zip(stage.lengths, gains, blocks, strict=True)],
        flags=(FLAG_PAPER if plan.paper else 0) | (FLAG_RUNS if lay is not None else 0),
        layout_cache=lay,
        shared_chunks=stage.analysis.shared_chunks(labels),
    )


def reconstruct(coded: Coded) -> np.ndarray:
    """The decoder's (F, 3Pm) reconstruction of the modelled markers (kept in ``coded.synthesis``; read-only)."""
    if coded.synthesis is None:
        coded.synthesis = bilinear.synthesize_modelled(coded)
    return coded.synthesis
