"""Reading and writing recordings by file extension."""

from __future__ import annotations

import os
from pathlib import Path

from .errors import UsageError
from .motion import Motion

#: Extensions the readers and writers know.
C3D_EXTENSIONS = (".c3d",)
BST_EXTENSIONS = (".bst",)



def read(path: str | os.PathLike) -> Motion:
    """Read a recording (``.c3d``, or ``.bst`` which is decoded)."""
    suffix = Path(path).suffix.lower()
    if suffix in BST_EXTENSIONS:
        from .codec import decode

        return decode(Path(path).read_bytes())
    if suffix in C3D_EXTENSIONS:
        from .c3d import read_c3d

        return read_c3d(path)
    raise UsageError(f"{path}: unknown input format {suffix!r} (expected .c3d or .bst)")


def write(motion: Motion, path: str | os.PathLike) -> None:
    """Write a recording; the extension chooses the format (``.c3d``)."""
    suffix = Path(path).suffix.lower()
    if suffix in C3D_EXTENSIONS:
        from .c3d import write_c3d

        write_c3d(motion, path)
        return
    raise UsageError(f"{path}: unknown output format {suffix!r} (expected .c3d)")
