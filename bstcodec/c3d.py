"""C3D in and out through ezc3d, with the format's quirks handled in one place."""

from __future__ import annotations

import copy
import os
import warnings
from pathlib import Path

import numpy as np

from .errors import DataLossWarning, InputError, UnsupportedError
from .extras import CAMERA_BITS, METADATA, Extras
from .motion import XYZ, Motion
from .units import mm_per_unit

#: Parameters holding point labels: LABELS, then LABELS2, LABELS3, ... (> 255 markers).
LABEL_PARAMETERS = ("LABELS",) + tuple(f"LABELS{i}" for i in range(2, 100))
#: Residual written for a missing sample (C3D convention: negative = invalid).
MISSING_RESIDUAL = -1.0
#: Rows of ezc3d's points array: x, y, z, 1.
HOMOGENEOUS = 4
#: Parameters that describe the storage layout; ezc3d rewrites them.
LAYOUT_PARAMETERS = {("POINT", "DATA_START"), ("POINT", "FRAMES"), ("POINT", "USED"), ("ANALOG", "USED")}


def _open(path: str | os.PathLike):
    import ezc3d

    p = Path(path)
    if not p.is_file():
        raise InputError(f"{p}: no such file")
    try:
        return ezc3d.c3d(str(p), extract_forceplat_data=False)
    except (RuntimeError, OSError, ValueError, IndexError) as exc:
        message = str(exc).split(":")[0].strip()
        if "MIPS" in str(exc) or "processor" in str(exc).lower():
            raise UnsupportedError(
                f"{p}: SGI/MIPS processor format is not supported (ezc3d reads Intel and DEC files only)"
            ) from exc
        raise InputError(f"{p}: not a readable C3D file ({message})") from exc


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


def _unpack_cameras(packed: np.ndarray) -> np.ndarray:
    bits = (packed.T[None, :, :] >> np.arange(CAMERA_BITS)[:, None, None]) & 1
    return bits.astype(bool)


def read_c3d(path: str | os.PathLike) -> Motion:
    """Read a C3D file: marker trajectories plus, in ``extras``, everything else it holds.

    Samples with a negative residual or NaN coordinates are missing (NaN).
    """
    c = _open(path)
    points = c["data"]["points"]
    n_points = points.shape[1]
    if n_points == 0:
        raise InputError(f"{path}: the file has no 3D points to encode")
    if points.shape[2] == 0:
        raise InputError(f"{path}: the file has no frames")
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
    )
    return Motion(
        points=xyz,
        labels=read_labels(parameters, n_points),
        rate=float(c["header"]["points"]["frame_rate"]),
        first_frame=int(c["header"]["points"]["first_frame"]),
        units=units,
        extras=extras,
    )


def _trivial_residuals(residuals: np.ndarray, xyz: np.ndarray) -> bool:
    """True when residuals say only 'missing' (-1) or 'valid' (0): implied by the mask."""
    missing = ~np.isfinite(xyz).all(axis=2)
    return bool(np.array_equal(residuals, np.where(missing, MISSING_RESIDUAL, 0.0)))


def _cameras_or_none(masks) -> np.ndarray | None:
    if masks is None or not np.asarray(masks).any():
        return None
    return _pack_cameras(np.asarray(masks, dtype=bool))


def write_c3d(motion: Motion, path: str | os.PathLike) -> None:
    """Write ``motion`` as a float C3D in its original units, with every stored extra.

    Missing samples get residual -1. Parameters, analog channels, residuals and
    camera masks come from ``motion.extras`` when present.
    """
    import ezc3d

    extras = motion.extras if isinstance(motion.extras, Extras) else None
    c = ezc3d.c3d()
    factor = mm_per_unit(motion.units)
    f, p = motion.n_frames, motion.n_markers
    if extras is not None:
        _set_parameters(c, extras.parameters, p)
    data = np.ones((HOMOGENEOUS, p, f))
    data[:XYZ] = np.transpose(motion.points, (2, 1, 0)) / factor
    missing = ~np.isfinite(motion.points).all(axis=2).T
    data[:XYZ, missing] = np.nan
    if extras is not None and extras.residuals is not None:
        residuals = extras.residuals.T[None].copy()
        residuals[0, missing] = np.minimum(residuals[0, missing], MISSING_RESIDUAL)
    else:
        residuals = np.where(missing, MISSING_RESIDUAL, 0.0)[None]
    cameras = np.zeros((CAMERA_BITS, p, f), dtype=bool)
    if extras is not None and extras.camera_masks is not None:
        cameras = _unpack_cameras(extras.camera_masks)
    c["parameters"]["POINT"]["RATE"]["value"] = np.array([motion.rate])
    c["parameters"]["POINT"]["LABELS"]["value"] = list(motion.labels) if p else []
    for name in LABEL_PARAMETERS[1:]:
        if name in c["parameters"]["POINT"]:
            c["parameters"]["POINT"][name]["value"] = []
    c["parameters"]["POINT"]["UNITS"]["value"] = [motion.units]
    c["data"]["points"] = data
    c["data"]["meta_points"] = {"residuals": residuals, "camera_masks": cameras}
    if extras is not None and extras.analogs is not None and extras.analogs.size:
        c["data"]["analogs"] = extras.analogs[None]
        _fit_analog_labels(c, extras.analogs.shape[0])
    c["header"]["points"]["first_frame"] = motion.first_frame
    c.write(str(path))


def _set_parameters(c, parameters: dict, n_points: int) -> None:
    """Copy stored groups into a fresh ezc3d object, reporting what ezc3d cannot write."""
    lost = []
    for group, content in parameters.items():
        target = copy.deepcopy(content)
        target.setdefault(METADATA, {"DESCRIPTION": "", "IS_LOCKED": False})
        for name in [n for n in target if (group, n) in LAYOUT_PARAMETERS]:
            del target[name]
        c["parameters"][group] = target
    labels = parameters.get("POINT", {}).get("LABELS", {}).get("value", [])
    if len(labels) > n_points:
        lost.append(f"POINT:LABELS beyond the {n_points} points ({len(labels) - n_points} unused labels)")
    if lost:
        warnings.warn(
            "ezc3d cannot write " + "; ".join(lost) + " (they stay in the .bst file)", DataLossWarning, stacklevel=3
        )


def _fit_analog_labels(c, n_channels: int) -> None:
    labels = list(c["parameters"]["ANALOG"].get("LABELS", {}).get("value", []))
    i = 2
    while f"LABELS{i}" in c["parameters"]["ANALOG"]:
        labels += list(c["parameters"]["ANALOG"][f"LABELS{i}"]["value"])
        c["parameters"]["ANALOG"][f"LABELS{i}"]["value"] = []
        i += 1
    labels = (labels + [f"A{k + 1}" for k in range(len(labels), n_channels)])[:n_channels]
    c["parameters"]["ANALOG"]["LABELS"]["value"] = labels
