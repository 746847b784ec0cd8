"""Mask-adaptive DCT runs: the trajectory basis of the identity shape basis on gappy data.

With the identity shape basis every coordinate is coded on its own, so its
trajectory inside a segment need not be transformed over the whole segment: the
valid runs of its marker (from ``MASK``) are transformed alone, each by the
orthonormal DCT-II of its own length (a shape-adaptive DCT). No coefficient
describes a missing sample, so gaps cost nothing and the error over the valid
samples is, by Parseval, exactly the coefficients' quantisation error.

File order of a segment's coefficients (spec §9): column k = 0 .. D-1 (x, y, z
of modelled marker k // 3), then the marker's valid runs inside the segment in
frame order, then the DCT index u = 0 .. n-1 of the run.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field

import numpy as np

from .. import threads
from ..coding.tablemodel import BAND_OF_RATIO, BAND_RESOLUTION_BITS
from ..motion import XYZ
from . import bases


@dataclass
class Layout:
    """Where the coefficients of consecutive segments sit, one entry per coefficient in file order.

    Attributes
    ----------
    col, frame, band
        Per coefficient: its column k, the frame of its run's sample u (counted
        from the first segment's first frame) and its band ``band_of(u, n)``.
    run_start, run_length
        Per run: offset of its first coefficient, and its length n.
    counts
        Coefficients per segment.
    """

    col: np.ndarray
    frame: np.ndarray
    band: np.ndarray
    run_start: np.ndarray
    run_length: np.ndarray
    counts: np.ndarray
    #: Built on first use by :meth:`by_length` and :meth:`positions`.
    length_groups: tuple[np.ndarray, list[tuple[int, int, int]]] | None = field(default=None, repr=False)
    flat_positions: tuple[int, np.ndarray] | None = field(default=None, repr=False)

    def positions(self, width: int) -> np.ndarray:
        """Each coefficient's sample as a flat index into a C-ordered (frames x ``width``) array,
        ``frame * width + col``, in the order of :meth:`by_length` (the order the transforms work
        in): one flat index is several times cheaper than a (frame, col) pair, and one index
        from samples to that order saves a pass through the file order."""
        if self.flat_positions is None or self.flat_positions[0] != width:
            order = self.by_length()[0]
            self.flat_positions = (width, self.frame[order] * width + self.col[order])
        return self.flat_positions[1]

    def by_length(self) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
        """The runs grouped by length, for one transform per length over contiguous memory.

        Returns ``order`` (the coefficients run by run, runs sorted by length, stable)
        and, per length n, ``(n, first, stop)``: ``order[first:stop]`` holds the
        coefficients of the runs of length n, one run after the other.
        """
        if self.length_groups is None:
            runs = np.argsort(self.run_length, kind="stable")
            lengths = self.run_length[runs]
            ends = np.cumsum(lengths)
            order = np.repeat(self.run_start[runs] - (ends - lengths), lengths) + np.arange(
                int(ends[-1]) if len(ends) else 0
            )
            sizes, first = np.unique(lengths, return_index=True)
            bounds = np.append(ends[first] - lengths[first], ends[-1] if len(ends) else 0)
            groups = [(int(n), int(a), int(b)) for n, a, b in zip(sizes, bounds[:-1], bounds[1:], strict=True)]
            self.length_groups = (order, groups)
        return self.length_groups


def layout(mask: np.ndarray, lengths: np.ndarray) -> Layout:
    """The layout of the segments of ``lengths`` covering the (sum(lengths), Pm) validity ``mask``."""
    from .kernels import run_layout

    lengths = np.asarray(lengths, dtype=np.int64)
    mask = np.ascontiguousarray(mask, dtype=np.bool_)
    if int(lengths.sum()) != mask.shape[0] or (lengths < 0).any():
        raise ValueError("the segment lengths do not cover the mask")
    n_coef = XYZ * int(np.count_nonzero(mask))
    col, frame, band, run_start, run_length = (np.empty(n_coef, dtype=np.int64) for _ in range(5))
    counts = np.empty(len(lengths), dtype=np.int64)
    coefficients = (col, frame, band, run_start, run_length, counts)
    n_runs = run_layout(mask, lengths, BAND_OF_RATIO, BAND_RESOLUTION_BITS, *coefficients)
    return Layout(col, frame, band, run_start[:n_runs].copy(), run_length[:n_runs].copy(), counts)


#: Runs up to this length are transformed by direct sums (:func:`bstcodec.model.kernels.dct_runs`), all
#: lengths in one call; longer ones by scipy's FFT-based DCT, one call per length.
SHORT_RUN = 32


@functools.cache
def _cosines() -> tuple[np.ndarray, np.ndarray]:
    """cos(pi k / (2 n)) for k < 4 n, n = 1 .. SHORT_RUN, one length after the other, and where
    each length's entries start (:func:`bstcodec.model.kernels.dct_runs`)."""
    sizes = 4 * np.arange(SHORT_RUN + 1)
    offsets = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    n = np.repeat(np.arange(SHORT_RUN + 1), sizes)
    k = np.arange(sizes.sum()) - np.repeat(offsets, sizes)
    return np.cos(np.pi * k / (2 * np.maximum(n, 1))), offsets


#: What a scipy transform costs per call besides its samples, in the multiply-adds of
#: :data:`bstcodec.model.bases.DCT_WORK_PER_SAMPLE` (about 20 us on a 2-core AMD EPYC): a gappy
#: recording's runs have a hundred lengths, each one call, which are worth a second thread.
TRANSFORM_CALL_WORK = 400_000


def analyse(x: np.ndarray, lay: Layout) -> np.ndarray:
    """The coefficients (file order) of the runs of ``x`` (frames x D): the DCT-II of every run."""
    grouped = np.ascontiguousarray(x, dtype=np.float64).reshape(-1)[lay.positions(x.shape[1])]
    _transform_grouped(grouped, lay, inverse=False)
    out = np.empty(len(grouped), dtype=np.float64)
    out[lay.by_length()[0]] = grouped
    return out


def synthesize_into(x: np.ndarray, q: np.ndarray, step: float, lay: Layout) -> None:
    """Write the runs of the quantised coefficients ``q`` (file order, step ``step``) into their
    samples of ``x`` (C-ordered frames x D): the inverse DCT of every run."""
    grouped = np.multiply(q[lay.by_length()[0]], step, dtype=np.float64)
    _transform_grouped(grouped, lay, inverse=True)
    x.reshape(-1)[lay.positions(x.shape[1])] = grouped


def _transform_grouped(grouped: np.ndarray, lay: Layout, inverse: bool) -> None:
    """Transform, in place, the runs of ``grouped`` (in :meth:`Layout.by_length` order): the short
    runs in one call, the others one length at a time (in parts on the codec's threads, by work)."""
    from .kernels import dct_runs

    groups = lay.by_length()[1]
    short = [g for g in groups if g[0] <= SHORT_RUN]
    if short:
        lengths, firsts, stops = (np.array(column, dtype=np.int64) for column in zip(*short, strict=True))
        dct_runs(grouped, lengths, firsts, stops, *_cosines(), inverse)
    long = groups[len(short) :]  # (the groups ascend by length: the short ones come first)

    def part(a: int, b: int) -> None:
        for n, first, stop in long[a:b]:
            bases.transform_in_place(grouped[first:stop].reshape(-1, n), inverse, axis=1)

    work = np.array([(stop - first) * bases.DCT_WORK_PER_SAMPLE + TRANSFORM_CALL_WORK for _, first, stop in long])
    threads.run_parts(part, len(long), int(work.sum()), work)
