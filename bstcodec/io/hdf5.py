"""HDF5 (through h5py): one dataset of points with its description as attributes.

Addressed as ``file.h5`` (dataset ``/points``) or ``file.h5:/group/dataset``
(see :func:`bstcodec.io.split_dataset_path`). Layout written:

dataset           (F, P, 3) float64, in ``units``, NaN where a sample is missing
``labels``        attribute, (P,) fixed-length UTF-8 strings
``rate``          attribute, float64, Hz
``first_frame``   attribute, int64, 0-based (C3D header first frame - 1)
``units``         attribute, unit of the dataset: always ``"mm"`` when written here
``source_units``  attribute, ``Motion.units`` (the unit of the recording's source file)

The text attributes are fixed-length UTF-8 strings, stored inside the
attribute: variable-length ones live in the file's global heap, on which the
HDF5 library loops forever when that heap is damaged.

Keeping the numbers in mm makes the round trip exact while ``units`` stays true
for other readers (as in ``.npz``). Writing adds the dataset to the file (which
is created if absent or empty), creating the groups on its path; it refuses to
replace an existing dataset unless ``overwrite=True``, and then swaps the new
one in only once it is complete. HDF5 does not reclaim the space of a replaced
dataset (``h5repack`` does).

On reading, only the dataset is required: labels default to ``""``, first
frame to 0, units to mm, ``source_units`` to ``units`` and the rate to
``read(..., rate=)``. Without a dataset name, ``/points`` is read, or the
file's only dataset.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..errors import InputError, OutputError
from ..motion import Motion
from . import tables

#: Dataset written and read when the path names none.
DEFAULT_DATASET = "/points"
#: Attribute names.
LABELS, RATE, FIRST_FRAME, UNITS, SOURCE_UNITS = "labels", "rate", "first_frame", "units", "source_units"
#: The byte fixed-length strings are padded with, which no stored string may hold.
NUL = b"\x00"
#: Suffix of the name a new dataset is written under before it replaces the old one.
STAGING_SUFFIX = ".bstc-partial"
#: Errors h5py raises for objects it cannot create, open or decode (RuntimeError: a damaged file's
#: heaps and object headers).
_H5_ERRORS = (OSError, TypeError, ValueError, KeyError, RuntimeError)


def _absolute(dataset: str | None) -> str:
    return DEFAULT_DATASET if dataset is None else "/" + dataset.lstrip("/")


# --------------------------------------------------------------------------- writing


def _open_for_writing(path: Path):
    import h5py

    if not path.parent.is_dir():
        raise OutputError(f"{path.parent}: no such directory")
    fresh = not path.exists() or path.stat().st_size == 0
    try:
        return h5py.File(path, "w" if fresh else "a")
    except OSError as exc:
        raise OutputError(f"{path}: cannot add a dataset: not a writable HDF5 file ({exc})") from exc


def _check_replace(h5, name: str, overwrite: bool, path: Path) -> None:
    import h5py

    if name not in h5:
        return
    if not isinstance(h5[name], h5py.Dataset):
        raise OutputError(f"{path}:{name} is a group, not a dataset")
    if not overwrite:
        raise OutputError(f"{path}:{name} already exists (overwrite=True, or -f/--force, replaces it)")


def _strings(values: list[str], path: Path) -> np.ndarray:
    """``values`` as fixed-length UTF-8 strings, stored inside the attribute.

    Variable-length strings would live in the file's global heap, on which
    the HDF5 library loops forever when that heap is damaged
    (``tools/fuzz/input_mutations.py``). Neither kind holds a NUL (the fixed
    length is NUL-padded): one is an :class:`OutputError`.
    """
    import h5py

    encoded = [value.encode("utf-8") for value in values]
    if any(NUL in value for value in encoded):
        raise OutputError(f"{path}: HDF5 strings cannot hold a NUL character: {values!r}")
    length = max([len(value) for value in encoded] + [1])
    return np.array(encoded, dtype=h5py.string_dtype("utf-8", length=length))


def _store(h5, name: str, motion: Motion, path: Path) -> None:
    labels, units = _strings(motion.labels, path), _strings([tables.BINARY_UNITS, motion.units], path)
    dataset = h5.create_dataset(name, data=np.ascontiguousarray(motion.points, dtype=np.float64))
    dataset.attrs[LABELS] = labels
    dataset.attrs[RATE] = np.float64(motion.rate)
    dataset.attrs[FIRST_FRAME] = np.int64(motion.first_frame)
    dataset.attrs[UNITS], dataset.attrs[SOURCE_UNITS] = units


def _swap_in(h5, name: str, motion: Motion, path: Path) -> None:
    """Write under a staging name, then move it to ``name`` (replacing what is there)."""
    staging = name + STAGING_SUFFIX
    if staging in h5:
        del h5[staging]
    try:
        _store(h5, staging, motion, path)
        if name in h5:
            del h5[name]
        h5.move(staging, name)
    except _H5_ERRORS as exc:
        if staging in h5:
            del h5[staging]
        raise OutputError(f"{path}:{name}: cannot write the dataset ({exc})") from exc


def write_hdf5(motion: Motion, path: str | os.PathLike, dataset: str | None = None, *, overwrite: bool = False) -> None:
    """Add ``motion`` to an HDF5 file as a dataset (layout in the module docstring).

    Parameters
    ----------
    motion
        The recording.
    path
        The HDF5 file; created when absent or empty, otherwise added to.
    dataset
        Path of the dataset inside the file (default ``/points``).
    overwrite
        Replace an existing dataset of that name instead of refusing.

    Raises
    ------
    OutputError
        When the dataset exists (and not ``overwrite``), or the file is not HDF5.
    """
    path, name = Path(path), _absolute(dataset)
    tables.report_lost("HDF5", tables.extras_lost(motion))
    created = not path.exists()
    try:
        with _open_for_writing(path) as h5:
            _check_replace(h5, name, overwrite, path)
            _swap_in(h5, name, motion, path)
    except OutputError:
        if created:
            path.unlink(missing_ok=True)
        raise


# --------------------------------------------------------------------------- reading


def _open_for_reading(path: Path):
    import h5py

    if not path.is_file():
        raise InputError(f"{path}: no such file")
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        raise InputError(f"{path}: not a readable HDF5 file") from exc


def _datasets(h5) -> list[str]:
    import h5py

    found: list[str] = []
    h5.visititems(lambda name, obj: found.append("/" + name) if isinstance(obj, h5py.Dataset) else None)
    return found


def _find(h5, dataset: str | None, path: Path):
    import h5py

    if dataset is None and DEFAULT_DATASET not in h5:
        found = _datasets(h5)
        if len(found) != 1:
            where = f"{path}:/group/dataset"
            raise InputError(f"{path}: {len(found)} datasets and no {DEFAULT_DATASET}; name one as {where}")
        dataset = found[0]
    name = _absolute(dataset)
    if name not in h5:
        raise InputError(f"{path}: no dataset {name}")
    if not isinstance(h5[name], h5py.Dataset):
        raise InputError(f"{path}:{name} is a group, not a dataset")
    return h5[name]


def _text(value) -> str:
    return value.decode("utf-8") if isinstance(value, bytes) else str(value)


def _attr_scalar(attrs, name: str, kind: type, path: Path):
    """Attribute ``name`` as a ``kind`` scalar, or None when absent."""
    if name not in attrs:
        return None
    value = np.asarray(attrs[name])
    if value.size != 1:
        raise InputError(f"{path}: attribute {name} must be a single value, got shape {value.shape}")
    item = value.reshape(()).item()
    try:
        return _text(item) if kind is str else kind(item)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{path}: attribute {name} is not a {kind.__name__} ({item!r})") from exc


def _attr_labels(attrs, n_markers: int, path: Path) -> list[str]:
    if LABELS not in attrs:
        return [""] * n_markers
    labels = np.asarray(attrs[LABELS])
    if labels.ndim != 1 or labels.dtype.kind not in "OUS":
        raise InputError(f"{path}: attribute labels must be a 1-D array of strings")
    return tables.check_labels([_text(label) for label in labels.tolist()], n_markers, path)


def _motion(dataset, path: Path, rate: float | None) -> Motion:
    attrs = dataset.attrs
    units = _attr_scalar(attrs, UNITS, str, path) or tables.BINARY_UNITS
    tables.check_claimed_size(dataset.size * dataset.dtype.itemsize, path)
    points = tables.check_points(np.asarray(dataset[()]), path) * tables.unit_factor(units, path)
    first_frame = _attr_scalar(attrs, FIRST_FRAME, int, path)
    return tables.make_motion(
        path,
        points=points,
        labels=_attr_labels(attrs, points.shape[1], path),
        rate=tables.choose_rate(_attr_scalar(attrs, RATE, float, path), rate, path, "the dataset"),
        first_frame=first_frame or 0,
        units=_attr_scalar(attrs, SOURCE_UNITS, str, path) or units,
    )


def read_hdf5(path: str | os.PathLike, dataset: str | None = None, *, rate: float | None = None) -> Motion:
    """Read a dataset of an HDF5 file (layout in the module docstring); points are converted to mm.

    Parameters
    ----------
    path
        The HDF5 file.
    dataset
        Path of the dataset inside the file (default: ``/points``, or the only dataset).
    rate
        Frame rate in Hz, used only when the dataset has no ``rate`` attribute.
    """
    path = Path(path)
    with _open_for_reading(path) as h5:
        try:
            return _motion(_find(h5, dataset, path), path, rate)
        except _H5_ERRORS as exc:
            raise InputError(f"{path}: unreadable HDF5 object or attribute ({exc})") from exc
