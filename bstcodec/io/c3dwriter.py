"""A native C3D writer (Intel processor type, 512-byte blocks, integer or float data).

The file follows "The C3D File Format User Guide" (c3d.org) and is laid out so
that ezc3d reads back exactly what was given (checked bit for bit against
ezc3d 1.7.2; older versions read the float format's camera/residual value
differently):

* block 1, the header: 256 little-endian 16-bit words (parameter block, point
  and analog counts, 1-based first and last frame, scale, data start block,
  analog samples per frame, frame rate; no events);
* blocks 2 .. 1 + n, the parameter section: a 4-byte section header (first
  record offset, signature ``0x50``, number of blocks, processor type 84),
  then one record per group (name length negative when locked, negative
  group id, name, offset to the next record, description) and per parameter
  (the same with a positive group id, then type, dimensions, values in
  Fortran order, description), zero-padded to whole blocks;
* the data section from block 2 + n: per frame, 4 values per point (x, y, z and
  the camera/residual word), then the analog samples (samples per frame x
  channels), all int16 (integer format, ``POINT:SCALE`` > 0) or float32 (float
  format, ``POINT:SCALE`` < 0).

How ezc3d reads the values, which this writer inverts bit for bit:

* a coordinate is ``float64(stored) * scale`` (integer format) or
  ``float64(float32)`` (float format); a negative residual means missing (NaN);
* the camera/residual word: its low byte is the camera mask (bit i = camera i,
  7 cameras), its high byte the residual in units of ``|scale|`` (the guide
  puts the cameras in the high byte: values read by ezc3d and written back
  give the source's bytes again); integer format, a 16-bit word whose high
  byte is signed (negative: missing); float format, a float32 holding the
  word's value (negative: missing, and then no mask);
* an analog sample is ``(float64(float32(stored - |OFFSET|)) * SCALE) * GEN_SCALE``
  with the channel's ``ANALOG:SCALE``/``OFFSET`` (continued in ``SCALE2``,
  ``OFFSET2``, ...), the subtraction in float32 arithmetic;
* samples per frame come from ``ANALOG:RATE / POINT:RATE`` (1 when the point
  rate is below 1 Hz, or the header's value when a ``SHADOW`` group is present).

Only the layout parameters are computed here (``POINT:USED``, ``FRAMES``,
``DATA_START``, ``ANALOG:USED``, the sign of ``POINT:SCALE``, and
``ROTATION:DATA_START``/``USED`` since rotations are not written); every other
group and parameter is written with its type, dimensions, value, description
and lock, in the given order. What cannot be stored exactly is reported with
a :class:`~bstcodec.errors.DataLossWarning`.
"""

from __future__ import annotations

import copy
import os
import re
import struct
import warnings
from dataclasses import dataclass, field

import numpy as np

from ..coding import channels
from ..errors import DataLossWarning
from ..extras import MAX_HEADER_EVENTS, METADATA, TYPE_BYTE, TYPE_CHAR, TYPE_FLOAT, TYPE_INT, U16_MAX

#: Bytes per C3D block.
BLOCK_BYTES = 512
#: Bytes per C3D word.
WORD_BYTES = 2
#: Block (1-based) where the parameter section starts.
PARAMETER_BLOCK = 2
#: Signature byte of the header and of the parameter section.
SIGNATURE = 0x50
#: Processor type byte of the parameter section: 84 = Intel (83 + 1).
PROCESSOR_INTEL = 84
#: Parameter section byte 0: the first record starts right after the 4-byte section header.
FIRST_RECORD = 1
#: Header word 150 (1-based): 12345 says "four-character event labels".
FOUR_CHAR_LABELS = 0x3039
#: Header word 6: maximum interpolation gap (ezc3d's default).
MAX_INTERPOLATION_GAP = 10

