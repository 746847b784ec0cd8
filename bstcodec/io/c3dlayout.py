"""The source C3D's layout: what a writer needs, besides the decoded values, to give its bytes back.

A :class:`SourceLayout` holds the bytes before the data section (``prefix``:
header, parameter section, anything up to the data start block), the data
words of every frame as stored, and the bytes after the last whole frame
(``tail``). It remembers the points and analog values it was captured with:
:func:`render` writes the stored word wherever the recording still holds that
value, and the canonical word of the new value elsewhere (a lossy decode, an
edit). So a lossless round trip gives the source's bytes, and a lossy one
differs from the source only in the x, y, z words of its points.

The words a decoder cannot predict from the values (``CLAY`` chunk,
:mod:`bstcodec.format.layoutchunk`) are: the residual/camera words, the x, y, z words
of missing samples, and exceptions: any other word that is not the canonical
word of its value (a DEC float that does not survive the IEEE conversion, an
analog sample two words read the same).
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..motion import XYZ
from . import c3dcheck, c3ddata, c3dheader, c3draw, c3dwriter
from .c3draw import POINT_WORDS, PROCESSOR_MIPS

#: The canonical residual/camera word of a missing sample: residual byte -1, no camera (integer
#: storage) or -1.0 (float storage); of a valid sample whose word is not known: 0.
MISSING_FIELD = 0xFF00
#: Float storage: residual/camera words that are whole numbers below MISSING_FIELD are fields.
FLOAT_FIELD_LIMIT = MISSING_FIELD
_MISSING_FLOAT = np.float32(-1.0)


@dataclass
class SourceLayout:
    """A C3D file's bytes as layout plus words (see the module docstring).

    Attributes
    ----------
    processor, integer
        Processor type (84 Intel, 85 DEC, 86 MIPS) and storage (16-bit integers or 32-bit floats).
    prefix, tail
        The bytes before the data section, and after its last whole frame.
    words
        (F, W) data words (uint16 or uint32): 4 per point, then the analog words.
    n_points
        Points per frame (W = 4 n_points + analog words).
    points, analogs
        The values the words were captured with: (F, P, 3) mm and (C, N) analog values, or None.
    scale, mm_per_unit
        POINT:SCALE as the file stores it (float32) and the unit of its coordinates.
    analog_scaling
        Per channel (scale, offset, gen) as a reader applies them.
    """

    processor: int
    integer: bool
    prefix: bytes
    tail: bytes
    words: np.ndarray
    n_points: int
    points: np.ndarray | None
    analogs: np.ndarray | None
    scale: float
    mm_per_unit: float
    analog_scaling: tuple[np.ndarray, np.ndarray, float]
    #: :func:`context_key` of the recording the layout belongs to: a recording whose labels, rate,
    #: parameters, residuals, camera masks or events were changed since is written anew, not rendered.
    context: bytes = b""

    @property
    def n_frames(self) -> int:
        return self.words.shape[0]

    @property
    def analog_words(self) -> int:
        return self.words.shape[1] - POINT_WORDS * self.n_points

    def fourth(self) -> np.ndarray:
        """(F, P) residual/camera words."""
        return self.words[:, : POINT_WORDS * self.n_points].reshape(self.n_frames, self.n_points, POINT_WORDS)[..., 3]

    def xyz_words(self) -> np.ndarray:
        """(F, P, 3) coordinate words (a view)."""
        block = self.words[:, : POINT_WORDS * self.n_points].reshape(self.n_frames, self.n_points, POINT_WORDS)
        return block[..., :XYZ]

    def file_bytes(self) -> bytes:
        return self.prefix + c3draw.words_bytes(self.words, self.processor, self.integer) + self.tail


# --------------------------------------------------------------------------- values <-> words


def context_key(motion) -> bytes:
    """A digest of everything a C3D holds besides the point coordinates and analog values (and the
    validity of each sample): what must not have changed for :func:`render` to apply."""
    import hashlib

    h = hashlib.sha256()

    def add(value) -> None:
        if isinstance(value, dict):
            h.update(b"{")
            for key in sorted(value, key=str):
                add(str(key))
                add(value[key])
            h.update(b"}")
        elif isinstance(value, (list, tuple)):
            h.update(b"[%d" % len(value))
            for item in value:
                add(item)
        elif isinstance(value, np.ndarray):
            h.update(f"a{value.dtype.str}{value.shape}".encode())
            h.update(np.ascontiguousarray(value).tobytes() if value.dtype != object else repr(value.tolist()).encode())
        else:
            h.update(repr(value).encode())

    ex = motion.extras
    add([motion.labels, motion.rate, motion.first_frame, motion.units, np.isfinite(motion.points).all(axis=-1)])
    if ex is not None:
        add([ex.parameters, ex.residuals, ex.camera_masks, repr(ex.events), ex.analogs is None])
    return h.digest()


def point_words(layout: SourceLayout, points_mm: np.ndarray) -> np.ndarray:
    """(F, P, 3) canonical words of coordinates in mm (missing samples: 0)."""
    scale = layout.scale if layout.integer else -1.0
    with np.errstate(invalid="ignore", over="ignore"):
        units = file_units(points_mm, layout.mm_per_unit, scale)
        finite = np.isfinite(units).all(axis=-1, keepdims=True)
        units = np.where(finite, units, 0.0)
        if layout.integer:
            r = np.clip(np.rint(units / abs(layout.scale)), c3dheader.INT16_MIN, c3dheader.INT16_MAX)
            return r.astype(np.int16).view(np.uint16)
        return c3draw.float32_to_words(units.astype(np.float32), layout.processor)


def point_values(layout: SourceLayout, words: np.ndarray) -> np.ndarray:
    """Coordinates in mm that words read as (as :func:`bstcodec.io.c3d.read_c3d` reads them)."""
    if layout.integer:
        units = words.astype(np.uint16).view(np.int16).astype(np.float64) * abs(layout.scale)
    else:
        units = c3draw.words_to_float32(words, layout.processor).astype(np.float64)
    return units * layout.mm_per_unit


def as_written(layout: SourceLayout, points_mm: np.ndarray) -> np.ndarray:
    """``points_mm`` as the C3D :func:`render` writes will read back (on the integer lattice, or float32)."""
    out = point_values(layout, point_words(layout, points_mm))
    return np.where(np.isfinite(points_mm).all(axis=-1, keepdims=True), out, np.nan)


def analog_words(layout: SourceLayout, analogs: np.ndarray) -> np.ndarray:
    """(F, analog words) canonical words of (C, N) analog values, frame by frame, channel fastest."""
    n_frames = layout.n_frames
    if not analogs.size:
        return np.zeros((n_frames, 0), dtype=layout.words.dtype)
    scales, offsets, gen = layout.analog_scaling
    fits = c3dwriter._AnalogLayout(scales, offsets, gen)
    from ..coding import channels

    fits.fits = [channels.fit_channel(v, [(float(scales[i]), gen, int(offsets[i]))]) for i, v in enumerate(analogs)]
    if layout.integer:
        stored = np.zeros(analogs.shape, dtype=np.int64)
        for i, (v, ch) in enumerate(zip(analogs, fits.fits, strict=True)):
            if ch.mode == channels.MODE_LATTICE:
                stored[i] = ch.ints
            else:
                with np.errstate(invalid="ignore", over="ignore", divide="ignore"):
                    stored[i] = np.nan_to_num(np.rint(v / gen / scales[i] + offsets[i]))
        words = np.clip(stored, c3dheader.INT16_MIN, c3dheader.INT16_MAX).astype(np.int16).view(np.uint16)
    else:
        words = c3draw.float32_to_words(c3ddata._float_analogs(analogs, fits, []), layout.processor)
    return c3ddata._frame_major(words, n_frames)


def fourth_fields(layout: SourceLayout) -> tuple[np.ndarray, np.ndarray]:
    """(F, P) residual/camera fields (u16) of the stored words, and where a float word is no field."""
    fourth = layout.fourth()
    if layout.integer:
        return fourth.astype(np.uint16), np.zeros(fourth.shape, dtype=bool)
    f = c3draw.words_to_float32(fourth, layout.processor)
    whole = (f >= 0) & (f < FLOAT_FIELD_LIMIT) & (f == np.floor(f))
    fields = np.where(whole, f, np.where(f == _MISSING_FLOAT, MISSING_FIELD, 0)).astype(np.uint16)
    canonical = fourth_words(layout, fields) == fourth
    return fields, ~canonical


def fourth_words(layout: SourceLayout, fields: np.ndarray) -> np.ndarray:
    """Residual/camera words of fields (float storage: the field's value, -1.0 for MISSING_FIELD)."""
    if layout.integer:
        return fields.astype(np.uint16)
    values = np.where(fields == MISSING_FIELD, _MISSING_FLOAT, fields.astype(np.float32))
    return c3draw.float32_to_words(values.astype(np.float32), layout.processor)


def predicted_words(layout: SourceLayout, points_mm: np.ndarray, analogs: np.ndarray) -> np.ndarray:
    """(F, W) words a writer derives from the values: canonical coordinates, residual/camera words
    0, analog words of the values."""
    n_frames, n_points = layout.n_frames, layout.n_points
    block = np.zeros((n_frames, n_points, POINT_WORDS), dtype=layout.words.dtype)
    block[..., :XYZ] = point_words(layout, points_mm)
    return np.concatenate([block.reshape(n_frames, -1), analog_words(layout, analogs)], axis=1)


# --------------------------------------------------------------------------- reading and writing


def capture(data: bytes, parameters: dict, points_mm: np.ndarray, analogs: np.ndarray | None, mm: float):
    """The layout of a C3D file's bytes read as ``points_mm`` and ``analogs``; None when they do not
    line up (another count of points, frames or analog words than the header's)."""
    raw = c3draw.parse(data)
    n_analog = 0 if analogs is None else analogs.size // max(raw.n_frames, 1)
    if (raw.n_frames, raw.n_points) != points_mm.shape[:2] or n_analog != raw.analog_words:
        return None
    return SourceLayout(
        processor=raw.processor,
        integer=raw.integer,
        prefix=raw.prefix,
        tail=raw.tail,
        words=raw.words(),
        n_points=raw.n_points,
        points=points_mm,
        analogs=analogs,
        scale=point_scale(parameters),
        mm_per_unit=mm,
        analog_scaling=analog_scaling(parameters, 0 if analogs is None else analogs.shape[0]),
    )


def point_scale(parameters: dict) -> float:
    """POINT:SCALE as the file stores it (float32), or -1."""
    value = np.asarray(parameters.get("POINT", {}).get("SCALE", {}).get("value", []), dtype=np.float64).ravel()
    return float(np.float32(value[0])) if value.size else c3dwriter.FLOAT_SCALE


def file_units(points_mm: np.ndarray, factor: float, scale: float) -> np.ndarray:
    """Millimetres back to the file's unit, undoing the reader's ``* factor`` exactly where possible.

    Where the quotient is not itself what the file held, the lattice value
    ``r * scale`` (integer files) or the float32 value that ``* factor`` maps
    to the same millimetres is used instead.
    """
    points = points_mm / factor
    if factor == 1.0:
        return points
    with np.errstate(invalid="ignore", over="ignore"):
        candidates = [points.astype(np.float32).astype(np.float64)]
        if scale > 0:
            candidates.insert(0, np.rint(points / scale) * scale)
        for candidate in reversed(candidates):  # the first candidate wins where several match
            points = np.where(candidate * factor == points_mm, candidate, points)
    return points


def analog_scaling(parameters: dict, n_channels: int) -> tuple[np.ndarray, np.ndarray, float]:
    """(scales, |offsets|, gen) per channel, as the writer (and ezc3d) apply them."""
    import copy

    params = copy.deepcopy(parameters)
    fit = c3dwriter._analog_layout(params, np.zeros((n_channels, 0)), [])
    return fit.scales, fit.offsets, fit.gen


def render(layout: SourceLayout, points_mm: np.ndarray, analogs: np.ndarray | None) -> bytes | None:
    """The C3D bytes of the layout holding these values; None when their shapes do not fit it."""
    analogs = np.zeros((0, 0)) if analogs is None else np.asarray(analogs, dtype=np.float64)
    if points_mm.shape != (layout.n_frames, layout.n_points, XYZ) or analogs.size != layout.n_frames * (
        layout.analog_words
    ):
        return None
    words = layout.words.copy()
    block = words[:, : POINT_WORDS * layout.n_points].reshape(layout.n_frames, layout.n_points, POINT_WORDS)
    same = _same(points_mm, layout.points)
    changed = ~same.all(axis=-1)
    if changed.any():
        block[..., :XYZ][changed] = point_words(layout, points_mm[changed])
        valid = np.isfinite(points_mm[changed]).all(axis=-1)
        was_valid = ~_reads_missing(layout, block[..., 3][changed])
        flip = valid != was_valid
        idx = tuple(i[flip] for i in np.nonzero(changed))
        block[..., 3][idx] = fourth_words(layout, np.where(valid[flip], 0, MISSING_FIELD).astype(np.uint16))
    if analogs.size and not _same(analogs, layout.analogs).all():
        fresh = analog_words(layout, analogs)
        keep = c3ddata._frame_major(_same(analogs, layout.analogs), layout.n_frames)
        words[:, POINT_WORDS * layout.n_points :] = np.where(keep, words[:, POINT_WORDS * layout.n_points :], fresh)
    out = SourceLayout(**{**layout.__dict__, "words": words})
    return out.file_bytes()


def _reads_missing(layout: SourceLayout, fourth: np.ndarray) -> np.ndarray:
    if layout.integer:
        return fourth.astype(np.uint16).view(np.int16) < 0
    return c3draw.words_to_float32(fourth, layout.processor) < 0


def _same(a: np.ndarray, b: np.ndarray | None) -> np.ndarray:
    """Element-wise bit identity (any NaN matches any NaN); all False when ``b`` is absent or shaped otherwise."""
    if b is None or np.shape(a) != np.shape(b):
        return np.zeros(np.shape(a), dtype=bool)
    a, b = np.ascontiguousarray(a, dtype=np.float64), np.ascontiguousarray(b, dtype=np.float64)
    return (a.view(np.uint64) == b.view(np.uint64)) | (np.isnan(a) & np.isnan(b))


# --------------------------------------------------------------------------- what ezc3d reads of a prefix


def ezc3d_view(data: bytes, raw: c3draw.RawC3D | None = None):
    """ezc3d's reading of C3D bytes (a MIPS file through its Intel image)."""
    import ezc3d

    raw = raw or c3draw.parse(data)
    image = c3draw.intel_image(raw) if raw.processor == PROCESSOR_MIPS else data
    fd, name = tempfile.mkstemp(suffix=".c3d")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(image)
        c3dcheck.declared_frames(Path(name))  # (refuses what would make ezc3d hang or crash)
        return ezc3d.c3d(name, extract_forceplat_data=False), image
    finally:
        os.unlink(name)
