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
import warnings

import numpy as np

from ..coding import channels
from ..errors import DataLossWarning
from ..extras import METADATA, TYPE_FLOAT, TYPE_INT
from .c3ddata import CAMERA_MASK, _AnalogLayout, _float_data, _integer_data
from .c3dheader import (
    _F4,
    _I2,
    BLOCK_BYTES,
    H_EVENT_COUNT,
    H_EVENT_DISPLAY,
    H_EVENT_LABELS,
    H_FOUR_CHAR,
    PARAMETER_BLOCK,
    _header,
    _pad,
    _parameter_section,
    _with_events,
)

#: The names :mod:`.c3d` (the reader) takes from here; most are defined in :mod:`.c3dheader`.
__all__ = [
    "BLOCK_BYTES",
    "FLOAT_SCALE",
    "H_EVENT_COUNT",
    "H_EVENT_DISPLAY",
    "H_EVENT_LABELS",
    "H_FOUR_CHAR",
    "LAYOUT_PARAMETERS",
    "MAX_FRAMES",
    "PER_PARAMETER",
    "write",
]


#: Most frames ezc3d reads back (POINT:FRAMES is a 16-bit word, 0xFFFF means "see the header").
MAX_FRAMES = 0xFFFE
#: Parameters that only describe the storage layout: computed here, whatever the input says.
LAYOUT_PARAMETERS = frozenset(
    {("POINT", "DATA_START"), ("POINT", "FRAMES"), ("POINT", "USED"), ("ANALOG", "USED"), ("ROTATION", "DATA_START")}
)
#: Entries per LABELS, SCALE, ... parameter before LABELS2, SCALE2, ... continue it.
PER_PARAMETER = 255

#: Default POINT:SCALE (float format, unit scale).
FLOAT_SCALE = -1.0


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
