"""C3D in (through ezc3d) and out (through :mod:`bstcodec.io.c3dwriter`), the format's quirks in one place."""

from __future__ import annotations

import copy
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import DataLossWarning, InputError, TruncatedInputWarning
from ..extras import (
    EVENT_LABEL_BYTES,
    MAX_HEADER_EVENTS,
    METADATA,
    TYPE_CHAR,
    TYPE_FLOAT,
    TYPE_INT,
    Extras,
    HeaderEvents,
)
from ..motion import XYZ, Motion
from ..units import mm_per_unit
from . import c3dcheck, c3dlayout, c3dwriter

#: Parameters holding point labels: LABELS, then LABELS2, LABELS3, ... (> 255 markers).
LABEL_PARAMETERS = ("LABELS",) + tuple(f"LABELS{i}" for i in range(2, 100))
#: Residual written for a missing sample (C3D convention: negative = invalid).
MISSING_RESIDUAL = -1.0
#: Parameters that describe the storage layout; the writer computes them.
LAYOUT_PARAMETERS = c3dwriter.LAYOUT_PARAMETERS


def _open(path: str | os.PathLike):
    """ezc3d's reading of ``path`` (a MIPS file through its Intel image), the bytes it read, the
    file's bytes, and the frame count its POINT:FRAMES parameter declares (None: unknown)."""
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    declared = c3dcheck.declared_frames(p)
    data = p.read_bytes()
    try:
        c, image = c3dlayout.ezc3d_view(data)
    except (RuntimeError, OSError, ValueError, IndexError) as exc:
        message = str(exc).split(":")[0].strip()
        raise InputError(f"{p}: not a readable C3D file ({message})") from exc
    return c, image, data, declared


def read_labels(parameters: dict, n_points: int) -> list[str]:
    """Point labels from LABELS, LABELS2, ...; missing ones are empty strings."""
    labels: list[str] = []
    for name in LABEL_PARAMETERS:
        if name not in parameters.get("POINT", {}):
            break
        labels.extend(str(v).strip() for v in parameters["POINT"][name]["value"])
    labels = labels[:n_points]
    return labels + [""] * (n_points - len(labels))


def _plain_parameters(c) -> dict:
    """ezc3d's parameter mapping as plain nested dicts (deep-copied)."""
    out = {}
    for group in c["parameters"]:
        out[group] = {name: copy.deepcopy(dict(value)) for name, value in c["parameters"][group].items()}
    return out


def _pack_cameras(masks: np.ndarray) -> np.ndarray:
    """(7, P, F) booleans to (F, P) bytes, bit i for camera i."""
    weights = (1 << np.arange(masks.shape[0], dtype=np.uint16))[:, None, None]
    return np.transpose((masks * weights).sum(axis=0), (1, 0)).astype(np.uint8)


def read_c3d(path: str | os.PathLike) -> Motion:
    """Read a C3D file: marker trajectories plus, in ``extras``, everything else it holds (and, in
    ``extras.layout``, its bytes as layout, from which :func:`write_c3d` gives them back).

    Samples with a negative residual or NaN coordinates are missing (NaN).
    """
    c, image, data, declared = _open(path)
    points = c["data"]["points"]
    if points.shape[1] == 0:
        raise InputError(f"{path}: the file has no 3D points to encode")
    if points.shape[2] == 0:
        truncated = f" (truncated: POINT:FRAMES declares {declared})" if declared else ""
        raise InputError(f"{path}: the file has no frames{truncated}")
    if declared is not None and points.shape[2] < declared:
        warnings.warn(
            f"{path}: truncated C3D file: POINT:FRAMES declares {declared} frames, "
            f"the file holds {points.shape[2]}; those are read",
            TruncatedInputWarning,
            stacklevel=2,
        )
    motion = motion_of(c, image)
    layout = c3dlayout.capture(
        data, motion.extras.parameters, motion.points, motion.extras.analogs, mm_per_unit(motion.units)
    )
    if layout is not None:
        layout.context = c3dlayout.context_key(motion)
    motion.extras.layout = layout
    return motion


