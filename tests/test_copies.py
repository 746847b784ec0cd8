"""COPY (spec §17): finding repeated stretches, storing them, and refusing malformed ones."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np
import pytest

import bstcodec
from bstcodec.errors import FormatError
from bstcodec.model import copies


def _moving(frames: int, markers: int, seed: int) -> np.ndarray:
    """Markers moving several mm per frame (every velocity window is hashed)."""
    rng = np.random.default_rng(seed)
    steps = rng.normal(0, 3, (frames, markers, 3))
    return np.cumsum(steps, axis=0) + rng.normal(0, 300, (1, markers, 3))


def _plant(pts: np.ndarray, dst: int, src: int, lag: int, rows: slice, offset) -> np.ndarray:
    out = pts.copy()
    out[rows, dst] = pts[rows.start + lag : rows.stop + lag, src] + np.asarray(offset)
    return out


def test_a_planted_copy_is_found_exactly():
    pts = _plant(_moving(300, 4, 1), dst=3, src=1, lag=-40, rows=slice(100, 260), offset=(10.0, -3.25, 7.0))
    found = copies.find(pts)
    assert found is not None and len(found) == 1
    assert (found.dst[0], found.src[0], found.lag[0], found.start[0], found.count[0]) == (3, 1, -40, 100, 160)
    np.testing.assert_allclose(found.offset[0] * found.step, [10.0, -3.25, 7.0], atol=found.step)
    restored = copies.without(pts, found)
    assert np.isnan(restored[100:260, 3]).all() and np.isfinite(restored[:100, 3]).all()
    assert np.array_equal(found.apply(restored), pts) or np.abs(found.apply(restored) - pts).max() < copies.TOLERANCE_MM


@pytest.mark.parametrize("order", ["C", "F"])
def test_apply_fills_each_copied_sample_from_its_source(order, monkeypatch):
    """Copies.apply, in batches (a small APPLY_BATCH), on C- and Fortran-ordered points: each copied
    sample is its source plus the copy's offset, sample by sample, and nothing else changes."""
    monkeypatch.setattr(copies, "APPLY_BATCH", 7)
    c = copies.Copies(
        dst=np.array([2, 0, 3]), src=np.array([1, 1, 1]), lag=np.array([-3, 5, 0]), start=np.array([10, 0, 20]),
        count=np.array([12, 4, 9]), offset=np.array([[4, -2, 0], [0, 0, 1], [-7, 3, 2]]),
    )  # fmt: skip
    pts = np.asarray(_moving(40, 4, 5), order=order)
    expected = pts.copy()
    for d, s_, lag, start, count, offset in zip(c.dst, c.src, c.lag, c.start, c.count, c.offset, strict=True):
        for f in range(start, start + count):
            expected[f, d] = pts[f + lag, s_] + offset * c.step
    assert c.apply(pts) is pts
    assert np.array_equal(pts, expected)


def test_coverage_counts_the_copies_of_each_sample_and_apply_refuses_overflow():
    """Copies.coverage, built marker by marker, is the count of copies covering each sample counted
    directly (overlaps included); apply refuses a copy whose offset overflows, naming COPY."""
    c = copies.Copies(
        dst=np.array([2, 0, 2, 3]), src=np.array([1, 1, 1, 1]), lag=np.array([-3, 5, 0, 0]),
        start=np.array([10, 0, 15, 38]), count=np.array([12, 4, 9, 2]),
        offset=np.array([[4, -2, 0], [0, 0, 1], [-7, 3, 2], [0, 0, 0]]),
    )  # fmt: skip
    expected = np.zeros((40, 4), dtype=np.int32)
    for d, start, count in zip(c.dst, c.start, c.count, strict=True):
        expected[start : start + count, d] += 1
    assert np.array_equal(c.coverage(40, 4), expected)
    assert np.array_equal(c.destinations(40, 4), expected > 0)
    huge = dataclasses.replace(c, offset=c.offset * 0 + 1, step=1e308)
    pts = np.full((40, 4, 3), 1e308)  # finite, as is each offset, but not their sum
    with pytest.raises(FormatError, match="not finite") as refused, np.errstate(over="ignore"):  # (as decode runs)
        huge.apply(pts)
    assert refused.value.chunk == copies.COPY


def test_independent_or_short_or_inexact_repeats_are_not_copies():
    pts = _moving(400, 6, 2)
    assert copies.find(pts) is None
    short = _plant(pts, dst=2, src=0, lag=5, rows=slice(0, copies.MIN_FRAMES - 1), offset=(1.0, 2.0, 3.0))
    assert copies.find(short) is None
    noisy = _plant(pts, dst=2, src=0, lag=5, rows=slice(0, 300), offset=(1.0, 2.0, 3.0))
    noisy[:300, 2] += np.random.default_rng(3).normal(0, 10 * copies.TOLERANCE_MM, (300, 3))
    assert copies.find(noisy) is None


def test_copies_never_chain_and_never_overlap():
    """Marker 1 repeats marker 0, marker 2 repeats marker 1: marker 2's source is a copy, so it copies marker 0."""
    pts = _moving(300, 3, 4)
    pts[:, 1] = pts[:, 0] + 50.0
    pts[:, 2] = pts[:, 1] + 50.0
    found = copies.find(pts)
    assert found is not None
    copied = found.destinations(300, 3)
    _, _, src_frames, src_markers = found._samples()
    assert not copied[src_frames, src_markers].any()
    assert int(found.count.sum()) == int(copied.sum())  # no sample is copied twice
    assert copied[:, 0].sum() == 0 and copied[:, 1:].all()


