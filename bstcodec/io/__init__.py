"""Reading and writing recordings by file extension.

========================  ======  ======  =====================================
extension                 read    write   layout
========================  ======  ======  =====================================
``.c3d``                  yes     yes     :mod:`bstcodec.io.c3d`
``.bst``                  yes     --      :mod:`bstcodec.codec` (decoded)
``.trc``                  yes     yes     :mod:`bstcodec.io.trc`
``.csv``                  yes     yes     :mod:`bstcodec.io.csvfile`
``.npy``, ``.npz``        yes     yes     :mod:`bstcodec.io.numpy_files`
``.h5``, ``.hdf5``        yes     yes     :mod:`bstcodec.io.hdf5`
========================  ======  ======  =====================================

An HDF5 path may name a dataset inside the file: ``trial.h5:/subject1/walk``
(see :func:`split_dataset_path`).

C3D in four modules: :mod:`.c3d` reads (with ezc3d) and :mod:`.c3dcheck` checks the
file's structure first; :mod:`.c3dwriter` writes natively, with :mod:`.c3dheader` (the header
and parameter section bytes) and :mod:`.c3ddata` (the data section, bit for bit).
"""

from __future__ import annotations

import math
import os
import re
from collections.abc import Callable
from pathlib import Path

from ..errors import InputError, OutputError, UsageError
from ..motion import Motion
from . import csvfile, hdf5, numpy_files, trc

#: Extensions the readers and writers know.
C3D_EXTENSIONS = (".c3d",)
BST_EXTENSIONS = (".bst",)
TRC_EXTENSIONS = (".trc",)
CSV_EXTENSIONS = (".csv",)
NPY_EXTENSIONS = (".npy",)
NPZ_EXTENSIONS = (".npz",)
HDF5_EXTENSIONS = (".h5", ".hdf5")
#: Every recording format's extensions (what an encoder reads; a ``.bst`` is never named so).
RECORDING_EXTENSIONS = frozenset(
    C3D_EXTENSIONS + TRC_EXTENSIONS + CSV_EXTENSIONS + NPY_EXTENSIONS + NPZ_EXTENSIONS + HDF5_EXTENSIONS
)

#: ``file.h5`` or ``file.h5:/group/dataset``: the shortest prefix ending in an
#: HDF5 extension that is followed by ``:`` or the end.
_HDF5_PATH = re.compile(
    r"^(?P<file>.+?(?:" + "|".join(re.escape(ext) for ext in HDF5_EXTENSIONS) + r"))(?::(?P<dataset>.*))?$",
    re.IGNORECASE | re.DOTALL,
)

Reader = Callable[[Path, float | None], Motion]
Writer = Callable[[Motion, Path], None]


def split_dataset_path(path: str | os.PathLike) -> tuple[Path, str | None]:
    """Split an HDF5 ``file.h5:/group/dataset`` path into the file and the dataset.

    Returns ``(Path("file.h5"), "/group/dataset")``; ``(Path(path), None)`` for
    ``file.h5`` alone and for any other path.

    Raises
    ------
    UsageError
        For an empty dataset name (``file.h5:``).
    """
    match = _HDF5_PATH.match(os.fspath(path))
    if match is None or match.group("dataset") is None:
        return Path(path), None
    if not match.group("dataset").strip("/"):
        raise UsageError(f"{path}: empty dataset name after ':' (use file.h5:/group/dataset)")
    return Path(match.group("file")), match.group("dataset")


def _read_bst(path: Path, rate: float | None) -> Motion:
    from ..codec import decode

    if not path.is_file():
        raise InputError(f"{path}: no such file")
    return decode(path.read_bytes())


def _read_c3d(path: Path, rate: float | None) -> Motion:
    from .c3d import read_c3d

    return read_c3d(path)


def _read_trc(path: Path, rate: float | None) -> Motion:
    return trc.read_trc(path)


def _write_c3d(motion: Motion, path: Path) -> None:
    from .c3d import write_c3d

    write_c3d(motion, path)


def _table(entries: list[tuple[tuple[str, ...], object]]) -> dict:
    return {ext: handler for extensions, handler in entries for ext in extensions}


