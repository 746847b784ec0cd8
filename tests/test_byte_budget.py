"""Byte budgets (``bytes=``): every size an RMSE budget produced for a recording is reachable again.

``tools/bytes_reach.py`` runs the same check on every shared recording, with the achieved errors
and times beside another revision's.
"""

from __future__ import annotations

import numpy as np
import pytest

import bstcodec
from bstcodec.io.samples import SMALL_SAMPLE

#: RMSE budgets (mm) whose file sizes are then given as byte budgets.
TARGETS_MM = (0.5, 1.0, 2.0, 5.0)
#: The recording of issue 25: --rmse 1mm gave 610 bytes and --bytes 610 was refused (614 reachable).
STILL_RECORDING = "kinematics_racing_probing_olecrane_R.c3d"


def _still(frames: int = 140, markers: int = 41, noise_mm: float = 0.3, seed: int = 0) -> bstcodec.Motion:
    """Markers that do not move, 1-2 m from the origin with sub-mm noise: the centred data spread
    less than a millimetre, and files keep shrinking well above it (the mean coarsens)."""
    rng = np.random.default_rng(seed)
    centre = rng.uniform(-1500, 1500, size=(1, markers, 3))
    points = centre + rng.normal(0, noise_mm, size=(frames, markers, 3))
    return bstcodec.Motion(points, [f"M{i}" for i in range(markers)], 100.0)


def _check_reaches(motion: bstcodec.Motion, rmse: float) -> None:
    size = len(bstcodec.encode(motion, rmse=rmse))
    data = bstcodec.encode(motion, bytes=size)
    assert len(data) <= size
    decoded = bstcodec.decode(data)
    assert np.array_equal(bstcodec.valid_mask(decoded.points), bstcodec.valid_mask(motion.points))


@pytest.mark.parametrize("rmse", TARGETS_MM)
def test_bytes_reach_the_sizes_of_rmse_budgets_on_the_small_sample(rmse):
    _check_reaches(bstcodec.read(SMALL_SAMPLE), rmse)


@pytest.mark.parametrize("rmse", TARGETS_MM)
def test_bytes_reach_the_sizes_of_rmse_budgets_on_a_still_recording(rmse):
    """The loosest RMSE the byte search tries lets the mean go too; at 5 mm only a file without the
    (ancillary) stat chunk fits, whose worst-sample fields the byte budget must reserve for."""
    _check_reaches(_still(), rmse)


@pytest.mark.parametrize("rmse", (1.0, 2.0, 5.0))
def test_bytes_reach_the_sizes_of_rmse_budgets_on_the_still_shared_recording(shared_mocap, rmse):
    """Issue 25's case: the recording's points alone (as the issue's .npz held them)."""
    source = bstcodec.read(shared_mocap / STILL_RECORDING)
    _check_reaches(bstcodec.Motion(source.points, source.labels, source.rate), rmse)


def test_a_byte_budget_below_the_smallest_file_is_refused():
    motion = _still()
    smallest = len(bstcodec.encode(motion, rmse=5.0)) // 4
    with pytest.raises(bstcodec.BudgetError, match="smallest file reachable is"):
        bstcodec.encode(motion, bytes=smallest)
