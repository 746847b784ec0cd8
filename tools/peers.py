"""Peer codecs for ``tools/bench.py``: SZ3, ZFP, quantise + 2nd-order delta + xz/zstd, lossless.

Every lossy peer gets the same input: the recording's points as a float32 (F, P, 3)
array in mm whose missing samples were filled by :func:`fill_missing` (the peers are
not charged for the validity mask; their error is measured on the valid samples only).
A peer is a set of :class:`Variant` objects (array layout, algorithm), each with one
scalar knob that sets the error (an absolute bound, a tolerance, a quantiser step);
the bench bisects the knob of every variant and keeps the smallest result.

Notes on the peers
------------------
- SZ3 (``pysz``): ``ABS`` error-bound mode. pysz also offers ``L2NORM``, but SZ3
  converts it to ``ABS`` before compressing (``absErrorBound = sqrt(3 / num) *
  l2normErrorBound``, SZ3 ``calAbsErrorBound``), so it reaches exactly the operating
  points of a bisected ``ABS`` bound (checked: byte-identical streams) and is not
  run separately.
- ZFP (``zfpy``): fixed-accuracy mode; the stream includes zfpy's header.
- Quantise + delta: ``q = round(x / step)`` per coordinate, 2nd-order difference along
  time per trajectory (integer, lossless), zigzag, the narrowest unsigned width that
  fits, byte planes split (better for xz/zstd than plain int32 by ~5-20 %), then xz or
  zstd. The blob holds a small header (step, F, P, width) and is decoded back to
  measure the error.
"""

from __future__ import annotations

import lzma
import struct
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pysz
import zfpy
import zstandard

#: zstd level of the "zstd -19" peers.
ZSTD_LEVEL = 19
#: xz preset of the "xz -9e" peers.
XZ_PRESET = 9 | lzma.PRESET_EXTREME
#: SZ3 algorithms tried (INTERP_LORENZO is SZ3's default; each is a variant, the best wins).
SZ3_ALGORITHMS = {
    "interp-lorenzo": pysz.szAlgorithm.INTERP_LORENZO,
    "interp": pysz.szAlgorithm.INTERP,
    "lorenzo-reg": pysz.szAlgorithm.LORENZO_REG,
}
#: Header of the quantised blobs: step (float64), frames, markers (uint32), byte width (uint8).
QUANT_HEADER = struct.Struct("<dIIB")
#: Unsigned widths (bytes) the zigzagged deltas may be stored in, narrowest first.
QUANT_WIDTHS = (1, 2, 4, 8)
#: Bits per byte.
BYTE_BITS = 8
#: Bits of the signed integers the deltas are computed in (int64).
INT_BITS = 64
#: Order of the temporal difference applied to the quantised trajectories.
DELTA_ORDER = 2
#: Coordinates per marker sample.
XYZ = 3

Shape = tuple[int, int, int]


@dataclass(frozen=True)
class Coded:
    """One peer encoding: its size and its decoded reconstruction.

    Attributes
    ----------
    nbytes
        Size of everything the peer's decoder needs (its compressed stream).
    points
        Decoded (F, P, 3) float64 positions in mm.
    """

    nbytes: int
    points: np.ndarray


@dataclass(frozen=True)
class Variant:
    """One configuration of a peer, driven by a single error knob.

    Attributes
    ----------
    name
        Label of the configuration, e.g. ``"1d/interp-lorenzo"``.
    roundtrip
        ``knob -> Coded``: encode, decode, return size and reconstruction.
    preview
        Optional ``knob -> reconstruction`` that gives the same reconstruction as
        ``roundtrip`` without the costly entropy coding (used by the bisection).
    start
        Knob value at which the bisection starts, per mm of target RMSE.
    """

    name: str
    roundtrip: Callable[[float], Coded]
    preview: Callable[[float], np.ndarray] | None = None
    start: float = 1.0


# --------------------------------------------------------------------------- input


