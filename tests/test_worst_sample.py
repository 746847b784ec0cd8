"""Where the largest error is, and whether the source has an isolated spike there (issue 25): the
``stat`` chunk's worst-sample fields, and what ``bstc demo``, ``info`` and ``encode -v`` say."""

from __future__ import annotations

import dataclasses
import json
import subprocess
import sys

import numpy as np
import pytest

import bstcodec
from bstcodec.apps import info
from bstcodec.format import bitstream, container, values
from bstcodec.io.samples import DEMO_SAMPLE
from bstcodec.motion import SPIKE_RATIO, spike_jump, worst_sample
from tools import make_vectors

from . import reference_decoder

BSTC = [sys.executable, "-m", "bstcodec"]
#: What the message of a spike must say (the option that keeps such samples).
SPIKE_WORDS = ("isolated spike", "--max-error")


def _stat(data: bytes) -> values.Stats:
    return bitstream.read(data).coded.stats


def _chunk(payload: bytes) -> container.Chunk:
    return container.Chunk(values.STATS, payload)


# ----------------------------------------------------------------------------- the stat fields


@pytest.mark.parametrize(
    "worst",
    [
        {"worst_marker": 2, "worst_frame": 1952, "worst_spike": True},
        {"worst_marker": 0, "worst_frame": 0, "worst_spike": False},
        {"worst_marker": 70000, "worst_frame": 2**31, "worst_spike": False},
        {},  # not recorded
    ],
)
def test_the_worst_sample_fields_round_trip(worst):
    st = values.Stats(model="auto", rmse_mm=1.5, max_error_mm=9.0, target_rmse_mm=2.0, encoder="x 1", **worst)
    payload = bitstream.stats_payload(st)
    assert bitstream._read_stats(_chunk(payload)) == st
    ref = reference_decoder.read_stats(payload)
    assert (ref["worst_marker"], ref["worst_frame"], ref["worst_spike"]) == (
        st.worst_marker,
        st.worst_frame,
        st.worst_spike,
    )


def test_a_stat_payload_from_before_the_worst_sample_records_none():
    st = values.Stats(encoder="old", worst_marker=3, worst_frame=7)
    payload = bitstream.stats_payload(st)
    old = payload[:-2]  # (marker 4 and frame 7: one byte each)
    got = bitstream._read_stats(_chunk(old))
    assert (got.worst_marker, got.worst_frame, got.worst_spike) == (-1, -1, False)
    assert reference_decoder.read_stats(old)["worst_marker"] == -1


@pytest.mark.parametrize(
    "kinds, tail",
    [(0, b"\x00\x05"), (bitstream.STATS_SPIKE, b"\x00\x00"), (bitstream.STATS_SPIKE, b""), (32, b"\x01\x05")],
)
def test_malformed_worst_sample_fields_are_refused(kinds, tail):
    """A frame or a spike flag without a marker, or an unknown bit of the kinds byte (§11), is refused."""
    payload = bytes([kinds]) + bitstream.stats_payload(values.Stats(encoder="x"))[1:-2] + tail
    with pytest.raises(bstcodec.FormatError):
        bitstream._read_stats(_chunk(payload))
    with pytest.raises(ValueError):
        reference_decoder.read_stats(payload)


# ----------------------------------------------------------------------------- isolated spikes


def _line(frames: int = 50) -> np.ndarray:
    """One marker moving 5 mm per frame along x (F, 1, 3)."""
    points = np.zeros((frames, 1, 3))
    points[:, 0, 0] = 5.0 * np.arange(frames)
    points[:, 0, 1] = 500.0
    return points


def test_an_isolated_spike_is_one_and_a_step_or_a_fast_move_is_not():
    spike = _line()
    spike[20, 0, 1] += 95.0
    assert spike_jump(spike, 20, 0) == pytest.approx(np.hypot(5.0, 95.0))
    step = _line()
    step[20:, 0, 1] += 95.0  # a jump that stays
    fast = _line()
    fast[:, 0, 0] *= 20  # 100 mm per frame, smoothly
    double = _line()
    double[20:22, 0, 1] += 95.0  # two frames away: not isolated
    gap = spike.copy()
    gap[21] = np.nan  # no valid neighbour after
    for points, frame in ((step, 20), (fast, 20), (double, 20), (double, 21), (gap, 20), (spike, 0), (spike, 49)):
        assert spike_jump(points, frame, 0) == 0.0
    across = spike.copy()
    across[21, 0, 1] += 95.0 / SPIKE_RATIO * 1.01  # neighbours far enough apart that the ratio fails
    assert spike_jump(across, 20, 0) == 0.0


def test_the_largest_error_at_a_spike_not_followed_is_called_a_spike_and_one_followed_is_not():
    source = _line()
    source[20, 0, 1] += 95.0
    smooth = _line()  # a model that does not follow the spike
    where = worst_sample(source, smooth)
    assert (where.frame, where.marker, where.spike) == (20, 0, True)
    close = smooth.copy()
    close[20, 0, 1] += 90.0  # follows most of it: the error (5 mm) is not the spike's
    close[30, 0, 1] += 6.0  # and the largest error is elsewhere, on a smooth stretch
    where = worst_sample(source, close)
    assert (where.frame, where.spike) == (30, False)
    assert worst_sample(source[:0], smooth[:0]) is None


# ----------------------------------------------------------------------------- messages