#: Reader of each extension: ``reader(path, rate) -> Motion`` (HDF5 is handled apart).
READERS: dict[str, Reader] = _table(
    [
        (BST_EXTENSIONS, _read_bst),
        (C3D_EXTENSIONS, _read_c3d),
        (TRC_EXTENSIONS, _read_trc),
        (CSV_EXTENSIONS, lambda path, rate: csvfile.read_csv(path, rate=rate)),
        (NPY_EXTENSIONS, lambda path, rate: numpy_files.read_npy(path, rate=rate)),
        (NPZ_EXTENSIONS, lambda path, rate: numpy_files.read_npz(path, rate=rate)),
    ]
)
#: Writer of each extension: ``writer(motion, path)`` (HDF5 is handled apart).
WRITERS: dict[str, Writer] = _table(
    [
        (C3D_EXTENSIONS, _write_c3d),
        (TRC_EXTENSIONS, trc.write_trc),
        (CSV_EXTENSIONS, csvfile.write_csv),
        (NPY_EXTENSIONS, numpy_files.write_npy),
        (NPZ_EXTENSIONS, numpy_files.write_npz),
    ]
)


def _known(extensions) -> str:
    return ", ".join(sorted(extensions))


def check_rate(rate: float | None) -> None:
    """Raise :class:`~bstcodec.errors.UsageError` unless ``rate`` is None or a positive, finite number of Hz."""
    if rate is not None and (isinstance(rate, bool) or not (math.isfinite(rate) and rate > 0)):
        raise UsageError(f"the frame rate must be a positive, finite number of Hz, got {rate!r}")


def read(path: str | os.PathLike, *, rate: float | None = None) -> Motion:
    """Read a recording; the extension chooses the format (``.bst`` is decoded).

    Parameters
    ----------
    path
        The file; for HDF5 optionally ``file.h5:/group/dataset``.
    rate
        Frame rate in Hz for files that record none (``.npy``, and ``.npz``,
        ``.h5`` or ``.csv`` files from other tools); ignored otherwise.

    Raises
    ------
    UsageError
        For an unknown extension, or a file without a rate and no ``rate``.
    InputError
        For a malformed file.
    """
    check_rate(rate)
    file, dataset = split_dataset_path(path)
    suffix = file.suffix.lower()
    if suffix in HDF5_EXTENSIONS:
        return hdf5.read_hdf5(file, dataset, rate=rate)
    if suffix not in READERS:
        raise UsageError(f"{path}: unknown input format {suffix!r} (expected {_known([*READERS, *HDF5_EXTENSIONS])})")
    return READERS[suffix](file, rate)


def check_output_format(path: str | os.PathLike) -> None:
    """Raise :class:`~bstcodec.errors.UsageError` unless the extension of ``path`` names a format
    :func:`write` writes (checked before the work whose result it would write)."""
    suffix = split_dataset_path(path)[0].suffix.lower()
    if suffix not in WRITERS and suffix not in HDF5_EXTENSIONS:
        raise UsageError(f"{path}: unknown output format {suffix!r} (expected {_known([*WRITERS, *HDF5_EXTENSIONS])})")


def write(motion: Motion, path: str | os.PathLike, *, overwrite: bool = False) -> None:
    """Write a recording; the extension chooses the format.

    A format that cannot hold part of ``motion`` says so with one
    :class:`~bstcodec.errors.DataLossWarning`.

    Parameters
    ----------
    motion
        The recording.
    path
        The output file (replaced if it exists); for HDF5 ``file.h5`` or
        ``file.h5:/group/dataset``, added to the file if it exists.
    overwrite
        HDF5 only: replace an existing dataset instead of raising
        :class:`~bstcodec.errors.OutputError`.

    Raises
    ------
    UsageError
        For an unknown extension.
    OutputError
        When the file cannot be written.
    """
    file, dataset = split_dataset_path(path)
    suffix = file.suffix.lower()
    if suffix in HDF5_EXTENSIONS:
        hdf5.write_hdf5(motion, file, dataset, overwrite=overwrite)
        return
    check_output_format(path)
    try:
        WRITERS[suffix](motion, file)
    except OSError as exc:
        raise OutputError(f"{path}: cannot write ({exc.strerror or exc})") from exc
