"""Parsing of user quantities (lengths, byte sizes) and length units."""

from __future__ import annotations

import math
import re

from .errors import InputError, UsageError

#: Millimetres per unit for the length units found in C3D ``POINT:UNITS`` and on
#: the command line.
MM_PER_UNIT: dict[str, float] = {
    "mm": 1.0,
    "cm": 10.0,
    "dm": 100.0,
    "m": 1000.0,
    "um": 1e-3,
    "in": 25.4,
    "ft": 304.8,
}

#: Multipliers accepted after a byte count: SI (k = 1000) and binary (KiB = 1024).
BYTE_SUFFIXES: dict[str, int] = {
    "": 1,
    "b": 1,
    "k": 10**3,
    "kb": 10**3,
    "m": 10**6,
    "mb": 10**6,
    "g": 10**9,
    "gb": 10**9,
    "kib": 2**10,
    "mib": 2**20,
    "gib": 2**30,
}

_QUANTITY = re.compile(r"^\s*([0-9]*\.?[0-9]+(?:[eE][-+]?[0-9]+)?)\s*([a-zA-Z]*)\s*$")


def _split(text: str, what: str) -> tuple[float, str]:
    match = _QUANTITY.match(str(text))
    if not match:
        raise UsageError(f"cannot read {what} {text!r}: expected a number with an optional unit")
    return float(match.group(1)), match.group(2).lower()


def parse_length(text: str | float) -> float:
    """Return a length in millimetres from ``"2mm"``, ``"0.2cm"``, ``"0.002m"`` or ``2``.

    A bare number is in millimetres.
    """
    if isinstance(text, bool):
        raise UsageError(f"a length is a number or a text such as '2mm', not {text!r}")
    if isinstance(text, (int, float)):
        value, unit = float(text), "mm"
    else:
        value, unit = _split(text, "length")
        unit = unit or "mm"
    if unit not in MM_PER_UNIT:
        raise UsageError(f"unknown length unit {unit!r} in {text!r} (use one of {', '.join(MM_PER_UNIT)})")
    mm = value * MM_PER_UNIT[unit]
    if not math.isfinite(mm) or mm <= 0:
        raise UsageError(f"length {text!r} must be positive and finite")
    return mm


def parse_size(text: str | int) -> int:
    """Return a byte count from ``"20000"``, ``"20k"``, ``"1.5M"`` or ``"64KiB"``."""
    if isinstance(text, bool) or (isinstance(text, float) and not text.is_integer()):
        raise UsageError(f"a size is a whole number of bytes or a text such as '20k', not {text!r}")
    if isinstance(text, (int, float)):
        value, suffix = float(text), ""
    else:
        value, suffix = _split(text, "size")
    if suffix not in BYTE_SUFFIXES:
        raise UsageError(f"unknown size suffix {suffix!r} in {text!r} (use k, M, G, KiB, MiB or GiB)")
    size = value * BYTE_SUFFIXES[suffix]
    if not math.isfinite(size) or size < 1:
        raise UsageError(f"size {text!r} must be at least one byte")
    return int(size)  # ("1.5k": 1500; a fraction of a byte is dropped)


def mm_per_unit(unit: str) -> float:
    """Return millimetres per ``unit`` (a C3D ``POINT:UNITS`` value)."""
    key = unit.strip().lower()
    if key not in MM_PER_UNIT:
        raise InputError(f"unknown point unit {unit!r} (expected one of {', '.join(MM_PER_UNIT)})")
    return MM_PER_UNIT[key]