@pytest.fixture(scope="module")
def demo_file() -> tuple[bytes, bstcodec.Motion, bstcodec.Motion]:
    motion = bstcodec.read(DEMO_SAMPLE)
    data = bstcodec.encode(motion, rmse=2.0)
    return data, motion, bstcodec.decode(data)


def _expected_worst(motion: bstcodec.Motion, decoded: bstcodec.Motion) -> tuple[str, int, float]:
    """(label, frame, jump) of the largest error, found here with numpy alone."""
    error = np.linalg.norm(motion.points - decoded.points, axis=2)
    frame, marker = np.unravel_index(np.nanargmax(error), error.shape)
    before, here, after = motion.points[frame - 1 : frame + 2, marker]
    jump = min(np.linalg.norm(here - before), np.linalg.norm(here - after))
    assert jump > SPIKE_RATIO * np.linalg.norm(after - before)  # (the sample's glitch, measured independently)
    return motion.labels[marker], int(frame), float(jump)


def test_info_names_the_demo_samples_largest_error_and_calls_it_a_spike(demo_file):
    data, motion, decoded = demo_file
    label, frame, _ = _expected_worst(motion, decoded)
    summary = info.summary(data)
    assert (summary["worst_label"], summary["worst_frame"], summary["worst_spike"]) == (label, frame, True)
    text = info.render(summary, "d.bst")
    (line,) = [x for x in text.splitlines() if x.startswith("worst")]
    assert f"{label}, frame {frame}" in line
    assert all(word in line for word in SPIKE_WORDS)


def test_with_max_error_the_spike_is_kept_and_not_called_one(demo_file):
    _, motion, _ = demo_file
    data = bstcodec.encode(motion, rmse=2.0, max_error=5.0)
    st = _stat(data)
    assert st.max_error_mm <= 5.0 and st.worst_marker >= 0 and not st.worst_spike
    assert "spike" not in info.render(info.summary(data), "m.bst")


def test_demo_and_encode_verbose_say_where_and_why(tmp_path, demo_file):
    _, motion, decoded = demo_file
    label, frame, _ = _expected_worst(motion, decoded)
    demo = subprocess.run([*BSTC, "demo", "-o", str(tmp_path / "demo")], capture_output=True, check=True)
    (line,) = [x for x in demo.stdout.decode().splitlines() if x.startswith("worst")]
    assert f"{label}, frame {frame}" in line and all(word in line for word in SPIKE_WORDS)
    bst = tmp_path / "demo" / "walking_optitrack.bst"
    described = json.loads(subprocess.run([*BSTC, "info", "--json", str(bst)], capture_output=True, check=True).stdout)
    assert (described["worst_label"], described["worst_frame"], described["worst_spike"]) == (label, frame, True)
    verbose = subprocess.run(
        [*BSTC, "encode", "-v", str(DEMO_SAMPLE), str(tmp_path / "v.bst"), "--rmse", "2mm"], capture_output=True
    )
    assert verbose.returncode == 0, verbose.stderr.decode()
    (line,) = [x for x in verbose.stderr.decode().splitlines() if x.startswith("worst")]
    assert f"{label}, frame {frame}" in line and all(word in line for word in SPIKE_WORDS)


def test_a_file_without_the_fields_says_nothing_of_a_worst_sample(demo_file):
    data, _, _ = demo_file
    parsed = bitstream.read(data)
    coded = dataclasses.replace(parsed.coded, stats=dataclasses.replace(parsed.coded.stats, worst_marker=-1))
    summary = info.summary(bitstream.write(coded))
    assert "worst_marker" not in summary
    assert not any(line.startswith("worst") for line in info.render(summary, "x.bst").splitlines())


@pytest.mark.parametrize("encoder", ["bstcodec 1.0.0.dev0", "bstcodec ", "someone else's 2.1", ""])
def test_the_encoder_round_trips_by_its_bit_or_name(encoder):
    """§11 (8.0): when the encoder is bstcodec, a bit of the kinds byte says so and its version is
    stored alone; any other name is stored whole."""
    payload = bitstream.stats_payload(values.Stats(encoder=encoder))
    named = encoder.startswith(bitstream.STATS_ENCODER_NAME)
    assert bool(payload[0] & bitstream.STATS_THIS_ENCODER) == named
    assert (b"bstcodec" in payload) == (not named and "bstcodec" in encoder)
    assert bitstream._read_stats(_chunk(payload)).encoder == encoder
    assert reference_decoder.read_stats(payload)["encoder"] == encoder


def test_a_7_0_stat_reads_as_before():
    """Before 8.0: u8 model, u8 rule, the encoder as one text, the worst sample with a u8 spike flag."""
    st = values.Stats(
        model="paper", rule="search", encoder="bstcodec 0.9", worst_marker=2, worst_frame=9, worst_spike=True
    )
    coded = bitstream.read((make_vectors.OUT / "pca-segments.bst").read_bytes()).coded
    coded.stats, coded.chunk_cache = st, None
    old = make_vectors._stat_with_text(bitstream.write(coded))
    assert old[:2] == b"\x01\x02" and old[-1] == 1
    assert bitstream._read_stats(_chunk(old), major=7) == st
    ref = reference_decoder.read_stats(old, 7)
    assert (ref["encoder"], ref["worst_frame"], ref["worst_spike"]) == ("bstcodec 0.9", 9, True)
