"""Damaged and hostile .bst data: always a BstError (never another exception), fast.

Plain mutations are caught by the CRCs; mutations with the CRC recomputed reach
the payload parsers, which must refuse them or decode something well-formed.
"""

from __future__ import annotations

import struct
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bstcodec
from bstcodec.format import container, values
from bstcodec.format.binary import ByteWriter
from tools import make_vectors

from . import reference_decoder

#: A decode of these small files must finish well within this (seconds).
DECODE_TIME_LIMIT = 1.0


def _sample() -> bytes:
    rng = np.random.default_rng(7)
    t = np.linspace(0, 3, 300)[:, None, None]
    pts = rng.normal(0, 300, (1, 6, 3)) + 40 * np.sin(2 * np.pi * rng.uniform(0.2, 2, (1, 6, 3)) * t)
    pts[50:80, 2] = np.nan
    return bstcodec.encode(bstcodec.Motion(pts, list("abcdef"), 100.0), rmse=0.5, segment=64)


SAMPLE = _sample()
CHUNKS = list(container.iter_chunks(SAMPLE))


def _decode_or_refuse(data: bytes) -> bstcodec.Motion | None:
    start = time.perf_counter()
    try:
        motion = bstcodec.decode(data)
    except bstcodec.FormatError:
        motion = None
    assert time.perf_counter() - start < DECODE_TIME_LIMIT
    return motion


@given(pos=st.integers(0, len(SAMPLE) - 1), bit=st.integers(0, 7))
def test_any_bit_flip_is_refused(pos, bit):
    data = bytearray(SAMPLE)
    data[pos] ^= 1 << bit
    with pytest.raises(bstcodec.FormatError):
        bstcodec.decode(bytes(data))


@given(cut=st.integers(0, len(SAMPLE) - 1))
def test_any_truncation_is_refused(cut):
    with pytest.raises(bstcodec.FormatError):
        bstcodec.decode(SAMPLE[:cut])


@given(pos=st.integers(0, len(SAMPLE)), junk=st.binary(min_size=1, max_size=16))
def test_inserted_bytes_are_refused(pos, junk):
    with pytest.raises(bstcodec.FormatError):
        bstcodec.decode(SAMPLE[:pos] + junk + SAMPLE[pos:])


def _rebuild(index: int, payload: bytes) -> bytes:
    parts = [(c.type, c.payload) for c in CHUNKS[:-1]]
    parts[index] = (parts[index][0], payload)
    return container.assemble(parts)


@settings(max_examples=200)
@given(index=st.integers(0, len(CHUNKS) - 2), data=st.data())
def test_payload_mutations_with_valid_crc(index, data):
    """Mutate one chunk payload and recompute its CRC: refused, or decoded well-formed."""
    payload = bytearray(CHUNKS[index].payload)
    kind = data.draw(st.sampled_from(["flip", "byte", "truncate", "extend"]))
    if kind == "flip" and payload:
        pos = data.draw(st.integers(0, len(payload) - 1))
        payload[pos] ^= 1 << data.draw(st.integers(0, 7))
    elif kind == "byte" and payload:
        payload[data.draw(st.integers(0, len(payload) - 1))] = data.draw(st.integers(0, 255))
    elif kind == "truncate":
        payload = payload[: data.draw(st.integers(0, len(payload)))]
    else:
        payload += data.draw(st.binary(min_size=1, max_size=8))
    motion = _decode_or_refuse(_rebuild(index, bytes(payload)))
    if motion is not None:
        valid = np.isfinite(motion.points).all(axis=2)
        assert motion.points.shape[2] == 3
        assert np.isfinite(motion.points[valid]).all()


