"""Exactness on top of the lossy model: lossless points, and a bound on every sample's error.

``EXAC`` (``spec/bst-format.md`` §14) holds integer residuals of the valid
samples against the decoded bilinear model, in the source's own units:

- kind 0, lossless lattice: the source stored integers r times a quantum q
  (integer C3D: POINT:SCALE); the model predicts ``round(x̂ / q)``;
- kind 1, lossless float32: the source stored float32 values (float C3D);
  the model predicts the nearest float32 of x̂ (as an order-preserving integer);
- kind 2, maximum error: only the samples farther than a bound from the
  original get a correction of a few steps of ``2 bound / sqrt(3)`` per axis;
- kind 3, lossless float32 lattice: the source stored the float32 nearest to
  integers r times q (a float C3D written from integers times POINT:SCALE):
  predicted as kind 0, stored as ``float32(r q)``.

Decoders may compute x̂ with different floating-point rounding; where a
prediction's rounding could go either way (x̂ within TIE_EPS of a rounding
boundary) the encoder lists the sample and decoders round it down instead, so
the reconstruction is exact on every platform.
"""

from __future__ import annotations

import math

import numpy as np

from ..coding.channels import float32_to_ordered, ordered_to_float32, same_bits
from ..coding.entropy import FIXED_TABLE, MAX_MAGNITUDE, N_TABLES, SymbolReader, SymbolWriter, best_table, best_tables
from ..errors import InputError
from ..format.binary import ByteReader, ByteWriter
from ..format.values import FLOAT32_LATTICE_MAJOR, FORMAT_MAJOR, whole_words
from ..motion import XYZ

EXACT = "EXAC"
KIND_LATTICE = 0
KIND_FLOAT32 = 1
KIND_MAX_ERROR = 2
KIND_FLOAT32_LATTICE = 3
KINDS = (KIND_LATTICE, KIND_FLOAT32, KIND_MAX_ERROR, KIND_FLOAT32_LATTICE)
#: The kinds whose prediction is the integer nearest x / q.
LATTICE_KINDS = (KIND_LATTICE, KIND_FLOAT32_LATTICE)
#: Kind byte flag (kinds 0, 1 and 3, format 4.0): residuals too large for a symbol follow the symbol
#: block as escapes (a float32 coordinate whose prediction lies across zero is billions of steps away).
ESCAPES = 0x80
#: An escaped residual's magnitude (two ordered float32 values, or two lattice integers, differ by less).
ESCAPE_LIMIT = 1 << 34
#: A prediction within this fraction of a step (or float32 spacing) of a rounding
#: boundary is listed as a tie and rounded down by every decoder.
TIE_EPS = 1e-3
#: Correction steps are this much finer than 2 * bound / sqrt(3), so that float
#: rounding in decoders cannot push a corrected sample over the bound.
BOUND_MARGIN = 1e-6
#: Lattice integers must fit in this magnitude, and decoded predictions (x / q) in this one.
LATTICE_LIMIT = 1 << 30
PREDICTION_LIMIT = 2.0**52


