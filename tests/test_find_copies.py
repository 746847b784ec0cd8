"""tools/find_copies.py finds a marker that repeats another's motion at a lag, and nothing else;
tools/delta_coder_estimate.py meets its error target on the valid samples only."""

from __future__ import annotations

import numpy as np

from tools.find_copies import MIN_OVERLAP, find_copies


def _walks(frames: int, markers: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.cumsum(rng.normal(0, 2, size=(frames, markers, 3)), axis=0) + rng.normal(0, 500, size=(1, markers, 3))


def test_a_lagged_translated_copy_is_found():
    pts = _walks(400, 4, 0)
    lag = 37
    span = len(pts) - lag  # the copy spans the whole overlap at that lag
    pts[:span, 3] = pts[lag:, 1] + (100.0, -40.0, 7.0)  # marker 3 repeats marker 1, 37 frames earlier
    pts[120:130, 1] = np.nan  # a gap in the source does not hide the copy
    found = find_copies(pts)
    assert [(j, i, lag_found) for j, i, lag_found, _, _ in found] == [(3, 1, lag)]
    assert MIN_OVERLAP <= found[0][3] <= span - 1


def test_independent_markers_are_not_copies():
    assert find_copies(_walks(300, 6, 1)) == []


def test_delta_coder_estimate_meets_its_target_and_skips_gaps():
    from tools.delta_coder_estimate import DELTA_ORDER, quantiser_step, residuals

    pts = _walks(120, 3, 2)
    pts[10:20, 1] = np.nan
    valid = ~np.isnan(pts).any(axis=2)
    step = quantiser_step(pts, valid, 0.5)
    err = pts[valid] - np.round(pts[valid] / step) * step
    rmse = np.sqrt((err**2).sum(axis=1).mean())
    assert 0.45 <= rmse <= 0.5  # the largest step that meets the target, not a much smaller one
    r, ctx = residuals(pts, valid, step)
    assert len(r) == len(ctx) == 3 * (valid.sum() - DELTA_ORDER * valid.shape[1])