def motion_of(c, image: bytes) -> Motion:
    """The recording ezc3d read (``c``) from the Intel or DEC C3D bytes ``image`` (no layout)."""
    points = c["data"]["points"]
    n_points = points.shape[1]
    parameters = _plain_parameters(c)
    units_value = parameters.get("POINT", {}).get("UNITS", {}).get("value", ["mm"])
    units = (str(units_value[0]).strip() if len(units_value) else "") or "mm"
    factor = mm_per_unit(units)
    xyz = np.transpose(points[:XYZ], (2, 1, 0)).astype(np.float64) * factor
    meta = c["data"]["meta_points"]
    residuals = np.transpose(meta["residuals"][0], (1, 0)).astype(np.float64) if meta["residuals"].size else None
    if residuals is not None:
        xyz[residuals < 0] = np.nan
    analogs = c["data"]["analogs"]
    extras = Extras(
        parameters=parameters,
        analogs=analogs[0].astype(np.float64) if analogs.size else None,
        residuals=residuals if residuals is not None and not _trivial_residuals(residuals, xyz) else None,
        camera_masks=_cameras_or_none(meta.get("camera_masks")),
        events=header_events(image[: c3dwriter.BLOCK_BYTES], c["header"]["events"]),
    )
    return Motion(
        points=xyz,
        labels=read_labels(parameters, n_points),
        rate=float(c["header"]["points"]["frame_rate"]),
        first_frame=int(c["header"]["points"]["first_frame"]),
        units=units,
        extras=extras,
    )


def header_events(header: bytes, events: dict) -> HeaderEvents | None:
    """The event block of an (Intel) header block: key, count, flags and label bytes from it, times from ezc3d.

    ezc3d converts the times from the file's processor format; the key and the
    count are little-endian words in Intel and DEC files. None for an all-zero block.
    """
    if len(header) < c3dwriter.BLOCK_BYTES or len(events["events_time"]) != MAX_HEADER_EVENTS:
        return None
    labels = header[c3dwriter.H_EVENT_LABELS : c3dwriter.H_EVENT_LABELS + MAX_HEADER_EVENTS * EVENT_LABEL_BYTES]
    block = HeaderEvents(
        key=int.from_bytes(header[c3dwriter.H_FOUR_CHAR : c3dwriter.H_FOUR_CHAR + 2], "little"),
        count=int.from_bytes(header[c3dwriter.H_EVENT_COUNT : c3dwriter.H_EVENT_COUNT + 2], "little"),
        times=np.asarray(events["events_time"], dtype=np.float32),
        display=np.frombuffer(header, dtype=np.uint8, count=MAX_HEADER_EVENTS, offset=c3dwriter.H_EVENT_DISPLAY),
        labels=[labels[i : i + EVENT_LABEL_BYTES] for i in range(0, len(labels), EVENT_LABEL_BYTES)],
    )
    return None if block.empty() else block


def _trivial_residuals(residuals: np.ndarray, xyz: np.ndarray) -> bool:
    """True when residuals say only 'missing' (-1) or 'valid' (0): implied by the mask."""
    missing = ~np.isfinite(xyz).all(axis=2)
    return bool(np.array_equal(residuals, np.where(missing, MISSING_RESIDUAL, 0.0)))


def _cameras_or_none(masks) -> np.ndarray | None:
    if masks is None or not np.asarray(masks).any():
        return None
    return _pack_cameras(np.asarray(masks, dtype=bool))


def write_c3d(motion: Motion, path: str | os.PathLike) -> None:
    """Write ``motion`` as a C3D file in its original units, with every stored extra.

    Parameters, analog channels, residuals and camera masks come from
    ``motion.extras`` when present (see :mod:`bstcodec.io.c3dwriter`: the
    parameters are written verbatim except the layout ones, the integer format
    is kept when every value fits it); otherwise the file is a float C3D with
    the POINT, ANALOG and FORCE_PLATFORM groups ezc3d creates. Missing samples
    (NaN, or a negative stored residual) get a negative residual.
    """
    extras = motion.extras if isinstance(motion.extras, Extras) else None
    if extras is not None and extras.layout is not None and extras.layout.context == c3dlayout.context_key(motion):
        data = c3dlayout.render(extras.layout, motion.points, extras.analogs)
        if data is not None:
            with open(path, "wb") as f:
                f.write(data)
            return
    parameters = _set_parameters(extras.parameters if extras is not None else {}, motion)
    residuals, cameras, analogs = _fitting_extras(extras, motion)
    points = c3dlayout.file_units(motion.points, mm_per_unit(motion.units), c3dlayout.point_scale(parameters))
    c3dwriter.write(
        path,
        parameters=parameters,
        points=points,
        residuals=residuals,
        camera_masks=cameras,
        analogs=analogs,
        first_frame=motion.first_frame,
        rate=motion.rate,
        events=extras.events if extras is not None else None,
    )


