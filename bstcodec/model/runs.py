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
    """The layout of the segments of ``lengths`` covering the (sum(lengths), Pm) validity ``mask``.

    Vectorised per segment: the runs of every marker (where its mask column rises and falls),
    listed for each of its three columns, then expanded to one entry per coefficient.
    """
    lengths = np.asarray(lengths, dtype=np.int64)
    mask = np.asarray(mask, dtype=np.bool_)
    if int(lengths.sum()) != mask.shape[0] or (lengths < 0).any():
        raise ValueError("the segment lengths do not cover the mask")
    n_markers = mask.shape[1]
    column_marker = np.arange(XYZ * n_markers) // XYZ
    parts, counts, first, n_coef = [], np.zeros(len(lengths), dtype=np.int64), 0, 0
    for s, length in enumerate(lengths.tolist()):
        edges = np.zeros((n_markers, length + 2), dtype=np.int8)
        edges[:, 1:-1] = mask[first : first + length].T
        rise = np.diff(edges, axis=1)
        marker, start = np.nonzero(rise == 1)  # the runs, marker after marker, each in frame order
        stop = np.nonzero(rise == -1)[1]
        per_column = np.bincount(marker, minlength=n_markers)[column_marker]
        column_first = np.cumsum(per_column) - per_column  # where column k's runs start
        marker_first = np.cumsum(per_column[::XYZ]) - per_column[::XYZ]  # and marker m's
        col = np.repeat(np.arange(XYZ * n_markers), per_column)  # each (column, run) in file order
        run = marker_first[col // XYZ] + np.arange(len(col)) - column_first[col]
        n, run_first = stop[run] - start[run], start[run] + first
        run_start = (np.cumsum(n) - n).astype(np.int64)
        u = np.arange(int(n.sum())) - np.repeat(run_start, n)  # each coefficient's index in its run
        band = np.zeros(len(u), dtype=np.int64)
        inner = u > 0
        band[inner] = BAND_OF_RATIO[(u[inner] << BAND_RESOLUTION_BITS) // np.repeat(n, n)[inner]]
        parts.append((np.repeat(col, n), np.repeat(run_first, n) + u, band, run_start + n_coef, n))
        counts[s] = len(u)
        n_coef += len(u)
        first += length
    col, frame, band, run_start, run_length = (
        np.concatenate([p[i] for p in parts]).astype(np.int64) if parts else np.zeros(0, dtype=np.int64)
        for i in range(5)
    )
    return Layout(col, frame, band, run_start, run_length, counts)


#: Runs up to this length are transformed by direct sums (:func:`_dct_short_runs`), each length in a
#: few array operations; longer ones by scipy's FFT-based DCT, one call per length.
SHORT_RUN = 32


@functools.cache
def _cosines() -> tuple[np.ndarray, np.ndarray]:
    """cos(pi k / (2 n)) for k < 4 n, n = 1 .. SHORT_RUN, one length after the other, and where
    each length's entries start (:func:`_dct_short_runs`)."""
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


def _dct_short_runs(runs: np.ndarray, inverse: bool) -> None:
    """The orthonormal DCT-II (eq. 10) of each row of ``runs`` (runs of one length n), or its
    inverse, in place, by direct sums: n^2 multiply-adds a run, cheaper for short runs than a
    library call per length.

    Θ_n[f][u] = c_u cos(pi (2 f + 1) u / (2 n)) is c_u times the entry (2 f + 1) u mod 4 n of the
    length's cosines (:func:`_cosines`). Each sum runs in index order (u, or f, ascending) from
    0.0, with c_u applied last, the same rounding wherever it runs.
    """
    n = runs.shape[1]
    cosines, offsets = _cosines()
    table = cosines[offsets[n] : offsets[n] + 4 * n]
    first_weight, weight = 1.0 / np.sqrt(n), np.sqrt(2.0 / n)
    held = runs.copy()
    index = np.arange(n)
    if inverse:  # x[f] = c_0 q[0] + sum over u >= 1 of c_u q[u] Θ
        acc = np.zeros_like(held)
        for u in range(1, n):
            acc += held[:, u : u + 1] * table[(2 * index + 1) * u % (4 * n)]
        runs[:] = first_weight * held[:, :1] + weight * acc
        return
    total = np.zeros(len(held))  # q[u] = c_u sum over f of x[f] Θ
    for f in range(n):
        total += held[:, f]
    runs[:, 0] = first_weight * total
    acc = np.zeros((len(held), n - 1))
    for f in range(n):
        acc += held[:, f : f + 1] * table[index[1:] * (2 * f + 1) % (4 * n)]
    runs[:, 1:] = weight * acc


def _transform_grouped(grouped: np.ndarray, lay: Layout, inverse: bool) -> None:
    """Transform, in place, the runs of ``grouped`` (in :meth:`Layout.by_length` order): the short
    runs in one call, the others one length at a time (in parts on the codec's threads, by work)."""
    groups = lay.by_length()[1]
    short = [g for g in groups if g[0] <= SHORT_RUN]
    for n, first, stop in short:
        _dct_short_runs(grouped[first:stop].reshape(-1, n), inverse)
    long = groups[len(short) :]  # (the groups ascend by length: the short ones come first)

    def part(a: int, b: int) -> None:
        for n, first, stop in long[a:b]:
            bases.transform_in_place(grouped[first:stop].reshape(-1, n), inverse, axis=1)

    work = np.array([(stop - first) * bases.DCT_WORK_PER_SAMPLE + TRANSFORM_CALL_WORK for _, first, stop in long])
    threads.run_parts(part, len(long), int(work.sum()), work)