# Header fields: byte offsets of the 16-bit words (0-based word index * 2).
H_POINTS = 1 * WORD_BYTES
H_ANALOG_SAMPLES = 2 * WORD_BYTES
H_FIRST_FRAME = 3 * WORD_BYTES
H_LAST_FRAME = 4 * WORD_BYTES
H_INTERPOLATION_GAP = 5 * WORD_BYTES
H_SCALE = 6 * WORD_BYTES
H_DATA_START = 8 * WORD_BYTES
H_ANALOG_PER_FRAME = 9 * WORD_BYTES
H_FRAME_RATE = 10 * WORD_BYTES
H_FOUR_CHAR = 149 * WORD_BYTES
#: The event block: key (word 150, H_FOUR_CHAR), count (word 151), 18 float times
#: (words 153-188), 18 display flag bytes (words 189-197), 18 four-byte labels (words 199-234).
H_EVENT_COUNT = 150 * WORD_BYTES
H_EVENT_TIMES = 152 * WORD_BYTES
H_EVENT_DISPLAY = 188 * WORD_BYTES
H_EVENT_LABELS = 198 * WORD_BYTES

#: Most frames ezc3d reads back (POINT:FRAMES is a 16-bit word, 0xFFFF means "see the header").
MAX_FRAMES = 0xFFFE
#: Parameters that only describe the storage layout: computed here, whatever the input says.
LAYOUT_PARAMETERS = frozenset(
    {("POINT", "DATA_START"), ("POINT", "FRAMES"), ("POINT", "USED"), ("ANALOG", "USED"), ("ROTATION", "DATA_START")}
)
INT16_MIN, INT16_MAX = -(1 << 15), (1 << 15) - 1
INT8_MIN, INT8_MAX = -(1 << 7), (1 << 7) - 1
U8_MAX = 0xFF
#: Longest name or description (its length is a signed byte).
MAX_TEXT = 127
#: Largest parameter dimension and number of dimensions (bytes).
MAX_DIMENSION = 255
#: Largest offset between two parameter records (unsigned 16-bit).
MAX_RECORD_BYTES = 0xFFFF
#: Bytes before the first record of the parameter section.
SECTION_HEADER_BYTES = 4
#: Largest parameter section (its block count is a byte).
MAX_PARAMETER_BLOCKS = 255
#: Entries per LABELS, SCALE, ... parameter before LABELS2, SCALE2, ... continue it.
PER_PARAMETER = 255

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
#: Default POINT:SCALE (float format, unit scale).
FLOAT_SCALE = -1.0

_I1, _I2, _U2, _F4 = np.dtype("<i1"), np.dtype("<i2"), np.dtype("<u2"), np.dtype("<f4")
_U4 = np.dtype("<u4")
_NUMERIC = {TYPE_BYTE: _I1, TYPE_INT: _I2, TYPE_FLOAT: _F4}
_TEXT_ENCODING = "utf-8"


@dataclass
class _AnalogLayout:
    """Per-channel reproduction parameters, as ezc3d applies them, and the representation found for each."""

    scales: np.ndarray  # (C,) float64
    offsets: np.ndarray  # (C,) int64, absolute values
    gen: float
    fits: list[channels.Channel] = field(default_factory=list)


# --------------------------------------------------------------------------- entry point