@settings(max_examples=100)
@given(
    types=st.lists(
        st.sampled_from(["HEAD", "LABL", "MODL", "MASK", "SHAP", "COEF", "stat", "BEND", "Q", "q"]), max_size=8
    ),
    payloads=st.lists(st.binary(max_size=40), min_size=8, max_size=8),
)
def test_random_chunk_sequences(types, payloads):
    data = container.SIGNATURE + b"".join(container.frame(t, p) for t, p in zip(types, payloads, strict=False))
    _decode_or_refuse(data)


@given(st.binary(max_size=200))
def test_random_bytes(blob):
    _decode_or_refuse(blob)
    _decode_or_refuse(container.SIGNATURE + blob)


def _head(n_frames: int, n_markers: int, flags: int = 0, rest: bytes = b"") -> bytes:
    """A HEAD payload of this format (spec §4): varint F and P, flags; by default f64 rate, i64 first frame,
    f64 scale."""
    w = ByteWriter()
    w.u8(values.FORMAT_MAJOR)
    w.u8(0)
    w.varint(n_frames)
    w.varint(n_markers)
    w.u8(flags)
    w.raw(rest or struct.pack("<dqd", 100.0, 0, 1.0))
    w.text("mm")
    return w.getvalue()


def test_huge_declared_sizes_are_refused_before_allocating():
    with pytest.raises(bstcodec.FormatError, match="implausible"):
        bstcodec.decode(_rebuild(0, _head(2**32 - 1, 65535)))


@pytest.mark.parametrize(
    ("head", "message"),
    [
        (_head(2**32, 1), "frame count"),
        (_head(0, 1), "at least 1"),
        (_head(10, 65536), "exceeds"),
        (_head(10, 1, flags=64), "HEAD flags"),
        (_head(10, 1, flags=2 | 16, rest=struct.pack("<dq", 100.0, 0) + b"\x01"), "HEAD flags"),
        (_head(10, 1, flags=9, rest=b"\x64" + struct.pack("<qd", 0, 1.0)), "HEAD flags"),
        (_head(10, 1, flags=8, rest=struct.pack("<fqd", -1.0, 0, 1.0)), "frame rate must be positive"),
        (_head(10, 1, flags=1, rest=b"\x00" + struct.pack("<qd", 0, 1.0)), "frame rate must be positive"),
        (_head(10, 1, flags=1, rest=b"\x80\x80\x80\x80\x10" + struct.pack("<qd", 0, 1.0)), "frame rate"),
        (_head(10, 1, flags=2, rest=struct.pack("<dq", 100.0, 0) + b"\x00"), "millimetres per unit must be positive"),
        (_head(10, 1, rest=struct.pack("<dqd", float("nan"), 0, 1.0)), "frame rate"),
    ],
)
def test_malformed_compact_head_is_refused(head, message):
    """Format 4.0's HEAD varints and flags (spec §4): each out-of-range field refused, naming it."""
    with pytest.raises(bstcodec.FormatError, match=message):
        bstcodec.decode(_rebuild(0, head))


def test_compact_head_numbers_decode():
    """Whole rate and scale as varints, a negative first frame as a zigzag varint (spec §4)."""
    motion = bstcodec.decode(SAMPLE)
    data = _rebuild(0, _head(motion.n_frames, motion.n_markers, flags=7, rest=bytes([200, 1, 5, 10])))
    got = bstcodec.decode(data)
    assert (got.rate, got.first_frame) == (200.0, -3)
    np.testing.assert_array_equal(np.isnan(got.points), np.isnan(motion.points))


def _varint(n: int) -> bytes:
    w = ByteWriter()
    w.varint(n)
    return w.getvalue()


def test_oversized_chunk_length_is_refused():
    head = CHUNKS[0]
    for length, message in ((len(SAMPLE), "remain"), (container.MAX_CHUNK_PAYLOAD + 1, "limit")):
        data = SAMPLE[: head.start + 1] + _varint(length) + SAMPLE[head.offset :]  # (after its letter)
        with pytest.raises(bstcodec.FormatError, match=message):
            bstcodec.decode(data)


