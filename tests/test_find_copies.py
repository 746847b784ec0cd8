"""tools/find_copies.py reports a marker that repeats another's motion at a lag, and nothing else."""

from __future__ import annotations

import numpy as np

import bstcodec
from tools.find_copies import describe


def _walks(frames: int, markers: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0, 2, size=(frames, markers, 3)), axis=0) + rng.normal(0, 500, size=(1, markers, 3))


def test_the_report_names_the_copy_and_counts_its_samples():
    pts = _walks(400, 4, 0)
    lag = 37
    span = len(pts) - lag
    pts[:span, 3] = pts[lag:, 1] + (100.0, -40.0, 7.0)  # marker 3 repeats marker 1, 37 frames later
    lines = describe(bstcodec.Motion(pts, ["a", "b", "c", "d"], 100.0))
    assert lines[0].startswith(f"'d' frames 0..{span - 1} = 'b' +{lag} frames + (100, -40, 7) mm")
    assert lines[-1].startswith(f"1 copies: {span} of 1600 valid samples")


def test_independent_markers_are_not_copies():
    lines = describe(bstcodec.Motion(_walks(300, 6, 1), list("abcdef"), 100.0))
    assert lines == ["0 copies: 0 of 1800 valid samples (0 %) repeat other samples"]
