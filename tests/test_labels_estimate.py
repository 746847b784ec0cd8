"""tools/labels_estimate.py: the PPM model's ideal length behaves as a code length must."""

from __future__ import annotations

import math
import random

from tools import labels_estimate


def test_a_first_byte_costs_the_uniform_order_minus_one():
    assert math.isclose(labels_estimate.ppm_bits(b"a"), math.log2(labels_estimate.ALPHABET))


def test_repeated_text_costs_less_than_varied_bytes_of_its_length():
    repeated = b"Marker_\n" * 40
    rng = random.Random(5)
    varied = bytes(rng.randrange(256) for _ in range(len(repeated)))
    assert labels_estimate.ppm_bits(repeated) < 0.25 * labels_estimate.ppm_bits(varied)
    assert labels_estimate.ppm_bits(varied) > 7 * len(varied)  # (no model compresses random bytes)


def test_the_codings_blobs_are_the_labels_bytes():
    names = ["ann:LeftKnee", "ann:LeftHip", "M9", "M10"]
    found = labels_estimate.blobs(names)
    assert found["lines"] == b"ann:LeftKnee\nann:LeftHip\nM9\nM10\n"
    assert set(found) == {"lines", "front", "split"}
    assert "split" not in labels_estimate.blobs(["a\nb", "c"])
