"""Long recordings: block-wise encoding and decoding in bounded memory."""

from __future__ import annotations

import tracemalloc

import numpy as np
import pytest

import bstcodec
from bstcodec.model import stream

RATE = 200.0


def _recording(frames: int, markers: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    t = (np.arange(frames) / RATE)[:, None, None]
    pts = rng.normal(0, 300, (1, markers, 3)) + rng.uniform(10, 80, (1, markers, 3)) * np.sin(
        2 * np.pi * rng.uniform(0.5, 2.5, (1, markers, 3)) * t + rng.uniform(0, 6, (1, markers, 3))
    )
    pts[..., 0] += 3000 * np.sin(2 * np.pi * t[:, :, 0] / 60)
    pts += rng.normal(0, 0.3, pts.shape)
    starts = rng.integers(0, frames - 200, size=(frames // 2000, 2))
    for f, m in starts:
        pts[f : f + rng.integers(5, 150), m % markers] = np.nan
    return pts


@pytest.fixture
def small_blocks(monkeypatch):
    """Make 'long' mean a few thousand frames so the block path is cheap to exercise."""
    monkeypatch.setattr(stream, "STREAM_FRAMES", 3000)
    monkeypatch.setattr(stream, "BLOCK_FRAMES", 1024)


def test_block_wise_round_trip(small_blocks, tmp_path):
    motion = bstcodec.Motion(_recording(10_000, 7), [f"m{i}" for i in range(7)], RATE, first_frame=3)
    data = bstcodec.encode(motion, rmse=1.0)
    decoded = bstcodec.decode(data)
    assert bstcodec.error_of(motion, decoded)[0] <= 1.0
    assert np.array_equal(np.isnan(decoded.points).any(axis=2), ~bstcodec.valid_mask(motion.points))
    pieces = list(stream.iter_decode(data))
    assert [s for s, _ in pieces] == sorted(s for s, _ in pieces) and len(pieces) > 1
    np.testing.assert_allclose(np.concatenate([p for _, p in pieces]), decoded.points, atol=1e-9)
    stream.decode_to_npy(data, tmp_path / "out.npy")
    np.testing.assert_allclose(np.load(tmp_path / "out.npy"), decoded.points, atol=1e-9)
    part = bstcodec.decode(data, frames=slice(4000, 4100))
    np.testing.assert_allclose(part.points, decoded.points[4000:4100], atol=1e-9)


def test_long_recording_options_are_limited(small_blocks):
    motion = bstcodec.Motion(_recording(4000, 3), list("abc"), RATE)
    for options in ({"bytes": "10k"}, {"lossless": True}, {"max_error": 5}, {"model": "paper", "rmse": 1}):
        with pytest.raises(bstcodec.UsageError):
            bstcodec.encode(motion, **options)


def test_memory_is_bounded_by_blocks_not_by_the_recording():
    """400,000 frames x 12 markers (115 MB of points): encoding and decoding allocate much less."""
    frames, markers = 400_000, 12
    points = _recording(frames, markers)
    motion = bstcodec.Motion(points, [f"m{i}" for i in range(markers)], RATE)
    block_bytes = stream.BLOCK_FRAMES * markers * 3 * 8
    bound = stream.MEMORY_BLOCKS * block_bytes + stream.MASK_BYTES * frames * markers
    assert bound < points.nbytes
    tracemalloc.start()
    data = bstcodec.encode(motion, rmse=2.0)
    encode_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.reset_peak()
    achieved, _ = stream.measure(points, data)
    decode_peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert achieved <= 2.0
    assert encode_peak <= bound, (encode_peak, bound)
    assert decode_peak <= bound, (decode_peak, bound)