def test_a_self_repeat_is_a_copy_of_the_earlier_frames():
    pts = _moving(400, 2, 5)
    pts[250:, 1] = pts[50:200, 1] + (0.0, 0.0, 20.0)
    found = copies.find(pts)
    assert found is not None and found.dst.tolist() == [1] and found.src.tolist() == [1]
    assert found.lag.tolist() == [-200] and found.start.tolist() == [250] and found.count.tolist() == [150]


def test_payload_round_trip_and_the_file_decodes_the_copies():
    pts = _plant(_moving(240, 3, 6), dst=0, src=2, lag=30, rows=slice(0, 200), offset=(0.0, 100.0, 0.0))
    pts[205:215, 1] = np.nan
    motion = bstcodec.Motion(pts, ["a", "b", "c"], 100.0)
    data = bstcodec.encode(motion, rmse=1.0)
    parsed = bstcodec.format.bitstream.read(data)
    found = copies.of_file(parsed)
    again = copies.read(copies.payload(found), 0, 240, np.isfinite(copies.without(pts, found)).all(axis=2))
    for name in ("dst", "src", "lag", "start", "count", "offset"):
        assert np.array_equal(getattr(again, name), getattr(found, name))
    decoded = bstcodec.decode(data).points
    assert bstcodec.rmse_3d(pts, decoded) <= 1.0
    assert len(found) == 1 and found.count[0] == 200  # (the later marker is the copy: c repeats a)
    d, s, lag, a = int(found.dst[0]), int(found.src[0]), int(found.lag[0]), int(found.start[0])
    shift = found.offset[0] * found.step
    np.testing.assert_allclose(decoded[a : a + 200, d], decoded[a + lag : a + lag + 200, s] + shift, atol=1e-9)
    part = bstcodec.decode(data, frames=slice(10, 50)).points
    np.testing.assert_array_equal(part, decoded[10:50])


def test_byte_budget_counts_the_copy_chunk():
    pts = _plant(_moving(400, 4, 7), dst=3, src=0, lag=0, rows=slice(0, 400), offset=(5.0, 5.0, 5.0))
    motion = bstcodec.Motion(pts, list("abcd"), 100.0)
    data = bstcodec.encode(motion, bytes=3000)
    assert len(data) <= 3000
    assert copies.of_file(bstcodec.format.bitstream.read(data)) is not None


def test_disabled_copies_and_exact_encodings_write_no_copy_chunk():
    pts = _plant(_moving(200, 2, 8), dst=1, src=0, lag=0, rows=slice(0, 200), offset=(1.0, 0.0, 0.0))
    motion = bstcodec.Motion(pts, ["a", "b"], 100.0)
    for options in (dict(rmse=1.0, find_copies=False), dict(max_error=2.0)):
        parsed = bstcodec.format.bitstream.read(bstcodec.encode(motion, **options))
        assert copies.of_file(parsed) is None


def _valid(frames: int, markers: int, missing: list[tuple[slice, int]]) -> np.ndarray:
    valid = np.ones((frames, markers), dtype=bool)
    for rows, marker in missing:
        valid[rows, marker] = False
    return valid


@pytest.mark.parametrize(
    ("fields", "why"),
    [
        (dict(dst=[1, 1], src=[0, 0], lag=[0, 0], start=[0, 5], count=[10, 10]), "copied once"),
        (dict(dst=[1], src=[0], lag=[-1], start=[0], count=[10]), "outside"),
        (dict(dst=[1], src=[2], lag=[0], start=[0], count=[10]), "outside"),
        (dict(dst=[1], src=[0], lag=[0], start=[0], count=[0]), "outside"),
        (dict(dst=[0], src=[1], lag=[0], start=[0], count=[10]), "missing in MASK"),
        (dict(dst=[1], src=[1], lag=[10], start=[0], count=[10]), "valid in MASK"),
    ],
)
def test_malformed_copies_are_refused(fields, why):
    n = len(fields["dst"])
    c = copies.Copies(**{k: np.array(v, dtype=np.int64) for k, v in fields.items()}, offset=np.zeros((n, 3), np.int64))
    valid = _valid(20, 2, [(slice(0, 15), 1)])
    with pytest.raises(FormatError, match=why):
        copies.read(copies.payload(c), 0, 20, valid)


def test_far_or_huge_copies_are_not_kept_and_encode_cleanly():
    """A copy 1 km away has an offset too large for a symbol (not kept); coordinates near 1e308 warn nothing."""
    pts = _plant(_moving(200, 2, 9), dst=1, src=0, lag=0, rows=slice(0, 200), offset=(1e6, 0.0, 0.0))
    assert copies.find(pts) is None
    assert bstcodec.rmse_3d(pts, bstcodec.decode(bstcodec.encode(bstcodec.Motion(pts, ["a", "b"], 100.0))).points) <= 1
    huge = np.where(_moving(200, 2, 10) > 0, 1.5e308, -1.5e308)  # frame differences overflow to inf
    huge[:, 1] = huge[:, 0]
    with warnings.catch_warnings():  # no overflow warning escapes; the exact duplicate is still found
        warnings.simplefilter("error")
        found = copies.find(huge)
    assert found is not None and found.count.tolist() == [200] and not found.offset.any()


def test_a_zero_sample_is_missing_for_copies_too():
    """(0, 0, 0) is a missing sample (C3D): it is neither copied nor a copy's source."""
    pts = _plant(_moving(200, 2, 11), dst=1, src=0, lag=0, rows=slice(0, 200), offset=(5.0, 0.0, 0.0))
    pts[100, 0] = 0.0
    found = copies.find(pts)
    assert found is not None
    _, _, src_frames, src_markers = found._samples()
    assert not ((src_frames == 100) & (src_markers == 0)).any()
    motion = bstcodec.Motion(pts, ["a", "b"], 100.0)
    assert bstcodec.error_of(motion, bstcodec.decode(bstcodec.encode(motion, rmse=0.5)))[0] <= 0.5
