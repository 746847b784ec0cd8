"""Round-trip properties: any motion comes back with its shape, labels, mask and an
error within budget (quick profile in CI; HYPOTHESIS_PROFILE=long for fuzzing)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

import bstcodec

from .strategies import motions


def _check_same_layout(original: bstcodec.Motion, decoded: bstcodec.Motion) -> None:
    assert decoded.points.shape == original.points.shape
    assert decoded.labels == original.labels
    assert decoded.rate == original.rate
    assert decoded.first_frame == original.first_frame
    assert decoded.units == original.units
    valid = bstcodec.valid_mask(original.points)
    assert np.array_equal(np.isfinite(decoded.points).all(axis=2), valid)
    assert np.isnan(decoded.points[~valid]).all()


@given(motion=motions(), rmse=st.sampled_from([0.1, 0.5, 2.0, 10.0]))
def test_rmse_budget_round_trip(motion, rmse):
    data = bstcodec.encode(motion, rmse=rmse)
    decoded = bstcodec.decode(data)
    _check_same_layout(motion, decoded)
    achieved, _ = bstcodec.error_of(motion, decoded)
    assert achieved <= rmse


@given(motion=motions(max_frames=400, max_markers=20), rmse=st.sampled_from([0.5, 2.0]))
def test_paper_model_round_trip(motion, rmse):
    decoded = bstcodec.decode(bstcodec.encode(motion, rmse=rmse, model="paper"))
    _check_same_layout(motion, decoded)
    assert bstcodec.error_of(motion, decoded)[0] <= rmse


@given(motion=motions(max_frames=600, max_markers=20), size=st.integers(300, 20000))
def test_byte_budget_is_honoured_or_refused(motion, size):
    try:
        data = bstcodec.encode(motion, bytes=size)
    except bstcodec.BudgetError as exc:
        assert "smallest file reachable" in str(exc)
        return
    assert len(data) <= size
    _check_same_layout(motion, bstcodec.decode(data))


@given(motion=motions(max_frames=500, max_markers=10), data=st.data())
def test_frame_range_matches_full_decode(motion, data):
    encoded = bstcodec.encode(motion, rmse=1.0, segment=data.draw(st.sampled_from([16, 64, 1000])))
    full = bstcodec.decode(encoded)
    start = data.draw(st.integers(0, motion.n_frames - 1))
    stop = data.draw(st.integers(start + 1, motion.n_frames))
    part = bstcodec.decode(encoded, frames=slice(start, stop))
    np.testing.assert_allclose(part.points, full.points[start:stop], rtol=0, atol=1e-9)
    assert part.first_frame == motion.first_frame + start


def test_one_frame_one_marker():
    motion = bstcodec.Motion(np.array([[[1.0, 2.0, 3.0]]]), ["only"], 100.0)
    decoded = bstcodec.decode(bstcodec.encode(motion, rmse=0.01))
    assert bstcodec.error_of(motion, decoded)[0] <= 0.01


@pytest.mark.parametrize(
    "points, message",
    [
        (np.zeros((0, 2, 3)), "no frames"),
        (np.array([[[1.0, np.inf, 0.0]]]), "infinite"),
    ],
)
def test_unencodable_motions_are_refused(points, message):
    motion = bstcodec.Motion(points, ["a"] * points.shape[1], 100.0)
    with pytest.raises(bstcodec.InputError, match=message):
        bstcodec.encode(motion, rmse=1.0)


@pytest.mark.parametrize(
    "options, error",
    [
        ({"rmse": "2 parsecs"}, bstcodec.UsageError),
        ({"rmse": -1}, bstcodec.UsageError),
        ({"rmse": 1, "bytes": 100}, bstcodec.UsageError),
        ({"bytes": "12q"}, bstcodec.UsageError),
        ({"model": "magic"}, bstcodec.UsageError),
        ({"alpha": 1.5}, bstcodec.UsageError),
        ({"ks": 0}, bstcodec.UsageError),
        ({"model": "auto", "ks": 3}, bstcodec.UsageError),
        ({"rmse": 1e-12}, bstcodec.BudgetError),
        ({"bytes": 10}, bstcodec.BudgetError),
        ({"rmse": 0.01, "ks": 1, "kt": 1}, bstcodec.BudgetError),
        ({"rmse": True}, bstcodec.UsageError),
        ({"bytes": 1.5}, bstcodec.UsageError),
        ({"bytes": "1e30"}, bstcodec.UsageError),
    ],
)
def test_bad_options_and_impossible_budgets(options, error):
    rng = np.random.default_rng(0)
    motion = bstcodec.Motion(rng.normal(0, 100, size=(50, 4, 3)), list("abcd"), 100.0)
    with pytest.raises(error):
        bstcodec.encode(motion, **options)


@pytest.mark.parametrize("text, mm", [("2mm", 2.0), ("0.2cm", 2.0), ("0.002m", 2.0), ("2", 2.0), (2, 2.0)])
def test_rmse_units(text, mm):
    assert bstcodec.units.parse_length(text) == pytest.approx(mm)


@pytest.mark.parametrize("text, n", [("20000", 20000), ("20k", 20000), ("1.5M", 1_500_000), ("64KiB", 65536)])
def test_byte_sizes(text, n):
    assert bstcodec.units.parse_size(text) == n


def test_misused_api_calls_are_usage_errors_not_crashes():
    """What a caller gets wrong is a BstError naming it: not a Motion, points that are not numbers, a
    frame range that is not a plain slice; a size given as a whole float is still a size."""
    rng = np.random.default_rng(0)
    motion = bstcodec.Motion(rng.normal(0, 100, size=(50, 4, 3)), list("abcd"), 100.0)
    with pytest.raises(bstcodec.UsageError, match="expects a bstcodec.Motion, not ndarray"):
        bstcodec.encode(motion.points, rmse=1.0)
    with pytest.raises(bstcodec.InputError, match="array of numbers"):
        bstcodec.Motion(np.full((2, 1, 3), "x"), ["a"], 100.0)
    data = bstcodec.encode(motion, rmse=1.0)
    for frames in (slice(0, 10, 2), (0, 10), range(0, 10)):
        with pytest.raises(bstcodec.UsageError, match="slice"):
            bstcodec.decode(data, frames=frames)
    assert bstcodec.decode(data, frames=slice(-10, None)).n_frames == 10
    assert len(bstcodec.encode(motion, bytes=2000.0)) <= 2000


def test_a_budget_below_the_coders_resolution_says_why():
    """Coordinates of 1e9 mm cannot be coded to 1 mm: the refusal gives their spread and the least RMSE."""
    rng = np.random.default_rng(1)
    motion = bstcodec.Motion(rng.normal(0, 1e9, size=(50, 4, 3)), list("abcd"), 100.0)
    with pytest.raises(bstcodec.BudgetError, match=r"spread \S+ mm \(at least \S+ mm\); use --lossless"):
        bstcodec.encode(motion, rmse=1.0)


def test_a_fixed_model_larger_than_the_recording_is_said_not_silently_shrunk():
    """--ks above 3P or --kt above F: the model is as large as the recording allows, and a warning says so."""
    rng = np.random.default_rng(2)
    motion = bstcodec.Motion(rng.normal(0, 100, size=(40, 2, 3)), ["a", "b"], 100.0)
    with pytest.warns(UserWarning) as caught:
        data = bstcodec.encode(motion, ks=99, kt=500)
    said = {str(w.message) for w in caught}
    assert {"Ks = 99 is more than the 6 coordinates: Ks = 6", "Kt = 500 is more than the 40 frames: Kt = 40"} <= said
    assert bstcodec.format.bitstream.read(data).coded.ks == 6


def test_refusals_give_their_reason():
    """A maximum error below the coder's resolution says why no lossy layer exists; a wrong frame rate
    for a reader is a usage error before the file is read."""
    rng = np.random.default_rng(3)
    motion = bstcodec.Motion(rng.normal(0, 100, size=(50, 4, 3)), list("abcd"), 100.0)
    with pytest.raises(bstcodec.BudgetError, match="no lossy layer.*below what the lossy coder resolves"):
        bstcodec.encode(motion, max_error="1e-9mm")
    for rate in (-1.0, float("nan"), float("inf"), True):
        with pytest.raises(bstcodec.UsageError, match="frame rate"):
            bstcodec.read("no-such-file.npy", rate=rate)
