"""Readers and writers of the formats other than C3D and ``.bst``.

One module per format; each module docstring documents the layout written:

* :mod:`.trc` -- OpenSim / Motion Analysis TRC text
* :mod:`.csvfile` -- comma-separated values
* :mod:`.numpy_files` -- NumPy ``.npy`` and ``.npz``
* :mod:`.hdf5` -- HDF5 datasets (through h5py)

Use :func:`bstcodec.io.read` and :func:`bstcodec.io.write`, which choose the
format from the extension. Every writer reports what its format cannot hold
with one :class:`~bstcodec.errors.DataLossWarning`; every reader raises
:class:`~bstcodec.errors.InputError` for a malformed file.
"""

from __future__ import annotations

from .csvfile import read_csv, write_csv
from .hdf5 import read_hdf5, write_hdf5
from .numpy_files import read_npy, read_npz, write_npy, write_npz
from .trc import read_trc, write_trc

__all__ = [
    "read_csv",
    "read_hdf5",
    "read_npy",
    "read_npz",
    "read_trc",
    "write_csv",
    "write_hdf5",
    "write_npy",
    "write_npz",
    "write_trc",
]
