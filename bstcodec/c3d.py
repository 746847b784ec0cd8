"""C3D in and out through ezc3d, with the format's quirks handled in one place."""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import numpy as np

from .errors import DataLossWarning, InputError, UnsupportedError
from .motion import XYZ, Motion
from .units import mm_per_unit

#: Parameters holding point labels: LABELS, then LABELS2, LABELS3, ... (> 255 markers).
LABEL_PARAMETERS = ("LABELS",) + tuple(f"LABELS{i}" for i in range(2, 100))
#: Residual written for a missing sample (C3D convention: negative = invalid).
MISSING_RESIDUAL = -1.0
#: Rows of ezc3d's points array: x, y, z, 1.
HOMOGENEOUS = 4
#: ezc3d's camera-mask rows per point.
CAMERA_MASK_ROWS = 7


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


def _param(c, group: str, name: str, default=None):
    try:
        return c["parameters"][group][name]["value"]
    except KeyError:
        return default


def read_labels(c, n_points: int) -> list[str]:
    """Point labels from LABELS, LABELS2, ...; missing ones are empty strings."""
    labels: list[str] = []
    for name in LABEL_PARAMETERS:
        value = _param(c, "POINT", name)
        if value is None:
            break
        labels.extend(str(v).strip() for v in value)
    labels = labels[:n_points]
    return labels + [""] * (n_points - len(labels))


def read_c3d(path: str | os.PathLike) -> Motion:
    """Read the marker trajectories of a C3D file.

    Samples with a negative residual or NaN coordinates are missing (NaN).
    """
    c = _open(path)
    points = c["data"]["points"]
    n_points = points.shape[1]
    if n_points == 0:
        raise InputError(f"{path}: the file has no 3D points to encode")
    if points.shape[2] == 0:
        raise InputError(f"{path}: the file has no frames")
    units_value = _param(c, "POINT", "UNITS", ["mm"])
    units = str(units_value[0]).strip() if len(units_value) else "mm"
    factor = mm_per_unit(units or "mm")
    rate = float(c["header"]["points"]["frame_rate"])
    xyz = np.transpose(points[:XYZ], (2, 1, 0)).astype(np.float64) * factor
    residuals = c["data"]["meta_points"]["residuals"]
    if residuals.size:
        xyz[np.transpose(residuals[0], (1, 0)) < 0] = np.nan
    n_analog = c["data"]["analogs"].shape[1] if c["data"]["analogs"].size else 0
    if n_analog:
        warnings.warn(
            f"{path}: {n_analog} analog channels and the C3D parameters are not stored in .bst yet",
            DataLossWarning,
            stacklevel=2,
        )
    return Motion(
        points=xyz,
        labels=read_labels(c, n_points),
        rate=rate,
        first_frame=int(c["header"]["points"]["first_frame"]),
        units=units or "mm",
    )


def write_c3d(motion: Motion, path: str | os.PathLike) -> None:
    """Write ``motion`` as a float C3D in its original units; missing samples get residual -1."""
    import ezc3d

    c = ezc3d.c3d()
    factor = mm_per_unit(motion.units)
    f, p = motion.n_frames, motion.n_markers
    data = np.ones((HOMOGENEOUS, p, f))
    data[:XYZ] = np.transpose(motion.points, (2, 1, 0)) / factor
    missing = ~np.isfinite(motion.points).all(axis=2).T
    data[:XYZ, missing] = np.nan
    residuals = np.zeros((1, p, f))
    residuals[0, missing] = MISSING_RESIDUAL
    c["parameters"]["POINT"]["RATE"]["value"] = [motion.rate]
    c["parameters"]["POINT"]["LABELS"]["value"] = list(motion.labels) if p else []
    c["parameters"]["POINT"]["UNITS"]["value"] = [motion.units]
    c["data"]["points"] = data
    c["data"]["meta_points"] = {
        "residuals": residuals,
        "camera_masks": np.zeros((CAMERA_MASK_ROWS, p, f), dtype=bool),
    }
    c["header"]["points"]["first_frame"] = motion.first_frame
    c.write(str(path))
