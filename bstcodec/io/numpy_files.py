"""NumPy files: ``.npy`` (the points array alone) and ``.npz`` (points and their description).

``.npy``
    One (F, P, 3) float64 array in millimetres, NaN where a sample is missing.
    It holds nothing else, so writing one reports the labels, frame rate,
    first frame and source unit as lost. Reading one gives empty labels
    (``""``, as for a C3D without labels), first frame 0, units ``"mm"``, and
    needs the frame rate: ``read("x.npy", rate=100)``.

``.npz`` (written compressed, read with ``allow_pickle=False``)
    ``points``        (F, P, 3) float64, in ``units``, NaN where missing
    ``labels``        (P,) unicode strings
    ``rate``          float64 scalar, Hz
    ``first_frame``   int64 scalar, 0-based (C3D header first frame - 1)
    ``units``         unit of ``points``: always ``"mm"`` when written here
    ``source_units``  ``Motion.units``, the unit of the recording's source file

    Keeping the numbers in mm makes the round trip exact; ``units`` then tells
    other readers the truth about them, and ``source_units`` carries the
    source's unit back into :class:`~bstcodec.motion.Motion`. On reading, only
    ``points`` is required: labels default to ``""``, first frame to 0, units
    to mm, ``source_units`` to ``units``, and the rate to ``read(..., rate=)``.
"""

from __future__ import annotations

import contextlib
import math
import os
import tokenize
import zipfile
import zlib
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..motion import Motion
from . import tables

#: Exceptions :func:`numpy.load` raises for a file that is not what it claims (a damaged header's
#: text fails in Python's tokenizer or parser, a damaged archive member in zlib, a damaged zip
#: directory's version or method fields in zipfile as NotImplementedError).
_LOAD_ERRORS = (
    ValueError,
    OSError,
    EOFError,
    zipfile.BadZipFile,
    KeyError,
    NotImplementedError,
    zlib.error,
    tokenize.TokenError,
    SyntaxError,
)
#: Names of the ``.npz`` members.
POINTS, LABELS, RATE, FIRST_FRAME, UNITS, SOURCE_UNITS = (
    "points",
    "labels",
    "rate",
    "first_frame",
    "units",
    "source_units",
)


def _lost_in_npy(motion: Motion) -> list[str]:
    lost = []
    if any(motion.labels):
        lost.append("the marker labels")
    lost.append(f"the frame rate ({motion.rate:g} Hz)")
    if motion.first_frame:
        lost.append(f"the first frame ({motion.first_frame})")
    if motion.units.strip() != tables.BINARY_UNITS:
        lost.append(f"the source unit ({motion.units}; points are written in mm)")
    return tables.extras_lost(motion) + lost


def write_npy(motion: Motion, path: str | os.PathLike) -> None:
    """Write the (F, P, 3) points in mm; everything else is reported lost."""
    tables.report_lost(".npy", _lost_in_npy(motion))
    with open(path, "wb") as fh:
        np.save(fh, np.ascontiguousarray(motion.points, dtype=np.float64), allow_pickle=False)


def write_npz(motion: Motion, path: str | os.PathLike) -> None:
    """Write points (mm), labels, rate, first frame and units (layout in the module docstring)."""
    tables.report_lost(".npz", tables.extras_lost(motion))
    arrays = {
        POINTS: np.ascontiguousarray(motion.points, dtype=np.float64),
        LABELS: np.array(motion.labels, dtype=np.str_),
        RATE: np.float64(motion.rate),
        FIRST_FRAME: np.int64(motion.first_frame),
        UNITS: np.str_(tables.BINARY_UNITS),
        SOURCE_UNITS: np.str_(motion.units),
    }
    with open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def _claimed_bytes(fh) -> int | None:
    """Bytes of the array whose ``.npy`` header starts at ``fh``'s position (restored after); None if unreadable.

    An unreadable header is left to :func:`numpy.load`, which says what is wrong with it.
    """
    start = fh.tell()
    try:
        version = np.lib.format.read_magic(fh)
        read = np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0
        shape, _, dtype = read(fh)
        return math.prod(shape) * dtype.itemsize
    except _LOAD_ERRORS:
        return None
    finally:
        fh.seek(start)