def write(
    path: str | os.PathLike,
    *,
    parameters: dict,
    points: np.ndarray,
    residuals: np.ndarray | None = None,
    camera_masks: np.ndarray | None = None,
    analogs: np.ndarray | None = None,
    first_frame: int = 0,
    rate: float,
    events=None,
) -> None:
    """Write a C3D file that ezc3d reads back as given.

    Parameters
    ----------
    path
        Output file (overwritten).
    parameters
        ezc3d-style groups: group -> {"__METADATA__": {"DESCRIPTION", "IS_LOCKED"},
        name -> {"type": -1|1|2|4, "description", "is_locked", "value"}}, in file
        order (``value``: list of str for CHAR, an array shaped as the C3D
        dimensions in Fortran order otherwise). Not modified.
    points
        (F, P, 3) coordinates in the file's units.
    residuals
        (F, P) residuals as ezc3d reads them (negative: missing sample), or None:
        samples with a NaN coordinate are missing, the others have residual 0.
    camera_masks
        (F, P) camera masks (bit i = camera i, 7 cameras), or None (0).
    analogs
        (C, F * samples per frame) analog values as ezc3d reads them, or None.
    first_frame
        0-based index of the first frame (ezc3d's ``header.points.first_frame``).
    rate
        Frame rate in Hz (header; ``POINT:RATE`` keeps its value when present).
    events
        :class:`~bstcodec.extras.HeaderEvents` for the header's event block, or None.

    Notes
    -----
    The integer format is used when ``POINT:SCALE`` > 0 and every point,
    residual and analog sample is exactly representable in it; otherwise the
    float format, with ``POINT:SCALE`` made negative.
    """
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 3 or points.shape[2] != 3:
        raise ValueError(f"points must be an (F, P, 3) array, got shape {points.shape}")
    n_frames, n_points = points.shape[:2]
    if not 1 <= n_frames <= MAX_FRAMES:
        raise ValueError(f"a C3D file holds 1 to {MAX_FRAMES} frames, not {n_frames}")
    residuals = _optional(residuals, (n_frames, n_points), "residuals", np.float64)
    camera_masks = _optional(camera_masks, (n_frames, n_points), "camera_masks", np.int64)
    analogs = _analog_array(analogs, n_frames)
    lost: list[str] = []
    if camera_masks is not None and (camera_masks & ~CAMERA_MASK).any():
        lost.append("camera mask bits above the 7th are not stored")
    params = _working_copy(parameters, lost)
    _ensure_rates(params, rate, analogs.shape[0], analogs.shape[1] // n_frames, lost)
    layout = _analog_layout(params, analogs, lost)
    present = np.isfinite(points).all(axis=2) if residuals is None else residuals >= 0
    scales, want_integer = _point_scales(params, n_points, lost)
    data = None
    if want_integer:
        data = _integer_data(points, present, residuals, camera_masks, analogs, scales, layout)
    if data is None:
        data = _float_data(points, present, residuals, camera_masks, analogs, scales, layout, lost)
    integer = data.dtype == _I2
    _set_layout(params, n_points, n_frames, analogs.shape[0], integer)
    spf = analogs.shape[1] // n_frames if analogs.shape[0] else _ezc3d_samples_per_frame(params, 0)
    sections = _sections(params, data, (n_points, analogs.shape[0], spf), first_frame, rate, lost)
    if events is not None:
        sections[0] = _with_events(sections[0], events)
    if lost:
        warnings.warn("C3D output: " + "; ".join(lost), DataLossWarning, stacklevel=2)
    with open(path, "wb") as f:
        for section in sections:
            f.write(section)


def _optional(array, shape: tuple[int, int], what: str, dtype) -> np.ndarray | None:
    if array is None:
        return None
    array = np.asarray(array, dtype=dtype)
    if array.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {array.shape}")
    return array


def _analog_array(analogs, n_frames: int) -> np.ndarray:
    """(C, N) float64 analogs (C may be 0), N a whole number of samples per frame."""
    if analogs is None:
        return np.zeros((0, 0))
    analogs = np.asarray(analogs, dtype=np.float64)
    if analogs.ndim != 2:
        raise ValueError(f"analogs must be a (channels, samples) array, got shape {analogs.shape}")
    if not analogs.size:
        return np.zeros((0, 0))
    if analogs.shape[1] % n_frames:
        raise ValueError(f"{analogs.shape[1]} analog samples are not a whole number per frame ({n_frames} frames)")
    return analogs


# --------------------------------------------------------------------------- parameters in


def _working_copy(parameters: dict, lost: list[str]) -> dict:
    """Deep copy with group metadata filled in and rotations (not written) disabled."""
    params = {}
    for group, content in parameters.items():
        params[group] = copy.deepcopy(dict(content))
        params[group].setdefault(METADATA, {"DESCRIPTION": "", "IS_LOCKED": False})
    if _first(params, "ROTATION", "USED", 0.0):
        lost.append("rotation data is not written (ROTATION:USED set to 0)")
    return params


def _value(params: dict, group: str, name: str) -> np.ndarray | None:
    """A numeric parameter's values, flat (None when absent)."""
    try:
        return np.asarray(params[group][name]["value"], dtype=np.float64).ravel(order="F")
    except KeyError:
        return None


def _first(params: dict, group: str, name: str, default: float) -> float:
    values = _value(params, group, name)
    return float(values[0]) if values is not None and values.size else default


def _continued(params: dict, group: str, name: str) -> np.ndarray:
    """NAME, NAME2, NAME3, ... concatenated, as ezc3d does for ANALOG:SCALE and OFFSET."""
    parts = []
    i = 1
    while True:
        values = _value(params, group, name if i == 1 else f"{name}{i}")
        if values is None:
            break
        parts.append(values)
        i += 1
    return np.concatenate(parts) if parts else np.zeros(0)


def _new_parameter(kind: int, value, locked: bool = False) -> dict:
    return {"type": kind, "description": "", "is_locked": locked, "value": value}


def _ensure_rates(params: dict, rate: float, n_channels: int, spf: int, lost: list[str]) -> None:
    """POINT:RATE when absent; ANALOG:RATE when ezc3d would derive other samples per frame from it."""
    point = params.setdefault("POINT", {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}})
    if _value(params, "POINT", "RATE") is None or not _value(params, "POINT", "RATE").size:
        point["RATE"] = _new_parameter(TYPE_FLOAT, np.array([float(rate)]), locked=True)
    if not n_channels or _ezc3d_samples_per_frame(params, spf) == spf:
        return
    point_rate = _first(params, "POINT", "RATE", 0.0)
    if int(point_rate) == 0:
        lost.append(f"POINT:RATE {point_rate:g} makes ezc3d read 1 analog sample per frame: set to {rate:g}")
        point["RATE"]["value"] = np.array([float(rate)])
        point_rate = float(np.float32(rate))
    analog = params.setdefault("ANALOG", {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}})
    old = _first(params, "ANALOG", "RATE", 0.0)
    new = float(np.float32(spf * point_rate))
    if "RATE" not in analog:
        analog["RATE"] = _new_parameter(TYPE_FLOAT, np.array([new]), locked=True)
    else:
        analog["RATE"]["value"] = np.array([new])
        lost.append(f"ANALOG:RATE {old:g} does not give {spf} samples per frame: set to {new:g}")
    if _ezc3d_samples_per_frame(params, spf) != spf:
        lost.append(f"ezc3d will not read {spf} analog samples per frame from these rates")