def _set_parameters(parameters: dict, motion: Motion) -> dict:
    """The parameters to write: a copy of ``parameters`` (or ezc3d's defaults) agreeing with ``motion``.

    Labels, units and rate are kept as stored when they describe ``motion``
    (POINT:LABELS may hold more labels than points), and replaced otherwise.
    """
    params = copy.deepcopy(parameters) if parameters else _default_parameters(motion.units)
    point = params.setdefault("POINT", {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}})
    if read_labels(params, motion.n_markers) != motion.labels:
        _set_labels(point, motion.labels)
    units = point.get("UNITS", {}).get("value", [])
    if ((str(units[0]).strip() if len(units) else "") or "mm") != motion.units:
        point.setdefault("UNITS", _parameter(TYPE_CHAR, []))["value"] = [motion.units]
    rate = np.asarray(point.get("RATE", {}).get("value", []), dtype=np.float64).ravel()
    if not rate.size or np.float32(rate[0]) != np.float32(motion.rate):
        point.setdefault("RATE", _parameter(TYPE_FLOAT, None, locked=True))["value"] = np.array([motion.rate])
    return params


def _set_labels(point: dict, labels: list[str]) -> None:
    """POINT:LABELS, LABELS2, ... holding ``labels`` (255 each); unneeded continuations are emptied."""
    chunks = [labels[i : i + c3dwriter.PER_PARAMETER] for i in range(0, len(labels), c3dwriter.PER_PARAMETER)]
    for i, name in enumerate(LABEL_PARAMETERS):
        if i >= max(len(chunks), 1) and name not in point:
            break
        point.setdefault(name, _parameter(TYPE_CHAR, []))["value"] = list(chunks[i]) if i < len(chunks) else []


def _parameter(kind: int, value, locked: bool = False) -> dict:
    return {"type": kind, "description": "", "is_locked": locked, "value": value}


def _default_parameters(units: str) -> dict:
    """The groups ezc3d creates for a new file, in ``units`` (layout values are filled in by the writer)."""
    empty_float, empty_int = np.zeros(0), np.zeros(0, dtype=np.int64)

    def group(**members) -> dict:
        return {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}, **members}

    return {
        "POINT": group(
            USED=_parameter(TYPE_INT, np.array([0]), locked=True),
            LABELS=_parameter(TYPE_CHAR, []),
            DESCRIPTIONS=_parameter(TYPE_CHAR, []),
            SCALE=_parameter(TYPE_FLOAT, np.array([c3dwriter.FLOAT_SCALE]), locked=True),
            UNITS=_parameter(TYPE_CHAR, [units]),
            RATE=_parameter(TYPE_FLOAT, np.array([0.0]), locked=True),
            DATA_START=_parameter(TYPE_INT, np.array([0]), locked=True),
            FRAMES=_parameter(TYPE_INT, np.array([0]), locked=True),
        ),
        "ANALOG": group(
            USED=_parameter(TYPE_INT, np.array([0]), locked=True),
            LABELS=_parameter(TYPE_CHAR, []),
            DESCRIPTIONS=_parameter(TYPE_CHAR, []),
            GEN_SCALE=_parameter(TYPE_FLOAT, np.array([1.0])),
            SCALE=_parameter(TYPE_FLOAT, empty_float),
            OFFSET=_parameter(TYPE_INT, empty_int),
            UNITS=_parameter(TYPE_CHAR, []),
            RATE=_parameter(TYPE_FLOAT, np.array([0.0]), locked=True),
            FORMAT=_parameter(TYPE_CHAR, []),
            BITS=_parameter(TYPE_INT, empty_int),
        ),
        "FORCE_PLATFORM": group(
            USED=_parameter(TYPE_INT, np.array([0])),
            TYPE=_parameter(TYPE_INT, empty_int),
            ZERO=_parameter(TYPE_INT, np.array([1, 0])),
            CORNERS=_parameter(TYPE_FLOAT, empty_float),
            ORIGIN=_parameter(TYPE_FLOAT, empty_float),
            CHANNEL=_parameter(TYPE_INT, empty_int),
            CAL_MATRIX=_parameter(TYPE_FLOAT, empty_float),
        ),
    }


def _fitting_extras(extras: Extras | None, motion: Motion) -> tuple:
    """Residuals, camera masks and analogs of ``extras`` that fit ``motion`` (the others are reported)."""
    if extras is None:
        return None, None, None
    shape = (motion.n_frames, motion.n_markers)
    analogs = extras.analogs
    fits = {
        "residuals": extras.residuals is None or np.shape(extras.residuals) == shape,
        "camera masks": extras.camera_masks is None or np.shape(extras.camera_masks) == shape,
        "analog channels": analogs is None or not np.size(analogs) or np.shape(analogs)[1] % motion.n_frames == 0,
    }
    dropped = [name for name, ok in fits.items() if not ok]
    if dropped:
        warnings.warn(
            f"C3D output: the stored {', '.join(dropped)} do not match the {shape[0]} frames x {shape[1]} markers "
            "and are not written",
            DataLossWarning,
            stacklevel=3,
        )
    values = (extras.residuals, extras.camera_masks, analogs)
    return tuple(value if ok else None for value, ok in zip(values, fits.values(), strict=True))