def test_the_file_crc_covers_every_byte():
    """One CRC-32 in BEND covers the signature's chunks, their types and lengths (§2): any flip is refused."""
    for at in (CHUNKS[1].start, CHUNKS[1].start + 1, CHUNKS[2].offset, len(SAMPLE) - 6):
        data = bytearray(SAMPLE)
        data[at] ^= 0x01
        with pytest.raises(bstcodec.FormatError):
            bstcodec.decode(bytes(data))
    data = bytearray(SAMPLE)
    data[CHUNKS[1].start] ^= 0x20  # a type still a letter (L -> l): the CRC is what refuses it
    with pytest.raises(bstcodec.IntegrityError, match="CRC"):
        bstcodec.decode(bytes(data))


def test_a_major_framed_as_another_is_refused():
    """§2: a HEAD framed as another major frames its chunks is refused by both decoders: an 8.0 HEAD with
    4-letter types, a 7.0 HEAD (u16 version) with a CRC per chunk or with 1-letter types, a 6.0 one in
    7.0 framing."""
    chunks = [(c.type, c.payload) for c in CHUNKS[:-1]]
    seven = make_vectors.as_major(SAMPLE, 7)
    seven_chunks = [(c.type, c.payload) for c in container.iter_chunks(seven)][:-1]
    six = [("HEAD", struct.pack("<HH", 6, 0) + chunks[0][1][2:])] + seven_chunks[1:]
    framed = (
        make_vectors.names_assemble(chunks),
        make_vectors.legacy_assemble(seven_chunks),
        container.assemble(seven_chunks),
        make_vectors.names_assemble(six),
    )
    for data in framed:
        with pytest.raises(bstcodec.FormatError, match="frame its chunks"):
            bstcodec.decode(data)
        with pytest.raises(ValueError):
            reference_decoder.decode(data)


def test_7_0_fields_are_refused_in_a_6_x_file():
    """MODL flag bit 2 and LABL coding 2 came with 7.0 (§6, §5): a 6.x file holding them is refused."""
    from pathlib import Path

    vectors = Path(__file__).resolve().parents[1] / "spec" / "vectors"
    for name, chunk_type in (("identity-runs", "MODL"), ("split-labels", "LABL")):
        data = (vectors / f"{name}.bst").read_bytes()
        new = {c.type: c.payload for c in container.iter_chunks(data)}
        assert new["MODL"][1] & 4 if chunk_type == "MODL" else new["LABL"][0] == 2
        chunks = [(c.type, c.payload) for c in container.iter_chunks(make_vectors.as_major(data, 6))][:-1]
        if chunk_type == "MODL":  # the 6.x MODL (f64 step) with the flag set
            new["MODL"] = next(p[:1] + bytes([p[1] | 4]) + p[2:] for t, p in chunks if t == "MODL")
        bad = make_vectors.legacy_assemble([(t, new[t] if t == chunk_type else p) for t, p in chunks])
        with pytest.raises(bstcodec.FormatError):
            bstcodec.decode(bad)
        with pytest.raises(ValueError):
            reference_decoder.decode(bad)


def test_error_names_chunk_and_offset():
    model = CHUNKS[2]
    assert model.type == "MODL"
    with pytest.raises(bstcodec.FormatError) as info:  # unknown model flags, the CRC right
        bstcodec.decode(_rebuild(2, model.payload[:1] + b"\x80" + model.payload[2:]))
    assert info.value.chunk == "MODL"
    assert model.offset <= info.value.offset <= model.offset + 2
    data = bytearray(SAMPLE)
    data[model.offset + 3] ^= 0xFF
    with pytest.raises(bstcodec.IntegrityError) as info:
        bstcodec.decode(bytes(data))
    assert info.value.chunk == container.END
    assert info.value.offset == CHUNKS[-1].offset