def _ezc3d_samples_per_frame(params: dict, header_spf: int) -> int:
    """Analog samples per frame as ezc3d derives them from the parameters (``c3d::updateHeader``)."""
    point_rate = _first(params, "POINT", "RATE", 0.0)
    if int(point_rate) == 0:
        return 1
    ratio = int(max(_first(params, "ANALOG", "RATE", 0.0), 0.0) / point_rate)
    if ratio != header_spf and header_spf == 1 and "SHADOW" in params:
        return 1  # ezc3d trusts the header (and resets ANALOG:RATE to 1) for SHADOW's files
    return ratio


def _analog_layout(params: dict, analogs: np.ndarray, lost: list[str]) -> _AnalogLayout:
    """How ezc3d scales each channel (short parameters completed) and the exact representation of each.

    The representations come from :func:`bstcodec.coding.channels.fit_channel` with the
    channel's (SCALE, GEN_SCALE, |OFFSET|): an integer lattice, float32 values, or none.
    """
    n_channels = analogs.shape[0]
    if not n_channels:
        return _AnalogLayout(np.zeros(0), np.zeros(0, dtype=np.int64), 1.0)
    shadow = "SHADOW" in params  # ezc3d assumes scale 1 and offset 0 when SHADOW's files leave them empty
    for name, kind, fill in (("SCALE", TYPE_FLOAT, 1), ("OFFSET", TYPE_INT, 0)):
        values = _continued(params, "ANALOG", name)
        if len(values) < n_channels and not (shadow and not len(values)):
            if len(values):  # an absent or empty parameter is simply created
                lost.append(f"ANALOG:{name} has {len(values)} values for {n_channels} channels: completed with {fill}")
            _set_continued(params, name, kind, np.concatenate([values, np.full(n_channels - len(values), fill)]))
    scales = _continued(params, "ANALOG", "SCALE")
    offsets = _continued(params, "ANALOG", "OFFSET").astype(np.int64)
    scales = scales[:n_channels] if len(scales) else np.ones(n_channels)
    offsets = np.abs(offsets[:n_channels]) if len(offsets) else np.zeros(n_channels, dtype=np.int64)
    gen = _value(params, "ANALOG", "GEN_SCALE")
    if gen is None or not gen.size:
        params.setdefault("ANALOG", {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}})
        params["ANALOG"]["GEN_SCALE"] = _new_parameter(TYPE_FLOAT, np.array([1.0]))
        gen = np.ones(1)
    layout = _AnalogLayout(scales.astype(np.float64), offsets, float(gen[0]))
    layout.fits = [
        channels.fit_channel(v, [(float(layout.scales[i]), layout.gen, int(layout.offsets[i]))])
        for i, v in enumerate(analogs)
    ]
    return layout