def _check_claim(fh, path: Path) -> None:
    """Refuse an array header that claims more than the file can hold (before numpy allocates it)."""
    claimed = _claimed_bytes(fh)
    if claimed is not None:
        tables.check_claimed_size(claimed, path)


@contextlib.contextmanager
def _loaded(path: Path) -> Iterator[np.ndarray | np.lib.npyio.NpzFile]:
    """What :func:`numpy.load` returns, with the file kept open (an archive reads lazily) and closed after."""
    if not path.is_file():
        raise InputError(f"{path}: no such file")
    with open(path, "rb") as fh:
        _check_claim(fh, path)
        try:
            loaded = np.load(fh, allow_pickle=False)
        except _LOAD_ERRORS as exc:
            raise InputError(f"{path}: not a readable NumPy file ({exc})") from exc
        yield loaded


def _member(archive, name: str, path: Path) -> np.ndarray:
    """Member ``name`` of an archive; :class:`InputError` when it is not a NumPy array."""
    stored = f"{name}.npy" if f"{name}.npy" in archive.zip.namelist() else name
    with archive.zip.open(stored) as fh:
        _check_claim(fh, path)
    value = archive[name]
    if not isinstance(value, np.ndarray):
        raise InputError(f"{path}: member {name!r} is not a NumPy array")
    return value


def read_npy(path: str | os.PathLike, *, rate: float | None = None) -> Motion:
    """Read an (F, P, 3) array in mm; ``rate`` (Hz) is required, as ``.npy`` holds none."""
    path = Path(path)
    with _loaded(path) as array:
        if not isinstance(array, np.ndarray):
            array.close()
            raise InputError(f"{path}: holds several arrays (an .npz archive), not one .npy array")
    points = tables.check_points(array, path)
    return tables.make_motion(
        path,
        points=points,
        labels=[""] * points.shape[1],
        rate=tables.choose_rate(None, rate, path, ".npy"),
        units=tables.BINARY_UNITS,
    )


def _scalar(archive, name: str, kind: type, path: Path):
    """Member ``name`` of ``archive`` as a ``kind`` scalar, or None when absent."""
    if name not in archive.files:
        return None
    value = _member(archive, name, path)
    if value.size != 1:
        raise InputError(f"{path}: {name} must be a single value, got shape {value.shape}")
    try:
        return kind(value.reshape(()).item())
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: {name} is not a {kind.__name__} ({value!r})") from exc


def _npz_labels(archive, n_markers: int, path: Path) -> list[str]:
    if LABELS not in archive.files:
        return [""] * n_markers
    labels = _member(archive, LABELS, path)
    if labels.ndim != 1 or labels.dtype.kind not in "US":
        raise InputError(f"{path}: labels must be a 1-D array of strings")
    if labels.dtype.kind == "S":
        labels = np.char.decode(labels, "utf-8")
    return tables.check_labels(labels.tolist(), n_markers, path)


def _read_archive(archive, path: Path, rate: float | None) -> Motion:
    if POINTS not in archive.files:
        raise InputError(f"{path}: no {POINTS!r} array (members: {', '.join(archive.files) or 'none'})")
    units = _scalar(archive, UNITS, str, path) or tables.BINARY_UNITS
    points = tables.check_points(_member(archive, POINTS, path), path) * tables.unit_factor(units, path)
    first_frame = _scalar(archive, FIRST_FRAME, int, path)
    return tables.make_motion(
        path,
        points=points,
        labels=_npz_labels(archive, points.shape[1], path),
        rate=tables.choose_rate(_scalar(archive, RATE, float, path), rate, path, ".npz"),
        first_frame=first_frame or 0,
        units=_scalar(archive, SOURCE_UNITS, str, path) or units,
    )


def read_npz(path: str | os.PathLike, *, rate: float | None = None) -> Motion:
    """Read an ``.npz`` archive (layout in the module docstring); points are converted to mm.

    Parameters
    ----------
    path
        The file.
    rate
        Frame rate in Hz, used only when the archive has no ``rate``.
    """
    path = Path(path)
    with _loaded(path) as archive:
        if isinstance(archive, np.ndarray):
            raise InputError(f"{path}: holds a single array (an .npy file), not an .npz archive")
        with archive:
            try:
                return _read_archive(archive, path, rate)
            except _LOAD_ERRORS as exc:
                raise InputError(f"{path}: unreadable .npz member ({exc})") from exc