@pytest.mark.parametrize("name", ["pca-segments.bst", "identity-runs.bst", "paper-model.bst"])
def test_the_magnitude_bound_holds_and_a_huge_step_is_refused(name):
    """model.magnitude_bound bounds every reconstructed coordinate (so that skipping the
    finiteness pass below FINITE_BOUND is safe); a step that makes the reconstruction overflow
    lifts the bound above it, and the decoder refuses the file."""
    from pathlib import Path

    from bstcodec.format import bitstream
    from bstcodec.model import bilinear as model

    data = (Path(__file__).resolve().parents[1] / "spec" / "vectors" / name).read_bytes()
    coded = bitstream.read(data).coded
    longest = int(coded.segment_lengths.max())
    bound = model.magnitude_bound(coded, longest)
    assert np.abs(model.synthesize_modelled(coded)).max() <= bound < model.FINITE_BOUND
    coded.coef_step, coded.chunk_cache, coded.synthesis = float(np.finfo(np.float32).max), None, None
    assert model.magnitude_bound(coded, longest) < model.FINITE_BOUND  # (7.0: steps are float32)
    bstcodec.decode(bitstream.write(coded))
    # A 6.x file's f64 step can make the reconstruction overflow.
    chunks = [(c.type, c.payload) for c in container.iter_chunks(make_vectors.as_major(data, 6))][:-1]
    huge = struct.pack("<d", np.finfo(np.float64).max)
    chunks = [(t, p[:2] + huge + p[10:] if t == "MODL" else p) for t, p in chunks]
    old = bitstream.read(make_vectors.legacy_assemble(chunks)).coded
    assert model.magnitude_bound(old, longest) >= model.FINITE_BOUND
    with pytest.raises(bstcodec.FormatError, match="not finite"):
        bstcodec.decode(make_vectors.legacy_assemble(chunks))


def test_a_rans_stream_ending_in_a_zero_byte_is_refused():
    """§3 (8.0): a block's rANS bytes leave out only the last word's high zero bytes, so its last byte is
    not 0; both decoders refuse one that is, and read the rest of a word from fewer bytes."""
    from bstcodec.coding import entropy
    from bstcodec.format.binary import ByteReader

    for values_ in ([0], [5, -3, 1000], list(range(-40, 40))):
        w = entropy.SymbolWriter()
        w.add(values_, 40)
        block = w.getvalue()
        n = block[0]  # (under 128 bytes: a one-byte varint)
        assert n % 4 or not n or block[n] != 0
        assert list(entropy.SymbolReader(ByteReader(block)).read(len(values_), 40)) == values_
        assert reference_decoder.SymbolBlock(reference_decoder.Reader(block), 8).read(len(values_), 40) == values_
        padded = bytes([n + 1]) + block[1 : 1 + n] + b"\0" + block[1 + n :]
        with pytest.raises(bstcodec.FormatError, match="zero byte"):
            entropy.SymbolReader(ByteReader(padded))
        with pytest.raises(ValueError):
            reference_decoder.SymbolBlock(reference_decoder.Reader(padded), 8)


def test_basis_scales_giving_a_table_out_of_range_are_refused():
    """§8 (8.0): the basis tables are the scales less 4 times the exponents; one outside 0..95 is refused."""
    from unittest import mock

    from bstcodec.format import bitstream

    data = (make_vectors.OUT / "pca-segments.bst").read_bytes()
    coded = bitstream.read(data).coded

    def bad_heads(s, exps, tables):
        s.add([48, 48], 48)
        s.add(np.diff(exps, prepend=0), 48)
        s.add(np.diff(4 * exps - 1, prepend=0), 48)  # every table -1

    with mock.patch.object(bitstream, "basis_heads", bad_heads):
        shape = bitstream.shape_payload(coded)
    bad = make_vectors._replace(data, "SHAP", shape)
    with pytest.raises(bstcodec.FormatError, match="table index out of range"):
        bstcodec.decode(bad)
    with pytest.raises(ValueError):
        reference_decoder.decode(bad)