def _set_continued(params: dict, name: str, kind: int, values: np.ndarray) -> None:
    """ANALOG:NAME, NAME2, ... holding ``values``, 255 per parameter."""
    group = params.setdefault("ANALOG", {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}})
    for i, start in enumerate(range(0, len(values), PER_PARAMETER)):
        key = name if i == 0 else f"{name}{i + 1}"
        chunk = np.asarray(values[start : start + PER_PARAMETER])
        if key in group:
            group[key]["value"] = chunk
        else:
            group[key] = _new_parameter(kind, chunk)


def _point_scales(params: dict, n_points: int, lost: list[str]) -> tuple[np.ndarray, bool]:
    """Per-point |scale| (``POINT:SCALE[p]``, else ``[0]``, as stored in float32) and whether it asks for integers."""
    values = _continued(params, "POINT", "SCALE")
    if values.size and not (np.isfinite(values[0]) and values[0] != 0):
        lost.append(f"POINT:SCALE {values[0]:g} cannot scale the points: set to {FLOAT_SCALE:g}")
        params["POINT"]["SCALE"]["value"] = np.array([FLOAT_SCALE])
        values = np.array([FLOAT_SCALE])
    if not values.size:
        values = np.array([FLOAT_SCALE])
    stored = np.abs(values.astype(_F4).astype(np.float64))
    per_point = stored[:n_points] if len(stored) >= n_points else np.full(n_points, stored[0])
    return per_point, bool(values[0] > 0)


def _set_layout(params: dict, n_points: int, n_frames: int, n_channels: int, integer: bool) -> None:
    """Layout parameters: counts, the sign of POINT:SCALE (DATA_START is set with the section sizes)."""
    _set_scalar(params, "POINT", "USED", n_points, TYPE_INT)
    _set_scalar(params, "POINT", "FRAMES", n_frames, TYPE_INT)
    _set_scalar(params, "POINT", "DATA_START", 0, TYPE_INT)
    params.setdefault("ANALOG", {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}})
    _set_scalar(params, "ANALOG", "USED", n_channels, TYPE_INT)
    if "ROTATION" in params:
        _set_scalar(params, "ROTATION", "USED", 0, TYPE_INT)
        _set_scalar(params, "ROTATION", "DATA_START", 0, TYPE_INT)
    sign = 1.0 if integer else -1.0
    point = params["POINT"]
    names = [n for n in point if n == "SCALE" or re.fullmatch(r"SCALE[0-9]+", n)]
    for name in names:
        point[name]["value"] = sign * np.abs(np.asarray(point[name]["value"], dtype=np.float64))
    if "SCALE" not in point or not np.asarray(point["SCALE"]["value"]).size:
        point["SCALE"] = _new_parameter(TYPE_FLOAT, np.array([FLOAT_SCALE]), locked=True)


def _set_scalar(params: dict, group: str, name: str, value: float, kind: int) -> None:
    """Set a one-value parameter, keeping its type, description and lock (new ones are locked)."""
    target = params[group]
    if name not in target:
        target[name] = _new_parameter(kind, None, locked=True)
    kind = int(target[name]["type"])
    dtype = np.float64 if kind == TYPE_FLOAT else np.int64
    target[name]["value"] = np.array([value], dtype=dtype)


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


# --------------------------------------------------------------------------- file sections


