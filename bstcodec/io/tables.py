"""Helpers shared by the non-C3D readers and writers."""

from __future__ import annotations

import io
import os
import warnings
from pathlib import Path

import numpy as np

from ..errors import DataLossWarning, InputError, TruncatedInputWarning, UsageError
from ..motion import XYZ, Motion
from ..units import mm_per_unit

#: Significant digits written by the text formats: enough for any float64 to
#: read back as the same float64.
SIGNIFICANT_DIGITS = 17
#: printf format of a coordinate or a time in the text formats.
FLOAT_FORMAT = f"%.{SIGNIFICANT_DIGITS}g"
#: printf format of a frame number.
INT_FORMAT = "%d"
#: Text that :func:`numpy.savetxt` writes for NaN; missing samples become empty fields.
NAN_TEXT = "nan"
#: Text formats number frames from 1 (C3D and TRC convention); ``Motion.first_frame`` is 0-based.
FRAME_NUMBER_BASE = 1
#: Unit of the coordinates stored by the binary formats (.npy, .npz, .h5).
BINARY_UNITS = "mm"
#: ``stacklevel`` pointing a warning at the caller of :func:`bstcodec.io.write`.
CALLER_STACKLEVEL = 4
#: What ``Motion.extras`` stands for in the data-loss messages.
EXTRAS_DESCRIPTION = "analog channels and C3D parameters"
#: Most bytes a binary file's points array may claim per byte of the file: deflate's largest ratio
#: (about 1032:1), so that a damaged file of a few kilobytes cannot make a reader allocate gigabytes.
MAX_EXPANSION = 1032


# --------------------------------------------------------------------------- data loss


def report_lost(target: str, lost: list[str]) -> None:
    """Emit one :class:`DataLossWarning` naming everything ``target`` cannot hold.

    Parameters
    ----------
    target
        The format, e.g. ``".npy"``.
    lost
        Descriptions of what is not written; nothing is emitted when empty.
    """
    if not lost:
        return
    items = lost[0] if len(lost) == 1 else ", ".join(lost[:-1]) + " and " + lost[-1]
    warnings.warn(f"{target} cannot hold {items}", DataLossWarning, stacklevel=CALLER_STACKLEVEL)


def extras_lost(motion: Motion) -> list[str]:
    """``[description]`` when ``motion`` carries extras (analogs, parameters), else ``[]``."""
    return [EXTRAS_DESCRIPTION] if motion.extras is not None else []


def text_missing(points: np.ndarray) -> np.ndarray:
    """(F, P) mask of the samples a text format writes as empty fields (any coordinate not finite)."""
    return ~np.isfinite(points).all(axis=2)


def partial_samples_lost(points: np.ndarray) -> list[str]:
    """Describe the samples whose finite coordinates a text format drops.

    Text formats write a sample whole or not at all (OpenSim reads a sample
    with any empty field as missing), so a sample with some but not all
    coordinates NaN, or with an infinite coordinate, loses its other values.
    """
    dropped = text_missing(points) & ~np.isnan(points).all(axis=2)
    count = int(dropped.sum())
    if not count:
        return []
    return [f"partly missing or infinite samples ({count}, written as missing)"]


# --------------------------------------------------------------------------- text tables


def format_rows(frames: np.ndarray, times: np.ndarray, coords: np.ndarray, delimiter: str, newline: str = "\n") -> str:
    """Format the data rows of a text format; NaN coordinates become empty fields.

    Parameters
    ----------
    frames, times
        (F,) frame numbers and times.
    coords
        (F, P, 3) coordinates in the file's unit; NaN where missing.
    delimiter, newline
        Field and row terminators passed to :func:`numpy.savetxt`.
    """
    n_frames = coords.shape[0]
    table = np.column_stack([frames, times, coords.reshape(n_frames, -1)])
    fmt = [INT_FORMAT, FLOAT_FORMAT] + [FLOAT_FORMAT] * (table.shape[1] - 2)
    buffer = io.StringIO()
    np.savetxt(buffer, table, fmt=fmt, delimiter=delimiter, newline=newline)
    return buffer.getvalue().replace(NAN_TEXT, "")


def blank_missing(points: np.ndarray, factor: float) -> np.ndarray:
    """``points / factor`` with every sample a text format writes as missing set wholly to NaN."""
    coords = points / factor
    coords[text_missing(points)] = np.nan
    return coords