def _valid_coords(points: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """(N, 3) coordinates of the valid samples, in (frame, marker) order."""
    return points[valid]


# --------------------------------------------------------------------------- source storage


def source_storage(points_mm: np.ndarray, valid: np.ndarray, mm_per_unit: float, scale: float | None):
    """(kind, quantum) that reproduces the source's stored values exactly.

    An integer C3D's points are integers times POINT:SCALE (kind 0); a float C3D's
    (negative POINT:SCALE) may be the float32 values of such integers times its
    magnitude (kind 3, as a float C3D converted from an integer one holds), else any
    float32 values (kind 1). Raises :class:`InputError` when the points are none of these.
    """
    coords = _valid_coords(points_mm, valid)
    units = coords / mm_per_unit
    if scale is not None and scale != 0 and math.isfinite(scale):
        q = abs(scale)
        r = np.round(units / q)
        r = np.where(np.abs(r) < LATTICE_LIMIT, r, 0).astype(np.int64).astype(np.float64)  # as decoded: no -0
        if np.abs(r).max(initial=0) < LATTICE_LIMIT:
            if scale > 0 and same_bits(r * q * mm_per_unit, coords):
                return KIND_LATTICE, float(q)
            with np.errstate(over="ignore"):
                on_float32_lattice = same_bits(_values(KIND_FLOAT32_LATTICE, r, q) * mm_per_unit, coords)
            if on_float32_lattice:
                return KIND_FLOAT32_LATTICE, float(q)
    f32 = units.astype(np.float32)
    if same_bits(f32.astype(np.float64) * mm_per_unit, coords):
        return KIND_FLOAT32, 0.0
    raise InputError(
        "--lossless needs points stored as integers times POINT:SCALE or as float32 values "
        "(this recording holds other floating-point values)"
    )


# --------------------------------------------------------------------------- predictions


def _lattice_prediction(x: np.ndarray, q: float) -> tuple[np.ndarray, np.ndarray]:
    """(integer prediction, tie mask): round(x / q), ties where x / q is near k + 1/2."""
    s = x / q
    frac = s - np.floor(s)
    tie = np.abs(frac - 0.5) < TIE_EPS
    return np.floor(s + 0.5).astype(np.int64), tie


def _lattice_rounded_down(x: np.ndarray, q: float) -> np.ndarray:
    return np.floor(x / q).astype(np.int64)


def _float32_prediction(x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(ordered float32 nearest x, tie mask): ties where x is near the midpoint of two float32s."""
    f = x.astype(np.float32)
    below = np.where(f.astype(np.float64) > x, np.nextafter(f, np.float32(-np.inf)), f)
    above = np.nextafter(below, np.float32(np.inf))
    lo, hi = below.astype(np.float64), above.astype(np.float64)
    mid = (lo + hi) / 2
    tie = np.abs(x - mid) < TIE_EPS * (hi - lo)
    return float32_to_ordered(f), tie


def _float32_rounded_down(x: np.ndarray) -> np.ndarray:
    f = x.astype(np.float32)
    return float32_to_ordered(np.where(f.astype(np.float64) > x, np.nextafter(f, np.float32(-np.inf)), f))


def _predict(kind: int, x: np.ndarray, q: float, ties: np.ndarray) -> np.ndarray:
    """The decoder's prediction: nearest, except at the listed ties (rounded down)."""
    if kind in LATTICE_KINDS:
        p = np.floor(x / q + 0.5).astype(np.int64)
        p[ties] = _lattice_rounded_down(x[ties], q)
    else:
        p = float32_to_ordered(x.astype(np.float32))
        p[ties] = _float32_rounded_down(x[ties])
    return p


def _values(kind: int, r: np.ndarray, q: float) -> np.ndarray:
    """The stored values (source units) of the integers ``r`` of a lossless kind."""
    if kind == KIND_LATTICE:
        return r * q
    if kind == KIND_FLOAT32_LATTICE:
        return (r * q).astype(np.float32).astype(np.float64)
    return ordered_to_float32(r).astype(np.float64)


# --------------------------------------------------------------------------- payloads


def lossless_payload(original_mm, decoded_mm, valid, mm_per_unit: float, kind: int, q: float) -> bytes:
    """EXAC kind 0/1/3: residuals of every valid coordinate against the decoded model."""
    x = _valid_coords(decoded_mm, valid).ravel() / mm_per_unit
    u = _valid_coords(original_mm, valid).ravel() / mm_per_unit
    if kind in LATTICE_KINDS:
        r = np.round(u / q).astype(np.int64)
        _, tie = _lattice_prediction(x, q)
    else:
        r = float32_to_ordered(u.astype(np.float32))
        _, tie = _float32_prediction(x)
    ties = np.flatnonzero(tie)
    e = r - _predict(kind, x, q, tie)
    escaped = np.flatnonzero(np.abs(e) > MAX_MAGNITUDE)
    markers = np.nonzero(valid)[1]
    groups = np.repeat(markers, XYZ) * XYZ + np.tile(np.arange(XYZ), len(markers))
    if not escaped.size:
        return _write(kind, q, ties, e, groups, XYZ * valid.shape[1])
    big = e[escaped]
    if np.abs(big).max() >= ESCAPE_LIMIT:  # (only a lattice prediction far off its own range)
        raise InputError("the lossless residuals are too large (the lossy layer is too coarse)")
    symbols = e.copy()
    symbols[escaped] = 0
    w = ByteWriter()
    w.raw(_write(kind | ESCAPES, q, ties, symbols, groups, XYZ * valid.shape[1]))
    w.varint(len(escaped))
    for gap, value in zip(np.diff(escaped, prepend=-1) - 1, big, strict=True):
        w.varint(int(gap))
        w.varint(_zigzag(int(value)))
    return w.getvalue()


def _zigzag(v: int) -> int:
    return 2 * v if v >= 0 else -2 * v - 1


def max_error_payload(original_mm, decoded_mm, valid, bound_mm: float) -> bytes:
    """EXAC kind 2: corrections of the valid samples farther than ``bound_mm``."""
    step = 2 * bound_mm / math.sqrt(XYZ) * (1 - BOUND_MARGIN)
    diff = _valid_coords(original_mm, valid) - _valid_coords(decoded_mm, valid)
    far = np.flatnonzero(np.sqrt(np.sum(diff * diff, axis=1)) > bound_mm * (1 - BOUND_MARGIN))
    c = np.round(diff[far] / step).astype(np.int64)
    if np.abs(c).max(initial=0) > MAX_MAGNITUDE:
        raise InputError("the maximum-error bound is too small for this recording")
    markers = np.nonzero(valid)[1][far]
    groups = np.repeat(markers, XYZ) * XYZ + np.tile(np.arange(XYZ), len(far))
    return _write(KIND_MAX_ERROR, step, far, c.ravel(), groups, XYZ * valid.shape[1])


def _write(kind: int, q: float, positions: np.ndarray, values: np.ndarray, groups: np.ndarray, n_groups: int) -> bytes:
    """u8 kind | f64 quantum | symbol block (positions, per-(marker, axis) tables, values)."""
    w = ByteWriter()
    w.u8(kind)
    w.f64(q)
    gaps = np.diff(np.concatenate([[-1], positions])) - 1
    t_gaps = best_table(gaps)
    tables, _ = best_tables(values, groups, n_groups)
    t_tables = best_table(tables)
    s = SymbolWriter()
    s.add([len(positions), t_gaps, t_tables], FIXED_TABLE)
    s.add(gaps, t_gaps)
    s.add(tables, t_tables)
    s.add(values, tables[groups])
    w.raw(s.getvalue())
    return w.getvalue()


def _read_escapes(r: ByteReader, n_values: int) -> tuple[np.ndarray, np.ndarray]:
    """(positions, residuals) of the escapes: count, then (gap, zigzag residual) pairs."""
    count = r.varint("escape count", limit=n_values)
    if not count:
        raise r.error("an escape flag without escapes")
    where, values, last = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64), -1
    for j in range(count):
        last += 1 + r.varint("escape gap", limit=n_values)
        z = r.varint("escaped residual", limit=2 * ESCAPE_LIMIT)
        where[j], values[j] = last, (z >> 1) ^ -(z & 1)
    if last >= n_values:
        raise r.error("escape position out of range")
    return where, values


def apply(
    payload: bytes,
    offset: int,
    decoded_mm: np.ndarray,
    valid: np.ndarray,
    mm_per_unit: float,
    major: int = FORMAT_MAJOR,
) -> np.ndarray:
    """Return ``decoded_mm`` made exact (kinds 0, 1, 3) or corrected (kind 2), for valid samples.

    ``major`` is the file's format major (kind 3 is refused before FLOAT32_LATTICE_MAJOR).
    """
    r = ByteReader(payload, offset, EXACT)
    kind = r.u8("exactness kind")
    escapes, kind = bool(kind & ESCAPES), kind & ~ESCAPES
    if kind not in KINDS or (escapes and kind == KIND_MAX_ERROR):
        raise r.error(f"unknown exactness kind {kind | (ESCAPES if escapes else 0)}")
    if kind == KIND_FLOAT32_LATTICE and major < FLOAT32_LATTICE_MAJOR:
        raise r.error(f"a {major}.x file cannot hold exactness kind 3 (added in {FLOAT32_LATTICE_MAJOR}.0)")
    q = r.finite("exactness step", positive=kind != KIND_FLOAT32)
    n_valid = int(valid.sum())
    s = SymbolReader(r, whole_words(major))
    count, t_gaps, t_tables = (int(v) for v in s.read(3, FIXED_TABLE, "exactness header"))
    limit = n_valid if kind == KIND_MAX_ERROR else XYZ * n_valid
    if not 0 <= count <= limit or not (0 <= t_gaps < N_TABLES and 0 <= t_tables < N_TABLES):
        raise r.error("exactness header out of range")
    gaps = s.read(count, t_gaps, "exactness positions")
    if (gaps < 0).any():
        raise r.error("exactness positions must increase")
    positions = np.cumsum(gaps + 1) - 1
    if count and (positions.min() < 0 or positions[-1] >= limit):
        raise r.error("exactness position out of range")
    n_groups = XYZ * valid.shape[1]
    tables = s.read(n_groups, t_tables, "exactness tables")
    if tables.size and (tables.min() < 0 or tables.max() >= N_TABLES):
        raise r.error("exactness table out of range")
    markers = np.nonzero(valid)[1]
    out = decoded_mm.copy()
    coords = _valid_coords(decoded_mm, valid)
    if kind == KIND_MAX_ERROR:
        groups = np.repeat(markers[positions], XYZ) * XYZ + np.tile(np.arange(XYZ), count)
        c = s.read(count * XYZ, tables[groups], "corrections").reshape(count, XYZ)
        coords[positions] += c * q
        s.finish("EXAC symbols")
    else:
        groups = np.repeat(markers, XYZ) * XYZ + np.tile(np.arange(XYZ), len(markers))
        e = s.read(n_valid * XYZ, tables[groups], "lossless residuals")
        x = coords.ravel() / mm_per_unit
        if kind in LATTICE_KINDS and not np.all(np.abs(x / q) < PREDICTION_LIMIT):
            raise r.error("lossless predictions out of range (corrupt quantum)")
        tie = np.zeros(len(x), dtype=bool)
        tie[positions] = True
        s.finish("EXAC symbols")
        if escapes:
            where, values = _read_escapes(r, len(e))
            if (e[where] != 0).any():
                raise r.error("an escaped residual's symbol is not 0")
            e = e.astype(np.int64)
            e[where] = values
        total = _predict(kind, x, q, tie) + e
        if kind == KIND_FLOAT32 and total.size and (total.min() < -(2**31) or total.max() >= 2**31):
            raise r.error("lossless float32 values out of range")
        with np.errstate(over="ignore"):  # (a float32 lattice value beyond float32: refused below)
            coords = (_values(kind, total, q) * mm_per_unit).reshape(-1, XYZ)
    r.expect_end("EXAC chunk")
    if not np.isfinite(coords).all():
        raise r.error("the exact reconstruction is not finite")
    out[valid] = coords
    return out
