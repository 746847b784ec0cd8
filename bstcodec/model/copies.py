"""Repeated trajectories: samples that copy another marker's at a time lag (``COPY``, spec §17).

A recording assembled from overlapping windows of one capture, or a marker
stored under two labels, holds the same motion twice (up to a translation).
Byte-matching compressors (xz, zstd) find such repeats; a bilinear model codes
them twice. The encoder finds them (:func:`find`), leaves them out of the
model (they are missing in ``MASK``) and stores where each comes from
(:func:`payload`); the decoder copies the decoded source samples
(:meth:`Copies.apply`), so a copy has its source's error.

A copy c sets, for f = 0 .. count - 1,

    point[start + f, dst] = point[start + f + lag, src] + offset

where the destination samples are missing in ``MASK`` and the source samples
valid in it (so copies never chain and their order does not matter).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..coding.entropy import FIXED_TABLE, MAX_MAGNITUDE, SymbolReader, SymbolWriter, best_table
from ..errors import FormatError
from ..format.binary import ByteReader, ByteWriter
from ..format.values import COPY, whole_words
from ..motion import XYZ, finite_samples, valid_mask

#: Velocity grid (mm per frame) and length (frames) of the windows hashed to find copy candidates.
HASH_GRID_MM = 0.5
HASH_WINDOW = 8
#: A window is hashed only when some velocity reaches this many grid steps: slow windows all look alike.
ACTIVE_STEPS = 2
#: Velocities on the grid become one integer per frame, x + B y + B^2 z, exact in float64 once
#: clipped to MAX_GRID_STEPS (faster samples only share hash values more often).
FRAME_CODE_BASE = 4099
MAX_GRID_STEPS = 2**20
#: One window in HASH_SAMPLING (a power of two) is kept, chosen by its first frame's hash bits above
#: HASH_SAMPLING_SHIFT.
HASH_SAMPLING = 4
HASH_SAMPLING_SHIFT = 40
#: Hash values shared by more windows than this are ignored (bounds the candidate pairs).
MAX_BUCKET = 8
#: Matching windows a (destination, source, lag) candidate needs before it is checked sample by sample.
MIN_VOTES = 4
#: Shortest copy kept (frames): a copy's description costs a few bytes.
MIN_FRAMES = 50
#: Largest 3D distance (mm) between a sample and its copy's prediction (offset rounding included).
TOLERANCE_MM = 1e-3
#: Offsets are integers times this step (mm): its rounding error is far below any budget. Copies
#: farther than MAX_OFFSET steps (262 m) are not kept: differences of two offsets must fit a symbol.
OFFSET_STEP_MM = 2.0**-12
MAX_OFFSET = MAX_MAGNITUDE // 2
#: Copied samples a decoder fills per batch (its index arrays hold 32 bytes per sample).
APPLY_BATCH = 1 << 20
#: Fields per copy in the payload: destination, source, lag, start, count and the 3 offset integers.
N_FIELDS = 5 + XYZ
_HASH_SEED = 20261214


@dataclass(frozen=True)
class Copies:
    """Copies as parallel arrays (see the module docstring); ``offset`` is (n, 3) integers of ``step``."""

    dst: np.ndarray
    src: np.ndarray
    lag: np.ndarray
    start: np.ndarray
    count: np.ndarray
    offset: np.ndarray
    step: float = OFFSET_STEP_MM

    def __len__(self) -> int:
        return len(self.dst)

    def destinations(self, n_frames: int, n_markers: int) -> np.ndarray:
        """(F, P) boolean mask of the copied samples."""
        return self.coverage(n_frames, n_markers) > 0

    def coverage(self, n_frames: int, n_markers: int) -> np.ndarray:
        """(F, P) int32: how many copies fill each sample (built from the copies' edges, not per sample).

        Marker by marker in memory (the transpose of a marker-major array): the running sums run
        along contiguous rows, several times faster than numpy's sums down the frames of an (F, P) array.
        """
        edges = np.zeros((n_markers, n_frames + 1), dtype=np.int32)  # +1 where a copy starts, -1 after it ends
        np.add.at(edges, (self.dst, self.start), 1)
        np.add.at(edges, (self.dst, self.start + self.count), -1)
        return np.cumsum(edges[:, :-1], axis=1, dtype=np.int32).T

    def _samples(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Frame and marker of every copied sample and of its source."""
        n = int(self.count.sum())
        within = np.arange(n) - np.repeat(np.cumsum(self.count) - self.count, self.count)
        frames = np.repeat(self.start, self.count) + within
        return (
            frames,
            np.repeat(self.dst, self.count),
            frames + np.repeat(self.lag, self.count),
            np.repeat(self.src, self.count),
        )

    def apply(self, points: np.ndarray) -> np.ndarray:
        """Fill the copied samples of (F, P, 3) ``points`` in place from their sources; returns ``points``.

        Copies are applied in batches of about APPLY_BATCH samples (bounded temporaries). Raises
        :class:`FormatError` when a filled sample is not finite (offsets that overflow).
        """
        ends = np.cumsum(self.count)
        work = np.ascontiguousarray(points)
        rows = work.reshape(-1, points.shape[-1])  # (a view: one flat row index is cheaper than a pair)
        records = _records(rows)
        n_markers = points.shape[1]
        first = 0
        while first < len(self):
            stop = max(int(np.searchsorted(ends, (ends[first - 1] if first else 0) + APPLY_BATCH)), first + 1)
            part = self._slice(first, stop)
            frames, markers, src_frames, src_markers = part._samples()
            values = np.take(rows, src_frames * n_markers + src_markers, axis=0)
            values += np.repeat(part.offset * part.step, part.count, axis=0)
            if not np.isfinite(values).all():
                raise FormatError("copied samples are not finite (corrupt offsets)", chunk=COPY)
            np.put(records, frames * n_markers + markers, _records(values))
            first = stop
        if work is not points:  # (points not C-ordered: filled through a copy)
            points[...] = work
        return points

    def _slice(self, a: int, b: int) -> Copies:
        return Copies(
            self.dst[a:b], self.src[a:b], self.lag[a:b], self.start[a:b], self.count[a:b], self.offset[a:b], self.step
        )


def _records(rows: np.ndarray) -> np.ndarray:
    """The rows of a C-ordered 2-D array as a 1-D array of one opaque record each (a view): numpy
    takes and puts whole records several times faster than it indexes rows of three numbers."""
    return rows.reshape(-1).view(np.dtype((np.void, rows.shape[1] * rows.itemsize)))


def _window_hashes(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Frame, marker and hash of the sampled active windows of velocities on the hash grid.

    A window is kept by the content of its first frame (1 in HASH_SAMPLING), so
    a window and its copy are kept or dropped together, and only kept windows
    are hashed (:func:`bstcodec.model.kernels.window_hashes`).
    """
    from .kernels import window_hashes

    n = max(points.shape[0] - HASH_WINDOW, 0) * points.shape[1]
    frame, marker, h = (np.empty(n, dtype=np.int64) for _ in range(3))
    weights = np.random.default_rng(_HASH_SEED).integers(1, 2**62, size=HASH_WINDOW + 1) | 1
    grid = (HASH_GRID_MM, float(MAX_GRID_STEPS), float(ACTIVE_STEPS), float(FRAME_CODE_BASE))
    sampling = (HASH_SAMPLING, HASH_SAMPLING_SHIFT)
    found = window_hashes(np.asarray(points, dtype=np.float64), weights, *grid, *sampling, frame, marker, h)
    return frame[:found], marker[:found], h[:found]


def _candidates(points: np.ndarray) -> list[tuple[int, int, int]]:
    """(destination, source, lag) triples whose windows match often enough, most votes first."""
    n_frames, n_markers, _ = points.shape
    frame, marker, h = _window_hashes(points)
    if len(h) < 2:
        return []
    from ..coding.kernels import unique_counts
    from .kernels import radix_order

    order = radix_order(h.view(np.uint64))  # equal hashes together (every pair inside a bucket is formed)
    h, frame, marker = h[order], frame[order], marker[order]
    first = np.r_[True, h[1:] != h[:-1]]
    bucket = np.cumsum(first) - 1
    size = np.bincount(bucket)[bucket]
    usable = size <= MAX_BUCKET
    keys = []
    for d in range(1, MAX_BUCKET):
        a = np.flatnonzero((bucket[:-d] == bucket[d:]) & usable[:-d])
        if not a.size:
            break
        b = a + d
        later = marker[b] * n_frames + frame[b] > marker[a] * n_frames + frame[a]  # the destination
        dst = np.where(later, marker[b], marker[a])
        src = np.where(later, marker[a], marker[b])
        lag = np.where(later, frame[a] - frame[b], frame[b] - frame[a])
        keys.append((dst * n_markers + src) * (2 * n_frames) + lag + n_frames)
    if not keys:
        return []
    space = n_markers * n_markers * 2 * n_frames
    values, votes = unique_counts(np.concatenate(keys), max(space - 1, 0).bit_length())
    values = values[np.argsort(-votes, kind="stable")][: np.count_nonzero(votes >= MIN_VOTES)]
    pair, lag = np.divmod(values, 2 * n_frames)
    dst, src = np.divmod(pair, n_markers)
    return [(int(d), int(s), int(g) - n_frames) for d, s, g in zip(dst, src, lag, strict=True)]


def _matches(points: np.ndarray, dst: int, src: int, lag: int) -> list[tuple[int, int, np.ndarray]]:
    """(start, count, offset integers) of the stretches where ``dst`` copies ``src`` at ``lag``."""
    from .kernels import copy_stretches

    n_frames = points.shape[0]
    lo, hi = max(0, -lag), min(n_frames, n_frames - lag)
    if hi - lo < MIN_FRAMES:
        return []
    d = points[lo:hi, dst] - points[lo + lag : hi + lag, src]
    most = (hi - lo) // MIN_FRAMES + 1  # stretches are disjoint and at least MIN_FRAMES long
    starts, counts = np.empty(most, dtype=np.int64), np.empty(most, dtype=np.int64)
    offsets = np.empty((most, XYZ), dtype=np.int64)
    found = copy_stretches(d, TOLERANCE_MM**2, MIN_FRAMES, OFFSET_STEP_MM, MAX_OFFSET, starts, counts, offsets)
    return [(lo + int(starts[i]), int(counts[i]), offsets[i].copy()) for i in range(found)]


def find(points: np.ndarray) -> Copies | None:
    """Copies in (F, P, 3) ``points`` (mm, NaN missing), or ``None`` when there are none.

    Candidates come from matching hashes of velocity windows (one pass, no
    pairwise correlation); each is then checked sample by sample. Greedy, most
    votes first: a copy is kept when its samples are neither copied already
    nor a kept copy's source, and its source samples are not copied; a marker
    repeating itself copies at most ``|lag|`` frames (the rest would copy copies).
    """
    n_frames, n_markers, _ = points.shape
    if n_frames <= max(MIN_FRAMES, HASH_WINDOW) or n_markers == 0:
        return None
    shown = finite_samples(points) & ~valid_mask(points)
    if shown.any():  # finite samples the codec counts as missing (C3D's exact (0, 0, 0)): neither copy nor source
        points = points.copy()
        points[shown] = np.nan
    with np.errstate(over="ignore", invalid="ignore"):  # huge coordinates: their differences overflow, no match
        return _find(points)


def _find(points: np.ndarray) -> Copies | None:
    """:func:`find` for a recording long enough to hold a copy."""
    n_frames, n_markers, _ = points.shape
    copied = np.zeros((n_frames, n_markers), dtype=bool)
    source = np.zeros((n_frames, n_markers), dtype=bool)
    kept = []
    for dst, src, lag in _candidates(points):
        lo, hi = max(0, -lag), min(n_frames, n_frames - lag)
        if copied[lo:hi, dst].all():
            continue
        for start, count, offset in _matches(points, dst, src, lag):
            if dst == src:  # a repeat within one marker: the destination must not reach its own source
                count = min(count, abs(lag))
            rows, src_rows = slice(start, start + count), slice(start + lag, start + lag + count)
            if count < MIN_FRAMES or copied[rows, dst].any() or source[rows, dst].any() or copied[src_rows, src].any():
                continue
            copied[rows, dst] = True
            source[src_rows, src] = True
            kept.append((dst, src, lag, start, count, offset))
    if not kept:
        return None
    kept.sort(key=lambda c: (c[0], c[3]))
    fields = [np.array([c[i] for c in kept], dtype=np.int64) for i in range(5)]
    return Copies(*fields, offset=np.array([c[5] for c in kept], dtype=np.int64))


# --------------------------------------------------------------------------- payload


def _fields(c: Copies) -> np.ndarray:
    """(N_FIELDS, n) integers stored per copy, before differencing."""
    return np.vstack([c.dst, c.src - c.dst, c.lag, c.start, c.count, c.offset.T])


def payload(c: Copies) -> bytes:
    """``f64 step | symbol block``: n, the field tables, then each field's differences from the previous copy."""
    diffs = np.diff(_fields(c), axis=1, prepend=0)
    tables = [best_table(row) for row in diffs]
    w = ByteWriter()
    w.f64(c.step)
    s = SymbolWriter()
    s.add([len(c)], FIXED_TABLE)
    s.add(tables, FIXED_TABLE)
    for row, table in zip(diffs, tables, strict=True):
        s.add(row, table)
    w.raw(s.getvalue())
    return w.getvalue()


def read(data: bytes, offset: int, n_frames: int, valid: np.ndarray, words: bool = False) -> Copies:
    """Parse and check a ``COPY`` payload against the (F, P) validity of ``MASK``.

    Raises :class:`FormatError` unless every copy lies inside the recording,
    its destination samples are missing in ``MASK`` and covered once, and its
    source samples are valid.
    """
    r = ByteReader(data, offset, COPY)
    step = r.finite("copy offset step", positive=True)
    s = SymbolReader(r, words)
    n_markers = valid.shape[1]
    n = int(s.read(1, FIXED_TABLE, "copy count")[0])
    if not 1 <= n <= n_frames * n_markers:
        raise r.error(f"{n} copies for {n_frames} frames x {n_markers} markers")
    tables = s.read(N_FIELDS, FIXED_TABLE, "copy tables")
    fields = np.vstack([np.cumsum(s.read(n, int(t), "copies")) for t in tables])
    s.finish("COPY symbols")
    r.expect_end("COPY chunk")
    dst, src, lag, start, count = fields[0], fields[1] + fields[0], fields[2], fields[3], fields[4]
    inside = (
        (dst >= 0) & (dst < n_markers) & (src >= 0) & (src < n_markers) & (count >= 1)
        & (start >= 0) & (start + count <= n_frames) & (start + lag >= 0) & (start + lag + count <= n_frames)
    )  # fmt: skip
    if not inside.all():
        raise r.error(f"copy {int(np.argmin(inside))} lies outside the recording")
    if int(count.sum()) > n_frames * n_markers:
        raise r.error("copies cover more samples than the recording holds")
    copies = Copies(dst, src, lag, start, count, fields[5:].T.copy(), step)
    if not np.isfinite(copies.offset * step).all():
        raise r.error("copy offsets are not finite")
    cover = copies.coverage(n_frames, n_markers)
    if (cover > 1).any() or (valid & (cover > 0)).any():
        raise r.error("copy destinations must be missing in MASK and copied once")
    seen = np.zeros((n_markers, n_frames + 1), dtype=np.int32)  # marker-major, as in Copies.coverage
    np.cumsum(np.ascontiguousarray(valid.T), axis=1, dtype=np.int32, out=seen[:, 1:])
    if ((seen[src, start + lag + count] - seen[src, start + lag]) != count).any():
        raise r.error("copy sources must be valid in MASK")
    return copies


def of_file(parsed) -> Copies | None:
    """The checked copies of a parsed file (:class:`bitstream.ParsedFile`), or ``None`` without ``COPY``."""
    found = [c for c in parsed.chunks if c.type == COPY]
    if not found:
        return None
    coded = parsed.coded
    valid = np.zeros((coded.header.n_frames, coded.header.n_markers), dtype=bool)
    valid[:, coded.modelled] = coded.mask
    return read(found[0].payload, found[0].offset, coded.header.n_frames, valid, whole_words(coded.header.format_major))


def without(points: np.ndarray, copies: Copies | None) -> np.ndarray:
    """``points`` with the copied samples missing (what the model codes); ``points`` itself without copies."""
    if copies is None:
        return points
    out = points.copy()
    out[copies.destinations(*points.shape[:2])] = np.nan
    return out
