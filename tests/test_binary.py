"""The byte-level reader (bstcodec.format.binary) against the spec's conventions (§1)."""

from __future__ import annotations

import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from bstcodec.errors import FormatError
from bstcodec.format.binary import VARINT_MAX_BYTES, ByteReader, ByteWriter


def _reference_varint(data: bytes) -> tuple[int, int] | str:
    """(value, bytes used) of the LEB128 varint at the start of ``data``, or why it is refused.

    Written from the spec: 7 bits per byte, least significant first, the high bit
    set on every byte but the last, at most VARINT_MAX_BYTES bytes, no trailing
    zero byte (minimal encoding).
    """
    value = 0
    for i in range(VARINT_MAX_BYTES):
        if i >= len(data):
            return "truncated"
        value |= (data[i] & 0x7F) << (7 * i)
        if not data[i] & 0x80:
            return "non-minimal" if i and data[i] == 0 else (value, i + 1)
    return "too long"


@given(data=st.binary(max_size=12), skip=st.integers(0, 3))
def test_varint_reads_what_the_spec_defines(data, skip):
    """Any bytes: the same value and length, or the same refusal, at the right offset."""
    r = ByteReader(data, offset=100)
    if skip > len(data):
        return
    r.take(skip)
    expected = _reference_varint(data[skip:])
    if isinstance(expected, str):
        with pytest.raises(
            FormatError,
            match={"truncated": "needs 1 bytes", "non-minimal": "non-minimal", "too long": "longer than"}[expected],
        ):
            r.varint("v")
        return
    value, used = expected
    assert r.varint("v") == value
    assert r.offset == 100 + skip + used


@given(value=st.integers(0, (1 << (7 * VARINT_MAX_BYTES)) - 1), limit=st.none() | st.integers(0, 1 << 40))
def test_varint_round_trip_and_limit(value, limit):
    w = ByteWriter()
    w.varint(value)
    w.u8(7)
    r = ByteReader(w.getvalue())
    if limit is not None and value > limit:
        with pytest.raises(FormatError, match="above the limit"):
            r.varint("v", limit)
        return
    assert r.varint("v", limit) == value
    assert r.u8() == 7
    r.expect_end()


def test_fixed_width_fields_and_their_refusals():
    blob = struct.pack("<BHIqd", 1, 2, 3, -4, 5.5)
    r = ByteReader(blob)
    assert (r.u8(), r.u16(), r.u32(), r.i64(), r.f64()) == (1, 2, 3, -4, 5.5)
    with pytest.raises(FormatError, match="u8 needs 1 bytes but only 0 remain"):
        r.u8()
    with pytest.raises(FormatError, match="f64 needs 8 bytes but only 3 remain"):
        ByteReader(b"abc").f64()