def fill_missing(points: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Fill the missing samples of each trajectory by linear interpolation in time.

    Parameters
    ----------
    points
        (F, P, 3) positions; the samples where ``mask`` is False are ignored.
    mask
        (F, P) validity.

    Returns
    -------
    numpy.ndarray
        (F, P, 3) float32: valid samples unchanged, gaps interpolated between the
        nearest valid samples, leading/trailing gaps hold the nearest valid sample,
        markers with no valid sample are 0.
    """
    n_frames, n_markers = mask.shape
    frames = np.arange(n_frames)[:, None]
    before = np.maximum.accumulate(np.where(mask, frames, -1), axis=0)
    after = np.minimum.accumulate(np.where(mask, frames, n_frames)[::-1], axis=0)[::-1]
    before = np.where(before < 0, after, before)
    after = np.where(after >= n_frames, before, after)
    known = before < n_frames
    before = np.where(known, before, 0)
    after = np.where(known, after, 0)
    markers = np.arange(n_markers)[None, :]
    clean = np.where(mask[..., None], points, 0.0)
    span = np.maximum(after - before, 1)
    weight = ((frames - before) / span)[..., None]
    filled = (1.0 - weight) * clean[before, markers] + weight * clean[after, markers]
    return np.where(known[..., None], filled, 0.0).astype(np.float32)


def trajectory_major(x: np.ndarray) -> np.ndarray:
    """(F, P, 3) -> contiguous (P * 3, F): each marker coordinate's time series."""
    n_frames = x.shape[0]
    return np.ascontiguousarray(x.transpose(1, 2, 0)).reshape(-1, n_frames)


def from_trajectory_major(y: np.ndarray, shape: Shape) -> np.ndarray:
    """Inverse of :func:`trajectory_major`, as float64."""
    n_frames, n_markers, _ = shape
    return y.reshape(n_markers, XYZ, n_frames).transpose(2, 0, 1).astype(np.float64)


@dataclass(frozen=True)
class Layout:
    """How the (F, P, 3) array is handed to a compressor."""

    name: str
    forward: Callable[[np.ndarray], np.ndarray]
    inverse: Callable[[np.ndarray, Shape], np.ndarray]


LAYOUT_1D = Layout("1d", lambda x: trajectory_major(x).reshape(-1), from_trajectory_major)
LAYOUT_2D = Layout(
    "2d-Fx3P",
    lambda x: np.ascontiguousarray(x.reshape(x.shape[0], -1)),
    lambda y, shape: y.reshape(shape).astype(np.float64),
)
LAYOUT_3D = Layout("3d-FxPx3", np.ascontiguousarray, lambda y, shape: y.reshape(shape).astype(np.float64))
#: Layouts tried for SZ3 and ZFP.
SZ3_LAYOUTS = (LAYOUT_1D, LAYOUT_2D)
ZFP_LAYOUTS = (LAYOUT_1D, LAYOUT_2D, LAYOUT_3D)


# --------------------------------------------------------------------------- SZ3


def sz3_config(shape: tuple[int, ...], bound: float, algorithm: int) -> pysz.szConfig:
    """SZ3 configuration: absolute error bound ``bound`` (mm), single-threaded."""
    config = pysz.szConfig(shape)
    config.errorBoundMode = pysz.szErrorBoundMode.ABS
    config.absErrorBound = float(bound)
    config.cmprAlgo = algorithm
    config.openmp = False
    return config


def sz3_compress(data: np.ndarray, bound: float, algorithm: int = pysz.szAlgorithm.INTERP_LORENZO) -> np.ndarray:
    """Compress ``data`` (float32, any shape) with SZ3; returns the uint8 stream."""
    stream, _ = pysz.sz.compress(data, sz3_config(data.shape, bound, algorithm))
    return stream


def sz3_decompress(stream: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Decompress an SZ3 float32 stream of the given shape."""
    data, _ = pysz.sz.decompress(stream, np.float32, shape)
    return data


def sz3_variant(x: np.ndarray, layout: Layout, algorithm: str) -> Variant:
    """SZ3 on ``x`` in ``layout`` with ``algorithm``; the knob is the absolute bound (mm)."""
    data = layout.forward(x)

    def roundtrip(bound: float) -> Coded:
        stream = sz3_compress(data, bound, SZ3_ALGORITHMS[algorithm])
        return Coded(int(stream.nbytes), layout.inverse(sz3_decompress(stream, data.shape), x.shape))

    return Variant(f"{layout.name}/{algorithm}", roundtrip)


def sz3_variants(x: np.ndarray) -> list[Variant]:
    """Every SZ3 layout x algorithm."""
    return [sz3_variant(x, layout, algo) for layout in SZ3_LAYOUTS for algo in SZ3_ALGORITHMS]


# --------------------------------------------------------------------------- ZFP


def zfp_variant(x: np.ndarray, layout: Layout) -> Variant:
    """ZFP fixed-accuracy on ``x`` in ``layout``; the knob is the tolerance (mm)."""
    data = layout.forward(x)

    def roundtrip(tolerance: float) -> Coded:
        stream = zfpy.compress_numpy(data, tolerance=float(tolerance))
        return Coded(len(stream), layout.inverse(zfpy.decompress_numpy(stream), x.shape))

    return Variant(layout.name, roundtrip)


def zfp_variants(x: np.ndarray) -> list[Variant]:
    """Every ZFP layout."""
    return [zfp_variant(x, layout) for layout in ZFP_LAYOUTS]


# --------------------------------------------------------------------------- quantise + delta


def zigzag(d: np.ndarray) -> np.ndarray:
    """Signed int64 -> unsigned (0, -1, 1, -2, ... -> 0, 1, 2, 3, ...)."""
    return ((d << 1) ^ (d >> (INT_BITS - 1))).astype(np.uint64)


def unzigzag(z: np.ndarray) -> np.ndarray:
    """Inverse of :func:`zigzag`."""
    z = z.astype(np.uint64)
    return (z >> np.uint64(1)).astype(np.int64) ^ -(z & np.uint64(1)).astype(np.int64)


def narrowest_width(z: np.ndarray) -> int:
    """Smallest byte width of :data:`QUANT_WIDTHS` holding every value of ``z``."""
    top = int(z.max()) if z.size else 0
    return next(w for w in QUANT_WIDTHS if top < 1 << (BYTE_BITS * w))


def pack_quantised(traj: np.ndarray, step: float) -> bytes:
    """Quantise (P*3, F) trajectories with ``step``, 2nd-order delta, zigzag, byte planes."""
    q = np.rint(traj / step).astype(np.int64)
    d = q
    for _ in range(DELTA_ORDER):
        d = np.diff(d, axis=1, prepend=0)
    z = zigzag(d)
    width = narrowest_width(z)
    planes = z.astype(f"<u{width}").view(np.uint8).reshape(-1, width).T
    n_markers = traj.shape[0] // XYZ
    return QUANT_HEADER.pack(step, traj.shape[1], n_markers, width) + planes.tobytes()


def unpack_quantised(payload: bytes) -> np.ndarray:
    """Inverse of :func:`pack_quantised`: (P*3, F) float64 dequantised trajectories."""
    step, n_frames, n_markers, width = QUANT_HEADER.unpack_from(payload)
    planes = np.frombuffer(payload, np.uint8, offset=QUANT_HEADER.size).reshape(width, -1)
    z = np.ascontiguousarray(planes.T).view(f"<u{width}").reshape(n_markers * XYZ, n_frames)
    q = unzigzag(z)
    for _ in range(DELTA_ORDER):
        q = np.cumsum(q, axis=1)
    return q * step


@dataclass(frozen=True)
class ByteCodec:
    """A lossless byte compressor."""

    name: str
    compress: Callable[[bytes], bytes]
    decompress: Callable[[bytes], bytes]


XZ = ByteCodec(
    "xz",
    lambda b: lzma.compress(b, format=lzma.FORMAT_XZ, preset=XZ_PRESET),
    lzma.decompress,
)
ZSTD = ByteCodec(
    "zstd",
    lambda b: zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(b),
    lambda b: zstandard.ZstdDecompressor().decompress(b),
)


def quant_delta_variant(x: np.ndarray, codec: ByteCodec) -> Variant:
    """Uniform quantiser + 2nd-order delta + ``codec``; the knob is the step (mm).

    The 3D RMSE of a uniform quantiser is about step / 2 (3 coordinates x step**2 / 12),
    hence the start value 2 per mm of target.
    """
    traj = trajectory_major(x).astype(np.float64)
    header = QUANT_HEADER.size

    def roundtrip(step: float) -> Coded:
        payload = pack_quantised(traj, step)
        blob = payload[:header] + codec.compress(payload[header:])
        decoded = blob[:header] + codec.decompress(blob[header:])
        return Coded(len(blob), from_trajectory_major(unpack_quantised(decoded), x.shape))

    def preview(step: float) -> np.ndarray:
        return from_trajectory_major(np.rint(traj / step) * step, x.shape)

    return Variant(codec.name, roundtrip, preview, start=2.0)


# --------------------------------------------------------------------------- lossless


def lossless_sizes(points32: np.ndarray) -> dict[str, int]:
    """Sizes of the raw float32 (F, P, 3) array (NaN kept) under zstd -19 and xz -9e."""
    raw = np.ascontiguousarray(points32, dtype="<f4").tobytes()
    return {"zstd-19": len(ZSTD.compress(raw)), "xz-9e": len(XZ.compress(raw))}