def _sections(
    params: dict,
    data: np.ndarray,
    counts: tuple[int, int, int],
    first_frame: int,
    rate: float,
    lost: list[str],
) -> list[bytes]:
    """Header, parameter section and data section, each a whole number of blocks.

    ``counts`` are the points, analog channels and analog samples per frame.
    """
    data_start = PARAMETER_BLOCK + len(_parameter_section(params, [])) // BLOCK_BYTES
    data_bytes = _pad(data.tobytes())
    _set_scalar(params, "POINT", "DATA_START", data_start, TYPE_INT)
    if "ROTATION" in params:  # past the data: nothing to read there (USED is 0)
        _set_scalar(params, "ROTATION", "DATA_START", data_start + len(data_bytes) // BLOCK_BYTES, TYPE_INT)
    parameter_bytes = _parameter_section(params, lost)
    scale = _first(params, "POINT", "SCALE", FLOAT_SCALE)
    header = _header(counts, first_frame, data.shape[0], scale, data_start, rate)
    return [header, parameter_bytes, data_bytes]


def _pad(blob: bytes) -> bytes:
    return blob + bytes(-len(blob) % BLOCK_BYTES)


def _header(
    counts: tuple[int, int, int], first_frame: int, n_frames: int, scale: float, data_start: int, rate: float
) -> bytes:
    """The 512-byte header block (frame numbers 1-based; ``counts``: points, channels, samples per frame)."""
    n_points, n_channels, spf = counts
    if not 0 <= first_frame < U16_MAX:
        raise ValueError(f"the first frame {first_frame} does not fit the C3D header (0 to {U16_MAX - 1})")
    if n_points > U16_MAX:
        raise ValueError(f"{n_points} points do not fit the C3D header")
    header = bytearray(BLOCK_BYTES)
    header[0], header[1] = PARAMETER_BLOCK, SIGNATURE
    struct.pack_into("<H", header, H_POINTS, n_points)
    struct.pack_into("<H", header, H_ANALOG_SAMPLES, min(n_channels * spf, U16_MAX))
    struct.pack_into("<H", header, H_FIRST_FRAME, first_frame + 1)
    struct.pack_into("<H", header, H_LAST_FRAME, min(first_frame + n_frames, U16_MAX))
    struct.pack_into("<H", header, H_INTERPOLATION_GAP, MAX_INTERPOLATION_GAP)
    struct.pack_into("<f", header, H_SCALE, scale)
    struct.pack_into("<H", header, H_DATA_START, data_start)
    struct.pack_into("<H", header, H_ANALOG_PER_FRAME, min(spf, U16_MAX))
    struct.pack_into("<f", header, H_FRAME_RATE, rate)
    struct.pack_into("<H", header, H_FOUR_CHAR, FOUR_CHAR_LABELS)
    return bytes(header)


def _with_events(header: bytes, events) -> bytes:
    """``header`` with the event block of ``events`` (a :class:`~bstcodec.extras.HeaderEvents`), verbatim."""
    out = bytearray(header)
    struct.pack_into("<H", out, H_FOUR_CHAR, events.key)
    struct.pack_into("<H", out, H_EVENT_COUNT, events.count)
    out[H_EVENT_TIMES : H_EVENT_TIMES + 4 * MAX_HEADER_EVENTS] = np.asarray(events.times, dtype="<f4").tobytes()
    out[H_EVENT_DISPLAY : H_EVENT_DISPLAY + MAX_HEADER_EVENTS] = np.asarray(events.display, dtype=np.uint8).tobytes()
    out[H_EVENT_LABELS : H_EVENT_LABELS + 4 * MAX_HEADER_EVENTS] = b"".join(events.labels)
    return bytes(out)


def _parameter_section(params: dict, lost: list[str]) -> bytes:
    """The parameter section: section header, then the records of every group, padded to blocks."""
    records = []
    for index, (group, content) in enumerate(params.items(), start=1):
        meta = content.get(METADATA, {})
        if group:  # ezc3d reads a nameless group for an unused group id: keep the id, write no record
            records.append(_record(-index, group, bool(meta.get("IS_LOCKED")), b"", meta.get("DESCRIPTION", ""), lost))
        for name in (n for n in content if n != METADATA):
            records.append(_parameter_record(index, group, name, content[name], lost))
    body = b"".join(records) + bytes(1)  # a zero name length ends the section
    n_blocks = -(-(len(body) + SECTION_HEADER_BYTES) // BLOCK_BYTES)
    if n_blocks > MAX_PARAMETER_BLOCKS:
        raise ValueError(f"the parameters need {n_blocks} blocks; a C3D parameter section holds {MAX_PARAMETER_BLOCKS}")
    return _pad(bytes([FIRST_RECORD, SIGNATURE, n_blocks, PROCESSOR_INTEL]) + body)


def _parameter_record(index: int, group: str, name: str, p: dict, lost: list[str]) -> bytes:
    kind = int(p["type"])
    dims, data = _encode_value(kind, p["value"], f"{group}:{name}")
    content = struct.pack("<bB", kind, len(dims)) + bytes(dims) + data
    return _record(index, name, bool(p.get("is_locked", False)), content, p.get("description", ""), lost)


def _record(index: int, name: str, locked: bool, content: bytes, description: str, lost: list[str]) -> bytes:
    """A group (negative ``index``) or parameter record: name, offset to the next record, content, description."""
    raw = _encode_text(name)
    if not 0 < len(raw) <= MAX_TEXT:
        raise ValueError(f"C3D names have 1 to {MAX_TEXT} bytes, got {name!r}")
    desc = _encode_text(description)
    if len(desc) > MAX_TEXT:
        lost.append(f"the description of {name} is cut to {MAX_TEXT} bytes")
        desc = desc[:MAX_TEXT]
    tail = content + bytes([len(desc)]) + desc
    if WORD_BYTES + len(tail) > MAX_RECORD_BYTES:
        raise ValueError(f"{name} holds {len(content)} bytes: more than a C3D parameter record can")
    head = struct.pack("<bb", -len(raw) if locked else len(raw), index) + raw
    return head + struct.pack("<H", WORD_BYTES + len(tail)) + tail


def _encode_text(text: str) -> bytes:
    return str(text).encode(_TEXT_ENCODING, errors="surrogateescape")


def _encode_value(kind: int, value, what: str) -> tuple[list[int], bytes]:
    """C3D dimensions and value bytes of a parameter."""
    if kind == TYPE_CHAR:
        return _encode_strings([str(v) for v in value], what)
    if kind not in _NUMERIC:
        raise ValueError(f"{what} has the unknown type {kind}")
    array = np.asarray(value)
    dims = list(array.shape) if array.ndim else [1]
    _check_dimensions(dims, what)
    flat = array.ravel(order="F")
    if kind == TYPE_FLOAT:
        return dims, flat.astype(_F4).tobytes()
    return dims, _integers(flat, kind, what).tobytes()


def _integers(flat: np.ndarray, kind: int, what: str) -> np.ndarray:
    """BYTE/INT values as signed bytes/words; unsigned values up to 255/65535 are accepted (and wrap)."""
    dtype = _NUMERIC[kind]
    low, high = (INT8_MIN, U8_MAX) if kind == TYPE_BYTE else (INT16_MIN, U16_MAX)
    ints = np.asarray(flat, dtype=np.int64)
    if ints.size and (ints.min() < low or ints.max() > high):
        raise ValueError(f"{what} holds values outside {low}..{high}")
    return (ints & ((1 << (8 * dtype.itemsize)) - 1)).astype(dtype.str.replace("i", "u")).view(dtype)


def _encode_strings(strings: list[str], what: str) -> tuple[list[int], bytes]:
    """CHAR dimensions [length, count...] and the space-padded strings (ezc3d trims trailing spaces)."""
    raw = [_encode_text(s) for s in strings]
    length = max([len(r) for r in raw] + [1])  # one column at least: ezc3d reads 0-wide strings as none
    if not raw:
        return [0], b""
    dims = [length] if len(raw) == 1 else [length] + _count_dimensions(len(raw), what)
    _check_dimensions(dims, what)
    return dims, b"".join(r.ljust(length, b" ") for r in raw)


def _count_dimensions(count: int, what: str) -> list[int]:
    """Dimensions (each at most 255) whose product is ``count``."""
    if count <= MAX_DIMENSION:
        return [count]
    for a in range(MAX_DIMENSION, 1, -1):
        if count % a == 0 and count // a <= MAX_DIMENSION:
            return [a, count // a]
    raise ValueError(f"{what} holds {count} strings, which do not fit two C3D dimensions of at most 255")


def _check_dimensions(dims: list[int], what: str) -> None:
    if len(dims) > MAX_DIMENSION or any(d > MAX_DIMENSION for d in dims):
        raise ValueError(f"{what} has dimensions {dims}: C3D dimensions are at most {MAX_DIMENSION}")