def pad_rows(rows: list[list[str]], width: int, path: Path, *, ended: bool) -> np.ndarray:
    """(F, width) array of stripped cells; short rows are padded with empty (missing) cells.

    ``ended`` says whether the text ends with a line break. Without one, the
    file may have been cut short: a short last row is refused (padding would
    read the cut-off coordinates as missing), and a full one is read with a
    :class:`TruncatedInputWarning` (its last value may be cut too).

    Raises
    ------
    InputError
        When a row has more than ``width`` fields, or the last one is short with no line end.
    """
    for index, row in enumerate(rows):
        if len(row) > width:
            raise InputError(f"{path}: data row {index + 1} has {len(row)} fields, expected {width}")
    if rows and not ended:
        if len(rows[-1]) < width:
            raise InputError(f"{path}: truncated: its last row has {len(rows[-1])} of {width} fields and no line end")
        warnings.warn(
            f"{path}: no line end after the last row: if the file was cut short, its last value is cut too",
            TruncatedInputWarning,
            stacklevel=CALLER_STACKLEVEL,
        )
    padded = [row + [""] * (width - len(row)) for row in rows]
    return np.char.strip(np.array(padded, dtype=str).reshape(len(rows), width))


def ends_with_line_break(text: str) -> bool:
    """True when ``text`` ends with a line break (after any trailing spaces or tabs)."""
    return text.rstrip(" \t").endswith(("\n", "\r"))


def parse_numbers(cells: np.ndarray, path: Path) -> np.ndarray:
    """float64 array of text ``cells``; empty cells are NaN.

    Raises
    ------
    InputError
        When a cell is not a number.
    """
    filled = np.where(cells == "", NAN_TEXT, cells)
    try:
        return filled.astype(np.float64)
    except ValueError as exc:
        bad = next((cell for cell in filled.ravel() if not _is_number(cell)), None)
        raise InputError(f"{path}: non-numeric value {bad!r} in the data") from exc


def _is_number(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def first_frame_of(frame_numbers: np.ndarray, path: Path) -> int:
    """0-based ``first_frame`` from the 1-based frame-number column of a text format."""
    if not np.isfinite(frame_numbers).all():
        raise InputError(f"{path}: the frame-number column has missing or non-finite values")
    return int(frame_numbers[0]) - FRAME_NUMBER_BASE


def frame_columns(motion: Motion) -> tuple[np.ndarray, np.ndarray]:
    """The (F,) 1-based frame numbers and times in seconds written by the text formats."""
    index = motion.first_frame + np.arange(motion.n_frames)
    return index + FRAME_NUMBER_BASE, index / motion.rate


def read_text(path: Path) -> str:
    """Text of ``path`` (UTF-8, optional BOM), line endings untouched; :class:`InputError` when unreadable."""
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        with open(path, encoding="utf-8-sig", newline="") as fh:
            return fh.read()
    except UnicodeDecodeError as exc:
        raise InputError(f"{path}: not a UTF-8 text file") from exc
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from exc


def write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` as UTF-8 with ``\\n`` line endings."""
    with open(path, "w", encoding="utf-8", newline="") as fh:
        fh.write(text)


# --------------------------------------------------------------------------- validation


def unit_factor(units: str, path: Path) -> float:
    """Millimetres per ``units``; :class:`InputError` naming ``path`` when unknown."""
    try:
        return mm_per_unit(units)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from exc


def check_claimed_size(nbytes: int, path: Path) -> None:
    """:class:`InputError` when an array of ``nbytes`` is implausible for the file ``path`` (see MAX_EXPANSION).

    Called before the array is read: readers allocate what a header claims.
    """
    size = path.stat().st_size
    if nbytes > MAX_EXPANSION * size:
        raise InputError(f"{path}: its points array claims {nbytes} bytes, implausible for a {size}-byte file")


def check_points(points: np.ndarray, path: Path) -> np.ndarray:
    """Validate a stored points array: numeric, (F, P, 3), at least one frame and marker.

    Returns
    -------
    The array as float64.
    """
    if points.dtype.kind not in "fiu":
        raise InputError(f"{path}: points must be numbers, got dtype {points.dtype}")
    if points.ndim != XYZ or points.shape[2] != XYZ:
        raise InputError(f"{path}: points must be an (F, P, 3) array, got shape {points.shape}")
    if points.shape[0] == 0 or points.shape[1] == 0:
        raise InputError(f"{path}: the file has no {'frames' if points.shape[0] == 0 else 'markers'}")
    return points.astype(np.float64)


def choose_rate(stored: float | None, given: float | None, path: Path, target: str) -> float:
    """The frame rate: the one the file stores, else the one given to ``read``.

    Raises
    ------
    UsageError
        When neither is known.
    """
    if stored is not None:
        return stored
    if given is not None:
        return float(given)
    raise UsageError(f"{path}: {target} holds no frame rate; give it with read(..., rate=HZ)")


def check_labels(labels: list[str], n_markers: int, path: Path) -> list[str]:
    """``labels`` if there is one per marker, else :class:`InputError`."""
    if len(labels) != n_markers:
        raise InputError(f"{path}: {len(labels)} labels for {n_markers} markers")
    return labels


def make_motion(path: Path, **fields) -> Motion:
    """:class:`Motion` built from ``fields``; its validation errors name ``path``."""
    try:
        return Motion(**fields)
    except InputError as exc:
        raise InputError(f"{path}: {exc}") from exc
