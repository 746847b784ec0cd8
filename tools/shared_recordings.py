"""The shared recordings the estimate and sweep tools read: ``--recordings`` and the points of each.

Not run on its own: ``tools/adaptive_estimate.py``, ``tools/chunk_bytes.py``, ``tools/labels_estimate.py``
and ``tools/rule_sweep.py`` import it.
"""

from __future__ import annotations

import argparse
import warnings
from pathlib import Path

import bstcodec

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data" / "mocap"


def add_option(parser: argparse.ArgumentParser) -> None:
    """The ``--recordings`` option."""
    parser.add_argument("--recordings", help="comma-separated names in ../shared/data/mocap (default: all)")


def names(recordings: str | None) -> list[str]:
    """The names ``--recordings`` gives, else every recording in SHARED."""
    return recordings.split(",") if recordings else [p.stem for p in sorted(SHARED.glob("*.c3d"))]


def read(name: str) -> bstcodec.Motion:
    """A shared recording's points and labels (its readers' warnings silenced, its extras dropped)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = bstcodec.read(SHARED / f"{name}.c3d")
    motion.extras = None
    return motion
