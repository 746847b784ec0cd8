"""The text model of packed strings (spec §3.6, ``bstcodec.coding.text``): round trips, refusals, and
the same bytes from the reference decoder, which shares no code with it."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bstcodec
from bstcodec.coding import text
from bstcodec.format import binary, labels
from bstcodec.format.binary import ByteReader, ByteWriter

from . import reference_decoder

LABELS = [f"Subject:{side}{part}" for side in ("L", "R") for part in ("ASI", "PSI", "THI", "KNE", "TIB", "ANK")]


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=300) | st.lists(st.sampled_from(LABELS), max_size=30).map(lambda x: "\n".join(x).encode()))
def test_any_bytes_round_trip_through_both_decoders(data):
    stream = text.encode(data)
    assert not stream or stream[-1] != 0
    assert text.decode(stream, len(data), compiled=False) == data
    assert text.decode(stream, len(data), compiled=True) == data
    assert reference_decoder.text_model(stream, len(data)) == data


@settings(max_examples=60, deadline=None)
@given(st.binary(max_size=64), st.integers(0, 80))
def test_hostile_streams_give_what_the_reference_gives(stream, size):
    """Arbitrary bytes as a stream: the library refuses exactly what the reference refuses, and
    otherwise decodes the same bytes."""
    got = text.decode(stream, size, compiled=False)
    assert text.decode(stream, size, compiled=True) == got
    try:
        want = reference_decoder.text_model(stream, size)
    except ValueError:
        want = None
    assert got == want


def test_labels_take_the_text_model_when_it_is_smallest():
    """Labels with few long repeats: the text model (method 3) beats LZMA2 and zstd, and LABL holds it."""
    names = [f"{side}{part}" for side in ("Left", "Right") for part in ("Thigh", "Leg", "Foot", "Toe", "Heel", "Arm")]
    payload = labels.payload(names)
    assert payload[1] == binary.PACK_TEXT
    w = ByteWriter()
    binary.pack(w, b"".join(n.encode() + b"\n" for n in names), tuned=True)  # (without the text model)
    assert len(payload) < 1 + len(w.getvalue())
    chunk = bstcodec.format.container.Chunk("LABL", payload)
    assert labels.read(chunk, len(names), bstcodec.format.values.FORMAT_MAJOR) == names


def _packed(size: int, stream: bytes) -> ByteReader:
    w = ByteWriter()
    w.u8(binary.PACK_TEXT)
    w.varint(size)
    w.varint(len(stream))
    w.raw(stream)
    return ByteReader(w.getvalue(), 0, "LABL")


def test_a_text_model_string_too_long_or_not_exhausted_is_refused():
    data = b"LeftThigh\nRightThigh\n"
    stream = text.encode(data)
    assert binary.unpack(_packed(len(data), stream), 1 << 20, "labels") == data
    bad_streams = ((text.MAX_BYTES + 1, stream), (len(data), stream + b"\x01"), (len(data), stream + b"\x00"))
    for size, bad in bad_streams:
        with pytest.raises(bstcodec.FormatError, match="text model"):
            binary.unpack(_packed(size, bad), 1 << 20, "labels")
    with pytest.raises(ValueError):
        text.encode(bytes(text.MAX_BYTES + 1))
