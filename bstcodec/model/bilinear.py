"""The bilinear spatiotemporal model: S ≈ mean + Θ C Bᵀ, per DCT segment.

Analysis (encoder): gap filling, PCA shape basis, DCT coefficients and the
Parseval error tables used to choose model sizes without reconstructing.
Synthesis (decoder): rebuild the points from a :class:`~bstcodec.format.values.Coded`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .. import threads
from ..coding.entropy import MAX_MAGNITUDE
from ..errors import FormatError
from ..format.values import FLAG_RUNS, SHAPE_IDENTITY, Coded
from ..motion import XYZ, valid_mask
from . import bases, runs

#: Samples over which a gap's end velocities are measured (:func:`fill_gaps`),
#: and the columns filled at a time.
SLOPE_SAMPLES = 2
FILL_COLUMN_BATCH = 8
#: A reconstruction bounded in magnitude below this is finite (far below the largest float64, 2**1024:
#: rounding cannot cross it); above it, :func:`synthesize` checks it sample by sample.
FINITE_BOUND = 2.0**1000
#: Frames at a time in a pass over the samples that should not copy the recording (:attr:`Analysis.valid_moments`).
MOMENT_ROWS = 4096


@dataclass
class Analysis:
    """A recording prepared for modelling.

    Attributes
    ----------
    x
        (F, 3Pm) coordinates of the modelled markers, gaps filled.
    valid
        (F, Pm) validity of each modelled sample.
    modelled
        Indices of the markers with at least one valid sample.
    """

    x: np.ndarray
    valid: np.ndarray
    modelled: np.ndarray

    @property
    def n_frames(self) -> int:
        return self.x.shape[0]

    @property
    def dim(self) -> int:
        return self.x.shape[1]

    @cached_property
    def valid_coords(self) -> np.ndarray:
        """(F, 3Pm) validity per coordinate."""
        return np.repeat(self.valid, XYZ, axis=1)

    @cached_property
    def n_valid(self) -> int:
        return int(self.valid.sum())

    @cached_property
    def mean(self) -> np.ndarray:
        return self.x.mean(axis=0) if self.n_frames else np.zeros(self.dim)

    @cached_property
    def valid_moments(self) -> tuple[np.ndarray, np.ndarray, float]:
        """(valid count, valid mean) per column, and the squared deviation from those means summed over
        every valid sample: two passes over MOMENT_ROWS frames at a time (no copy of the recording)."""
        x, valid = self.x, self.valid_coords
        n = valid.sum(axis=0).astype(np.float64)
        total = np.zeros(self.dim)
        for a in range(0, self.n_frames, MOMENT_ROWS):
            total += np.where(valid[a : a + MOMENT_ROWS], x[a : a + MOMENT_ROWS], 0.0).sum(axis=0)
        c = np.divide(total, n, out=np.zeros_like(total), where=n > 0)
        deviation = 0.0
        for a in range(0, self.n_frames, MOMENT_ROWS):
            d = np.where(valid[a : a + MOMENT_ROWS], x[a : a + MOMENT_ROWS] - c, 0.0)
            deviation += float(np.einsum("ij,ij->", d, d))
        return n, c, deviation

    @cached_property
    def centred(self) -> np.ndarray:
        """``x - mean`` (read-only: the PCA, the solver and the grouped bases share it)."""
        return self.x - self.mean

    @cached_property
    def pca(self) -> tuple[np.ndarray, np.ndarray]:
        """(energy, basis) of the centred data, see :func:`bases.pca`."""
        return bases.pca(self.centred)

    def runs_layout(self, lengths: np.ndarray) -> runs.Layout:
        """The mask-adaptive runs of segments of ``lengths`` (cached per segmentation)."""
        cache = self.__dict__.setdefault("_runs_layout", {})
        key = tuple(int(n) for n in lengths)
        if key not in cache:
            cache[key] = runs.layout(self.valid, lengths)
        return cache[key]

    def grouped_pca(
        self, groups: tuple[int, ...], sources: tuple[int, ...] | None = None
    ) -> list[tuple[np.ndarray, np.ndarray]]:
        """(energy, basis) of each group of ``groups[g]`` consecutive markers (cached per grouping).

        With ``sources`` (0, or s > 0: group g uses group g - s's basis), a basis
        is the PCA of the stacked data of every group that uses it; its users get
        the same entry.
        """
        cache = self.__dict__.setdefault("_grouped_pca", {})
        key = (groups, sources)
        if key not in cache:
            bounds = XYZ * np.cumsum([0, *groups])
            centred = self.centred
            owner = np.arange(len(groups)) - np.asarray(sources or [0] * len(groups), dtype=np.int64)
            scatter = [centred[:, a:b].T @ centred[:, a:b] for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
            users = {int(o): np.flatnonzero(owner == o) for o in set(owner)}
            pcas = {o: bases.pca_of_scatter(sum(scatter[u] for u in us)) for o, us in users.items()}
            cache[key] = [pcas[int(o)] for o in owner]
        return cache[key]

    def grouped_coefs(
        self, groups: tuple[int, ...], sources: tuple[int, ...] | None, lengths: np.ndarray
    ) -> list[np.ndarray]:
        """Per group, the transform (segments of ``lengths``) of its centred data on its exact basis.

        Group g's entry is ``transform((x - mean)[:, group g] @ vectors_g)``, with the
        basis of :meth:`grouped_pca` (cached per grouping and segmentation).
        """
        cache = self.__dict__.setdefault("_grouped_coefs", {})
        key = (groups, sources, tuple(int(n) for n in lengths))
        if key not in cache:
            bounds = XYZ * np.cumsum([0, *groups])
            centred = self.centred
            cache[key] = [
                transform(centred[:, bounds[g] : bounds[g + 1]] @ vectors, lengths)
                for g, (_, vectors) in enumerate(self.grouped_pca(groups, sources))
            ]
        return cache[key]

    def shared_chunks(self, labels: list[str]) -> dict[str, bytes]:
        """Where the encoder keeps the chunks every candidate coded from this analysis with
        ``labels`` shares (the mask is this analysis's): one dict per label list."""
        cache = self.__dict__.setdefault("_shared_chunks", {})
        return cache.setdefault(tuple(labels), {})

    def with_model(self, mean: np.ndarray, pca: tuple[np.ndarray, np.ndarray]) -> Analysis:
        """This block of a longer recording, with the recording's mean and PCA."""
        block = Analysis(self.x, self.valid, self.modelled)
        block.__dict__["mean"] = mean
        block.__dict__["pca"] = pca
        return block

    def refilled(self, reconstruction: np.ndarray) -> Analysis:
        """Return a copy whose missing samples are replaced by ``reconstruction`` (F, 3Pm)."""
        x = np.where(self.valid_coords, self.x, reconstruction)
        return Analysis(x, self.valid, self.modelled)

    def squared_error(self, reconstruction: np.ndarray) -> float:
        """Sum over valid samples of the squared 3D distance to ``reconstruction``."""
        diff = np.where(self.valid_coords, reconstruction - self.x, 0.0)
        return float(np.einsum("ij,ij->", diff, diff))


def analyse(
    points: np.ndarray,
    modelled: np.ndarray | None = None,
    fallback: np.ndarray | None = None,
    *,
    smooth: bool = True,
) -> Analysis:
    """Select the modelled markers and fill their gaps in time (:func:`fill_gaps`).

    A block-wise encoder passes the recording's ``modelled`` markers and, for
    those with no valid sample in the block, ``fallback`` positions (P x 3).
    The bilinear fit later refines the fill (fit, fill, refit). ``smooth``
    False fills by linear interpolation (the study's fixed, plain fill).
    """
    valid = valid_mask(points)
    if modelled is None:
        modelled = np.flatnonzero(valid.any(axis=0))
    valid = valid[:, modelled]
    x = np.array(points[:, modelled, :], dtype=np.float64)
    empty = ~valid.any(axis=0)
    if empty.any():
        x[:, empty] = fallback[modelled[empty]] if fallback is not None else 0.0
    x = x.reshape(points.shape[0], -1)
    ok = np.repeat(valid | empty, XYZ, axis=1)
    if not ok.all():
        x = fill_gaps(x, ok, smooth=smooth)
    return Analysis(x, valid, modelled)


def fill_gaps(x: np.ndarray, ok: np.ndarray, *, smooth: bool = True) -> np.ndarray:
    """Fill the samples of each column of ``x`` where ``ok`` is False (every column has one True).

    Inside a gap: the cubic Hermite curve between the valid samples that bound
    it, with the end velocities of the valid trajectory (differences over up to
    SLOPE_SAMPLES samples; the chord's slope when no neighbour is valid). The
    fill is smooth (C1) at both ends, so it costs the DCT fewer high
    frequencies than straight lines would (``smooth`` False: the chord's slope
    at both ends, i.e. linear interpolation). Before the first and after the last
    valid sample a column holds its nearest valid value.
    """
    out = x.copy()
    gappy = np.flatnonzero(~ok.all(axis=0))
    for c in range(0, len(gappy), FILL_COLUMN_BATCH):  # bounds the index arrays
        cols = gappy[c : c + FILL_COLUMN_BATCH]
        out[:, cols] = _fill_columns(x[:, cols], ok[:, cols], smooth)
    return out


def _fill_columns(x: np.ndarray, ok: np.ndarray, smooth: bool) -> np.ndarray:
    n = x.shape[0]
    idx = np.arange(n)[:, None]
    prev = np.maximum.accumulate(np.where(ok, idx, -1), axis=0)
    after = np.flip(np.minimum.accumulate(np.flip(np.where(ok, idx, n), axis=0), axis=0), axis=0)
    out = x.copy()
    i, j = np.nonzero(~ok & (prev >= 0) & (after < n))
    a, b = prev[i, j], after[i, j]
    h = (b - a).astype(np.float64)
    ya, yb = x[a, j], x[b, j]
    chord = (yb - ya) / h
    va, vb = chord.copy(), chord.copy()
    use_a = use_b = np.ones(len(i), dtype=bool)
    for d in range(1, SLOPE_SAMPLES + 1 if smooth else 1):  # the widest valid run beside each end wins
        ia, ib = np.maximum(a - d, 0), np.minimum(b + d, n - 1)
        use_a = use_a & (a - d >= 0) & ok[ia, j]
        use_b = use_b & (b + d < n) & ok[ib, j]
        va = np.where(use_a, (ya - x[ia, j]) / d, va)
        vb = np.where(use_b, (x[ib, j] - yb) / d, vb)
    t = (i - a) / h
    t2, t3 = t * t, t * t * t
    out[i, j] = (2 * t3 - 3 * t2 + 1) * ya + (t3 - 2 * t2 + t) * h * va + (3 * t2 - 2 * t3) * yb + (t3 - t2) * h * vb
    i, j = np.nonzero(~ok & (prev < 0))
    out[i, j] = x[after[i, j], j]
    i, j = np.nonzero(~ok & (after >= n))
    out[i, j] = x[prev[i, j], j]
    return out


def segment_lengths(n_frames: int, length: int) -> np.ndarray:
    """Split ``n_frames`` into segments of ``length`` frames (the last may be shorter)."""
    full, rest = divmod(n_frames, length)
    lengths = [length] * full + ([rest] if rest else [])
    return np.array(lengths, dtype=np.int64)


def equal_runs(lengths: np.ndarray) -> list[tuple[int, int, int, int]]:
    """Group consecutive segments of equal length.

    Returns
    -------
    list of (first_segment, n_segments, length, first_frame)
    """
    lengths = np.asarray(lengths)
    # A handful of runs, of a few to thousands of segments: found by numpy, listed in Python.
    bounds = [0, *(np.flatnonzero(lengths[1:] != lengths[:-1]) + 1).tolist(), len(lengths)] if len(lengths) else [0]
    runs, frame = [], 0
    for start, stop in zip(bounds[:-1], bounds[1:], strict=True):
        n, length = stop - start, int(lengths[start])
        runs.append((start, n, length, frame))
        frame += n * length
    return runs


def transform(w: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """DCT-II of each segment of ``w`` (F x K) along time; ``lengths`` sum to F.

    Returns a new F x K array in the same layout: the rows of segment s hold its
    DCT coefficients u = 0 .. L_s - 1.
    """
    out = np.array(w, dtype=np.float64, order="C")  # transformed in place, a run of equal segments at a time
    if w.shape[1] == 0:
        return out
    for _, n, length, frame in equal_runs(lengths):
        bases.dct_in_place(out[frame : frame + n * length].reshape(n, length, w.shape[1]), axis=1)
    return out


def split_segments(c: np.ndarray, lengths: np.ndarray) -> list[np.ndarray]:
    """Views of the per-segment blocks of an array in :func:`transform` layout."""
    return np.split(c, np.cumsum(lengths)[:-1], axis=0)


def synthesize_modelled(coded: Coded, segments: range | None = None) -> np.ndarray:
    """Reconstruct the modelled coordinates (frames of ``segments`` x 3Pm)."""
    segments = range(len(coded.segments)) if segments is None else segments
    if coded.flags & FLAG_RUNS:
        return _synthesize_runs(coded, segments)
    chosen = coded.segments[segments.start : segments.stop]
    identity = coded.shape.kind == SHAPE_IDENTITY
    ks, mean = coded.ks, coded.shape.mean()
    # Θ (q Δ) Bᵀ + mean = [Θ q, 1] [Δ Bᵀ; mean]: the step and the mean are folded into the (small) basis.
    scaled = None if identity else np.vstack([coded.coef_step * coded.shape_basis()[:, :ks].T, mean])
    parts = []
    for first, n, length, _ in equal_runs(np.array([s.length for s in chosen], dtype=np.int64)):
        # Segment, time, component: each segment's coefficients fill its first rows, zero-padded to the
        # length; the last column, of ones, carries the mean through the product. (Each entry written
        # once: no zero fill of the whole stack first.)
        stack = np.empty((n, length, ks + 1))
        stack[:, :, ks] = 1.0
        for i in range(n):
            q = chosen[first + i].q
            stack[i, : q.shape[0], :ks] = q
            stack[i, q.shape[0] :, :ks] = 0.0
        w = stack.reshape(n * length, ks + 1)
        bases.idct_in_place(stack[:, :, :ks], axis=1)
        if identity:
            x = np.multiply(w[:, :ks], coded.coef_step)
            x += mean
        else:
            x = threads.matmul(w, scaled)
        parts.append(x)
    if not parts:
        return np.zeros((0, coded.dim))
    return parts[0] if len(parts) == 1 else np.concatenate(parts, axis=0)


def _synthesize_runs(coded: Coded, segments: range) -> np.ndarray:
    """Mask-adaptive runs: each valid run of each coordinate is the inverse DCT of its coefficients.

    Missing samples (which no coefficient describes) come out as the mean.
    """
    starts = coded.segment_starts()
    lengths = coded.segment_lengths[segments.start : segments.stop]
    f0 = int(starts[segments.start]) if len(lengths) else 0
    n_frames = int(lengths.sum())
    whole = len(lengths) == len(coded.segments)
    lay = coded.runs_layout() if whole else runs.layout(coded.mask[f0 : f0 + n_frames], lengths)
    chosen = coded.segments[segments.start : segments.stop]
    q = np.concatenate([s.q for s in chosen]) if chosen else np.zeros(0)
    x = np.zeros((n_frames, coded.dim))
    runs.synthesize_into(x, q, coded.coef_step, lay)
    x += coded.shape.mean()
    return x


def magnitude_bound(coded: Coded, longest: int) -> float:
    """A bound on the magnitude of every coordinate :func:`synthesize_modelled` gives ``coded``
    (segments or runs of at most ``longest`` frames); inf or NaN when the steps or basis are not finite.

    A decoded coefficient is at most MAX_MAGNITUDE steps; the inverse DCT of length L multiplies the
    largest by at most sqrt(2 L) (L coefficients, each |Θ_L[f][u]| <= sqrt(2 / L)); the product with
    Δ Bᵀ by at most the largest row sum of |Δ B|; then the mean adds. Costs O(D Ks), not a pass
    over the reconstruction.
    """
    with np.errstate(over="ignore", invalid="ignore"):  # (a hostile step or basis: the bound is inf or NaN)
        rows = 1.0 if coded.shape.kind == SHAPE_IDENTITY else np.abs(coded.shape_basis()[:, : coded.ks]).sum(axis=1)
        mean = float(np.abs(coded.shape.mean()).max(initial=0.0))
    # In Python floats, which overflow to inf silently.
    spread = abs(float(coded.coef_step)) * float(np.max(rows, initial=0.0))
    return math.sqrt(2 * longest) * MAX_MAGNITUDE * spread + mean


def synthesize(coded: Coded, segments: range | None = None) -> np.ndarray:
    """Reconstruct (F', P, 3) points in mm with NaN for missing samples.

    Raises :class:`FormatError` if the reconstruction is not finite (corrupt
    steps or coefficients).
    """
    segments = range(len(coded.segments)) if segments is None else segments
    starts = coded.segment_starts()
    f0 = int(starts[segments.start])
    f1 = int(starts[segments.stop - 1] + coded.segments[segments.stop - 1].length)
    n_frames, n_markers = f1 - f0, coded.header.n_markers
    if not coded.n_modelled:
        return np.full((n_frames, n_markers, XYZ), np.nan)
    kept = coded.synthesis is not None and segments == range(len(coded.segments))
    x = coded.synthesis if kept else synthesize_modelled(coded, segments)
    longest = max(s.length for s in coded.segments[segments.start : segments.stop])
    surely_finite = magnitude_bound(coded, longest) < FINITE_BOUND  # (False when the bound is NaN)
    if not surely_finite and not np.isfinite(x).all():
        raise FormatError("the reconstruction is not finite (corrupt steps or coefficients)")
    x = x.reshape(n_frames, coded.n_modelled, XYZ)
    if coded.n_modelled == n_markers:  # modelled markers are all markers, in order
        out = x.copy() if kept else x  # the kept synthesis is not changed
    else:
        out = np.full((n_frames, n_markers, XYZ), np.nan)
        out[:, coded.modelled] = x
    # The modelled markers' missing samples: usually a few rows of 3, cheaper by index than by mask;
    # one flat index of (frame, marker) rows is several times cheaper than a pair of indices.
    missing = np.flatnonzero(~coded.mask[f0:f1])
    rows = missing // coded.n_modelled * n_markers + coded.modelled[missing % coded.n_modelled]
    out = np.ascontiguousarray(out)  # (a no-op: the reshape below is then a view)
    out.reshape(-1, XYZ)[rows] = np.nan
    return out
