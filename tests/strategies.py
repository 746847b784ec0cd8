"""Hypothesis strategies for motions."""

from __future__ import annotations

import numpy as np
from hypothesis import strategies as st

import bstcodec

MAX_FRAMES = 3000
MAX_MARKERS = 100
#: Stretches repeated by the strategy are longer than the shortest copy the encoder looks for.
COPY_MIN_FRAMES = 50


@st.composite
def motions(draw, max_frames: int = MAX_FRAMES, max_markers: int = MAX_MARKERS) -> bstcodec.Motion:
    """Smooth random trajectories with gaps, constant and never-valid markers."""
    frames = draw(st.one_of(st.integers(1, 8), st.integers(1, max_frames)))
    markers = draw(st.integers(1, max_markers))
    seed = draw(st.integers(0, 2**31 - 1))
    rng = np.random.default_rng(seed)
    t = np.linspace(0, frames / 100.0, frames)[:, None, None]
    base = rng.normal(0, 500, size=(1, markers, 3))
    amp = rng.exponential(50, size=(1, markers, 3))
    freq = rng.uniform(0.1, 5, size=(1, markers, 3))
    pts = base + amp * np.sin(2 * np.pi * freq * t + rng.uniform(0, 6, size=(1, markers, 3)))
    pts += rng.normal(0, draw(st.sampled_from([0.0, 0.1, 2.0])), size=pts.shape)
    if draw(st.booleans()):
        pts[:, rng.integers(markers)] = base[0, 0]  # a constant marker
    gap_share = draw(st.sampled_from([0.0, 0.05, 0.4]))
    if gap_share:
        gaps = rng.random((frames, markers)) < gap_share
        pts[gaps] = np.nan
    if markers > 1 and draw(st.booleans()):
        pts[:, rng.integers(markers)] = np.nan  # never valid
    if draw(st.booleans()) and frames > 2:
        pts[frames // 2, 0] = 0.0  # an exact (0, 0, 0) sample is missing
    if markers > 1 and frames > 2 * COPY_MIN_FRAMES and draw(st.booleans()):  # a repeated stretch (COPY)
        lag = draw(st.integers(-frames // 2, frames // 2))
        src, dst = rng.choice(markers, 2, replace=False)
        a, b = max(0, -lag), min(frames, frames - lag)
        pts[a:b, dst] = pts[a + lag : b + lag, src] + rng.normal(0, 100, 3)
    labels = draw(st.lists(st.sampled_from(["", "A", "B", "LASI", "é"]), min_size=markers, max_size=markers))
    return bstcodec.Motion(
        pts,
        labels,
        draw(st.sampled_from([30.0, 100.0, 119.88])),
        first_frame=draw(st.integers(0, 10**6)),
        units=draw(st.sampled_from(["mm", "m"])),
    )
