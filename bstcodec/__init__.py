"""bstcodec: bilinear spatiotemporal basis compression of motion-capture data.

>>> import bstcodec
>>> motion = bstcodec.read("walk.c3d")                # doctest: +SKIP
>>> data = bstcodec.encode(motion, rmse="2mm")        # doctest: +SKIP
>>> bstcodec.decode(data).points.shape                # doctest: +SKIP
"""

from __future__ import annotations

__version__ = "1.0.0.dev0"

from .codec import decode, encode, error_of
from .errors import (
    BstError,
    BudgetError,
    DataLossWarning,
    FormatError,
    InputError,
    IntegrityError,
    OutputError,
    TruncatedInputWarning,
    UnsupportedError,
    UsageError,
)
from .io import read, write
from .motion import Motion, max_error_3d, rmse_3d, valid_mask

__all__ = [
    "BstError",
    "BudgetError",
    "DataLossWarning",
    "FormatError",
    "InputError",
    "IntegrityError",
    "Motion",
    "OutputError",
    "TruncatedInputWarning",
    "UnsupportedError",
    "UsageError",
    "decode",
    "encode",
    "error_of",
    "max_error_3d",
    "read",
    "rmse_3d",
    "valid_mask",
    "write",
    "__version__",
]
