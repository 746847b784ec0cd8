"""The data section of a C3D file as :mod:`.c3dwriter` writes it: int16 or float32 frames, read back bit for bit.

Per frame, 4 values per point (x, y, z and the camera/residual word), then the analog samples;
the integer format when every value is exactly representable in it, else float32, with what
float32 cannot reproduce reported. How ezc3d reads the values, which this module inverts, is in
:mod:`.c3dwriter`'s docstring.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..coding import channels
from .c3dheader import _F4, _I2, _U2, INT8_MAX, INT16_MAX, INT16_MIN, U8_MAX

#: Values per point and frame: x, y, z, camera/residual word.
POINT_VALUES = 4
#: Camera bits ezc3d reads (bit 7 and up are ignored).
CAMERA_MASK = 0x7F
#: Float format, missing sample: a negative fourth value.
MISSING_FLOAT = -1.0
#: Integer format, missing sample: residual byte -1.
MISSING_INT_RESIDUAL = -1
#: The camera/residual word: residual (in units of |scale|) above the camera byte.
RESIDUAL_SHIFT = 8
#: Largest residual, in units of |scale|: a signed byte (integer format), an unsigned one (float format).
INT_RESIDUAL_MAX, FLOAT_RESIDUAL_MAX = INT8_MAX, U8_MAX


@dataclass
class _AnalogLayout:
    """Per-channel reproduction parameters, as ezc3d applies them, and the representation found for each."""

    scales: np.ndarray  # (C,) float64
    offsets: np.ndarray  # (C,) int64, absolute values
    gen: float
    fits: list[channels.Channel] = field(default_factory=list)


# --------------------------------------------------------------------------- data section


def _integer_data(
    points: np.ndarray,
    present: np.ndarray,
    residuals: np.ndarray | None,
    cameras: np.ndarray | None,
    analogs: np.ndarray,
    scales: np.ndarray,
    layout: _AnalogLayout,
) -> np.ndarray | None:
    """(F, values) int16 frames, or None when something is not exactly representable as integers."""
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        r = np.rint(points / scales[None, :, None])
    ok = (np.abs(r) <= INT16_MAX) & (r * scales[None, :, None] == points)
    if not ok.all(axis=2)[present].all():
        return None
    words, exact = _residual_units(residuals, present, scales, INT_RESIDUAL_MAX)
    if not exact:
        return None
    samples = _integer_analogs(analogs, layout)
    if samples is None:
        return None
    n_frames, n_points = present.shape
    block = np.zeros((n_frames, n_points, POINT_VALUES), dtype=_I2)
    block[..., :3] = np.where(present[..., None], r, 0).astype(_I2)
    words = np.where(present, words, MISSING_INT_RESIDUAL) & U8_MAX
    packed = (words << RESIDUAL_SHIFT) | _camera_bits(cameras, present.shape)
    block[..., 3] = packed.astype(_U2).view(_I2)
    return np.concatenate([block.reshape(n_frames, -1), _frame_major(samples, n_frames)], axis=1)


def _float_data(
    points: np.ndarray,
    present: np.ndarray,
    residuals: np.ndarray | None,
    cameras: np.ndarray | None,
    analogs: np.ndarray,
    scales: np.ndarray,
    layout: _AnalogLayout,
    lost: list[str],
) -> np.ndarray:
    """(F, values) float32 frames; what float32 cannot reproduce goes to ``lost``."""
    n_frames, n_points = present.shape
    words, exact = _residual_units(residuals, present, scales, FLOAT_RESIDUAL_MAX)
    if not exact:
        lost.append(f"some residuals are not whole multiples (0 to {FLOAT_RESIDUAL_MAX}) of |POINT:SCALE|: rounded")
    cameras = _camera_bits(cameras, present.shape)
    if cameras[~present].any():
        lost.append("the float format has no camera masks for missing samples")
    block = np.zeros((n_frames, n_points, POINT_VALUES), dtype=_F4)
    with np.errstate(over="ignore"):
        block[..., :3] = np.where(present[..., None], points, 0.0).astype(_F4)
    fourth = (words << RESIDUAL_SHIFT) | cameras  # below 2**16: exact in float32
    block[..., 3] = np.where(present, fourth, MISSING_FLOAT).astype(_F4)
    samples = _float_analogs(analogs, layout, lost)
    return np.concatenate([block.reshape(n_frames, -1), _frame_major(samples, n_frames)], axis=1)


def _camera_bits(cameras: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    """The 7 camera bits ezc3d reads, as int64 (0 when no masks are given)."""
    if cameras is None:
        return np.zeros(shape, dtype=np.int64)
    return cameras & CAMERA_MASK


def _residual_units(
    residuals: np.ndarray | None, present: np.ndarray, scales: np.ndarray, limit: int
) -> tuple[np.ndarray, bool]:
    """(F, P) int64 residuals of present samples in units of |scale| (0 to ``limit``) and whether they are exact."""
    if residuals is None:
        return np.zeros(present.shape, dtype=np.int64), True
    with np.errstate(divide="ignore", invalid="ignore"):
        units = np.rint(residuals / scales[None, :])
    ok = (units >= 0) & (units <= limit) & (units * scales[None, :] == residuals)
    units = np.where(present, np.clip(np.nan_to_num(units), 0, limit), 0).astype(np.int64)
    return units, bool(ok[present].all())


def _frame_major(samples: np.ndarray, n_frames: int) -> np.ndarray:
    """(C, F * spf) samples as (F, spf * C): per frame, sample by sample, channel by channel."""
    n_channels = samples.shape[0]
    if not n_channels:
        return np.zeros((n_frames, 0), dtype=samples.dtype)
    spf = samples.shape[1] // n_frames
    return samples.reshape(n_channels, n_frames, spf).transpose(1, 2, 0).reshape(n_frames, spf * n_channels)


def _reproduce(stored: np.ndarray, scale: float, offset: int, gen: float) -> np.ndarray:
    """The float64 values ezc3d reads from stored samples of one channel."""
    with np.errstate(over="ignore", invalid="ignore"):
        shifted = stored.astype(_F4) - np.float32(offset)  # float32 arithmetic, as in ezc3d
        return (shifted.astype(np.float64) * scale) * gen


def _same_bits(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Element-wise bit identity of float64 arrays (any NaN matches any NaN)."""
    a, b = np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
    return (a.view(np.uint64) == b.view(np.uint64)) | (np.isnan(a) & np.isnan(b))


