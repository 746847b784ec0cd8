"""LABL (spec §5, 6.0): the labels as a text list or front codes (split into codes and suffix lines
from 7.0); every list comes back verbatim, in both decoders, and a damaged one is refused."""

from __future__ import annotations

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bstcodec import FormatError
from bstcodec.format import labels
from bstcodec.format.binary import ByteWriter, pack
from bstcodec.format.container import Chunk
from bstcodec.format.values import FORMAT_MAJOR, MAX_LABEL_BYTES

from . import reference_decoder

MAJOR = FORMAT_MAJOR

#: Labels as labs name markers: subjects, numbers (zero-padded or not), repeats, empties, non-ASCII.
LABEL = st.one_of(
    st.builds(lambda s, n: f"{s}{n}", st.sampled_from(["Marker_", "Probe", "M0", "Derrick:", ""]), st.integers(0, 120)),
    st.builds(lambda s, m: f"{s}:{m}", st.sampled_from(["Derrick", "boîte"]), st.sampled_from(["C7", "LASI"])),
    st.text(max_size=12),
    st.sampled_from(["", "9", "09", "099", "Marker_9", "Marker_09", "x" * MAX_LABEL_BYTES, "9" * MAX_LABEL_BYTES]),
)


def _chunk(payload: bytes) -> Chunk:
    return Chunk("LABL", payload, 0)


def _varint(value: int) -> bytes:
    """A varint's bytes, for hand-built payloads."""
    w = ByteWriter()
    w.varint(value)
    return w.getvalue()


def _coded(coding: int, blob: bytes) -> bytes:
    w = ByteWriter()
    w.u8(coding)
    pack(w, blob)
    return w.getvalue()


@given(st.lists(LABEL, max_size=60))
def test_every_label_list_comes_back_verbatim(names):
    payload = labels.payload(names)
    assert labels.read(_chunk(payload), len(names), MAJOR) == names
    assert reference_decoder.read_labels(payload, len(names), MAJOR) == names


def test_numbered_and_prefixed_labels_take_the_front_codes():
    numbered = [f"Marker_{i}" for i in range(1, 55)]
    payload = labels.payload(numbered)
    assert payload[0] == labels.CODING_FRONT
    assert len(payload) < len(labels.payload(["x"]) * 10)  # (54 labels in a few bytes each)
    assert labels.read(_chunk(payload), 54, MAJOR) == numbered


@pytest.mark.parametrize(
    ("previous", "following"),
    [(b"M9", b"M10"), (b"M09", b"M10"), (b"M0099", b"M0100"), (b"9", b"10"), (b"a1b2", b"a1b3"), (b"M", None)],
)
def test_next_number(previous, following):
    assert labels.next_number(previous) == following


@pytest.mark.parametrize(
    ("coding", "blob"),
    [
        (labels.CODING_FRONT, b"\x00"),  # the next number of the empty first label
        (labels.CODING_FRONT, b"\x02\x01a"),  # a prefix of 1 byte of the empty first label
        (labels.CODING_FRONT, b"\x01\x01a\x03\x00"),  # a prefix of 2 bytes of "a"
        (labels.CODING_FRONT, b"\x01\x02\xff\xfe"),  # not UTF-8
        (labels.CODING_FRONT, b"\x01\x01a\x01\x01b\x00"),  # a third label the list does not declare
        (labels.CODING_SPLIT, b"\x01\x01ab\n"),  # one suffix for two labels that need one each
        (labels.CODING_SPLIT, b"\x01\x00a\nb\n"),  # a suffix for a label coded as the next number (of "a")
        (labels.CODING_SPLIT, b"\x01\x01a\nb"),  # the last suffix without its line end
        (labels.CODING_SPLIT, b"\x01\x01a\nb\nc\n"),  # a third suffix
    ],
    ids=[
        "next-of-empty",
        "prefix-of-empty",
        "prefix-too-long",
        "not-utf8",
        "trailing",
        "split-too-few",
        "split-next-of-letters",
        "split-no-line-end",
        "split-too-many",
    ],
)
def test_damaged_front_codes_are_refused(coding, blob):
    payload = _coded(coding, blob)
    with pytest.raises(FormatError):
        labels.read(_chunk(payload), 2, MAJOR)
    with pytest.raises(ValueError):
        reference_decoder.read_labels(payload, 2, MAJOR)


def test_a_label_past_the_limit_is_refused():
    longest = b"\x01" + _varint(MAX_LABEL_BYTES) + b"9" * MAX_LABEL_BYTES
    assert labels.read(_chunk(_coded(labels.CODING_FRONT, longest)), 1, MAJOR) == ["9" * MAX_LABEL_BYTES]
    payload = _coded(labels.CODING_FRONT, longest + b"\x00")  # ("99...9" plus one has 4097 digits)
    with pytest.raises(FormatError):
        labels.read(_chunk(payload), 2, MAJOR)
    with pytest.raises(ValueError):
        reference_decoder.read_labels(payload, 2, MAJOR)


def test_an_unknown_coding_is_refused():
    with pytest.raises(FormatError):
        labels.read(_chunk(_coded(3, b"")), 0, MAJOR)
    with pytest.raises(FormatError):  # (split front codes came with 7.0)
        labels.read(_chunk(_coded(labels.CODING_SPLIT, b"")), 0, labels.PACKED_LABELS_MAJOR)
    with pytest.raises(ValueError):
        reference_decoder.read_labels(_coded(labels.CODING_SPLIT, b""), 0, labels.PACKED_LABELS_MAJOR)


def test_one_subjects_joints_take_the_split_front_codes():
    """Codes first, then the suffixes as lines: shorter than coding 1 for these (§5, coding 2)."""
    joints = [f"ann:{side}{joint}" for side in ("Left", "Right") for joint in ("Shoulder", "Elbow", "Wrist", "Hip")]
    payload = labels.payload(joints)
    assert payload[0] == labels.CODING_SPLIT
    assert labels.read(_chunk(payload), len(joints), MAJOR) == joints
    assert reference_decoder.read_labels(payload, len(joints), MAJOR) == joints
    with_newline = [*joints[:-1], "ann:Right\nHip"]  # (a suffix holding the line end: never coding 2)
    payload = labels.payload(with_newline)
    assert payload[0] != labels.CODING_SPLIT
    assert labels.read(_chunk(payload), len(joints), MAJOR) == with_newline