def _integer_analogs(analogs: np.ndarray, layout: _AnalogLayout) -> np.ndarray | None:
    """(C, N) int16 samples reproducing every channel exactly, or None."""
    out = np.zeros(analogs.shape, dtype=_I2)
    for i, (v, ch) in enumerate(zip(analogs, layout.fits, strict=True)):
        if ch.mode != channels.MODE_LATTICE or ch.ints.min() < INT16_MIN or ch.ints.max() > INT16_MAX:
            return None
        stored = ch.ints.astype(_I2)
        if not _same_bits(_reproduce(stored, layout.scales[i], layout.offsets[i], layout.gen), v).all():
            return None  # e.g. +0.0 where the lattice gives -0.0
        out[i] = stored
    return out


def _float_analogs(analogs: np.ndarray, layout: _AnalogLayout, lost: list[str]) -> np.ndarray:
    """(C, N) float32 samples; channels (or samples) float32 cannot reproduce are reported."""
    out = np.zeros(analogs.shape, dtype=_F4)
    inexact, worst = 0, 0.0
    for i, (v, ch) in enumerate(zip(analogs, layout.fits, strict=True)):
        scale, offset, gen = float(layout.scales[i]), int(layout.offsets[i]), layout.gen
        stored = _stored_floats(v, ch, scale, offset, gen)
        got = _reproduce(stored, scale, offset, gen)
        bad = ~_same_bits(got, v)
        if bad.any():
            fallback = _with_offset(_direct_float32(v[bad], scale, gen), offset)
            stored[bad] = fallback
            got[bad] = _reproduce(fallback, scale, offset, gen)
            bad = ~_same_bits(got, v)
        if bad.any():
            inexact += 1
            with np.errstate(invalid="ignore"):
                worst = max(worst, float(np.nan_to_num(np.abs(got[bad] - v[bad]), nan=np.inf).max()))
        out[i] = stored
    if inexact:
        lost.append(
            f"{inexact} analog channels cannot be stored exactly with their ANALOG:SCALE/OFFSET/GEN_SCALE "
            f"(largest error {worst:.3g})"
        )
    return out


def _stored_floats(v: np.ndarray, ch: channels.Channel, scale: float, offset: int, gen: float) -> np.ndarray:
    """float32 samples s with float32(s - offset) the representation ``fit_channel`` found."""
    if ch.mode == channels.MODE_LATTICE:
        with np.errstate(over="ignore"):
            return (ch.ints - offset).astype(_F4) + np.float32(offset)
    if ch.mode == channels.MODE_FLOAT32:
        return _with_offset(channels.ordered_to_float32(ch.ints), offset)
    return _with_offset(_direct_float32(v, scale, gen), offset)


def _direct_float32(v: np.ndarray, scale: float, gen: float) -> np.ndarray:
    """float32 nearest to ``(v / gen) / scale`` (0 where that is not finite but v is)."""
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        f = ((v / gen) / scale).astype(_F4)
    return np.where(~np.isfinite(f) & np.isfinite(v), np.float32(0), f)


def _with_offset(f: np.ndarray, offset: int) -> np.ndarray:
    """float32 s with ``float32(s - offset) == f`` where one exists next to ``f + offset``."""
    f = np.asarray(f, dtype=_F4)
    if not offset:
        return f.copy()
    off = np.float32(offset)
    with np.errstate(over="ignore", invalid="ignore"):
        s = f + off
        for direction in (np.float32(np.inf), np.float32(-np.inf)):
            miss = (s - off) != f
            s = np.where(miss & ((np.nextafter(s, direction) - off) == f), np.nextafter(s, direction), s)
    return s.astype(_F4)
