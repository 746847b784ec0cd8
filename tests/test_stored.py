"""The stored file (FILE, spec §19): a lossless encode of a C3D too short for the model to pay is the
C3D itself, LZMA2-coded, no larger than xz -9e of it; it decodes to the source byte for byte."""

from __future__ import annotations

import lzma
import struct
import subprocess
import sys
import warnings

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from bstcodec import FormatError, Motion, codec
from bstcodec.apps import info
from bstcodec.extras import Extras
from bstcodec.format import container, stored
from bstcodec.format.bitstream import head_payload, read_head
from bstcodec.format.values import FORMAT_MAJOR, LETTER_MAJOR, SMALL_MAJOR
from bstcodec.io import c3d
from tools import make_vectors

from . import reference_decoder
from .conftest import SHARED_MOCAP

#: xz -9e, the general coder a stored file must not lose to.
XZ_PRESET = 9 | lzma.PRESET_EXTREME


def _tiny_c3d(tmp_path, frames: int = 2, markers: int = 20, analogs: bool = True) -> tuple[Motion, bytes]:
    """A C3D of a few frames (with analog channels) and the recording read from it."""
    rng = np.random.default_rng(frames * 100 + markers)
    points = rng.normal(0, 300, (frames, markers, 3)).astype(np.float32).astype(np.float64)
    channels = rng.normal(0, 1, (4, 5 * frames)).astype(np.float32).astype(np.float64)
    extras = Extras(analogs=channels) if analogs else None
    path = tmp_path / "tiny.c3d"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c3d.write_c3d(Motion(points, [f"m{i}" for i in range(markers)], 200.0, extras=extras), path)
        return c3d.read_c3d(path), path.read_bytes()


def test_a_two_frame_c3d_is_stored_and_comes_back_byte_for_byte(tmp_path):
    motion, source = _tiny_c3d(tmp_path)
    data = codec.encode(motion, lossless=True)
    assert stored.is_stored(data)
    modelled = codec.encode(motion, lossless=True, store_source=False)
    assert not stored.is_stored(modelled) and len(data) < len(modelled)
    decoded = codec.decode(data)
    np.testing.assert_array_equal(decoded.points, motion.points)
    assert decoded.labels == motion.labels and decoded.rate == motion.rate
    np.testing.assert_array_equal(decoded.extras.analogs, motion.extras.analogs)
    c3d.write_c3d(decoded, tmp_path / "out.c3d")
    assert (tmp_path / "out.c3d").read_bytes() == source
    summary = info.summary(data)
    assert summary["model"] == "stored" and summary["source_c3d"] == "byte for byte"
    assert summary["source_bytes"] == len(source) and summary["frames"] == 2
    assert "the source file itself" in info.render(summary, "x.bst")


def test_the_reference_decoder_reads_a_stored_file(tmp_path):
    motion, source = _tiny_c3d(tmp_path)
    out = reference_decoder.decode(codec.encode(motion, lossless=True))
    assert out["stored_source"] == source
    np.testing.assert_allclose(out["points"], motion.points, rtol=0, atol=1e-9)
    assert out["labels"] == motion.labels


def test_a_frame_range_of_a_stored_file(tmp_path):
    motion, _ = _tiny_c3d(tmp_path, frames=3)
    data = codec.encode(motion, lossless=True)
    assert stored.is_stored(data)
    part = codec.decode(data, frames=slice(1, 3))
    np.testing.assert_array_equal(part.points, motion.points[1:3])
    assert part.first_frame == motion.first_frame + 1 and part.extras.layout is None
    np.testing.assert_array_equal(part.extras.analogs, motion.extras.analogs[:, 5:15])


def test_lossy_and_long_recordings_are_not_stored(tmp_path, small_sample):
    motion, _ = _tiny_c3d(tmp_path)
    assert not stored.is_stored(codec.encode(motion, rmse=2.0))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sample = c3d.read_c3d(small_sample)
    assert not stored.is_stored(codec.encode(sample, lossless=True))  # (the model pays on 29 frames)


@pytest.mark.skipif(not (SHARED_MOCAP / "formats" / "FP_Type3.c3d").is_file(), reason="../shared is absent")
def test_fp_type3_is_no_larger_than_xz(tmp_path):
    path = SHARED_MOCAP / "formats" / "FP_Type3.c3d"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        data = codec.encode(c3d.read_c3d(path), lossless=True)
    assert stored.is_stored(data)
    assert len(data) <= len(lzma.compress(path.read_bytes(), preset=XZ_PRESET))


@given(st.binary(max_size=600), st.integers(0, 300), st.sampled_from(stored.PLANE_WORD_BYTES), st.integers(0, 150))
def test_every_filter_gives_the_bytes_back(source, prefix, word, n_words):
    fits = n_words and prefix + word * n_words <= len(source)
    for kind in (stored.FILTER_NONE, stored.FILTER_PLANES) if fits else (stored.FILTER_NONE,):
        chunk = stored.payload(source, prefix, word, n_words, (kind,))
        assert chunk[0] == kind
        assert stored.read(container.Chunk(stored.STORED, chunk, 0)) == source


# --------------------------------------------------------------------------- damaged and hostile stored files


def _file(tmp_path) -> bytes:
    motion, _ = _tiny_c3d(tmp_path)
    data = codec.encode(motion, lossless=True)
    assert stored.is_stored(data)
    return data


def _chunks(data: bytes) -> list[tuple[str, bytes]]:
    return [(c.type, c.payload) for c in container.iter_chunks(data)][:-1]


def _with_head(data: bytes, **changes) -> bytes:
    chunks = _chunks(data)
    header = read_head(container.Chunk("HEAD", chunks[0][1], 0))
    for name, value in changes.items():
        setattr(header, name, value)
    return container.assemble([("HEAD", head_payload(header))] + chunks[1:])


def _with_major(data: bytes, major: int) -> bytes:
    """``data`` declaring ``major``, framed as that major frames its chunks."""
    chunks = _chunks(data)
    if major >= LETTER_MAJOR:
        return container.assemble([("HEAD", bytes([major]) + chunks[0][1][1:])] + chunks[1:])
    assemble = make_vectors.names_assemble if major >= SMALL_MAJOR else make_vectors.legacy_assemble
    header = read_head(next(container.iter_chunks(data)))
    return assemble([("HEAD", make_vectors.head_of_major(header, major))] + chunks[1:])


def _with_file(data: bytes, payload: bytes) -> bytes:
    chunks = _chunks(data)
    return container.assemble([chunks[0], ("FILE", payload)] + chunks[2:])


def _packed(blob: bytes) -> bytes:
    return bytes([0]) + bytes([len(blob)]) + bytes([len(blob)]) + blob  # (stored method, sizes < 128)


@pytest.mark.parametrize(
    "damage",
    [
        lambda d: _with_head(d, n_frames=3),
        lambda d: _with_head(d, rate=100.0),
        lambda d: _with_head(d, units="m"),
        lambda d: _with_file(d, b"\x00" + _packed(b"not a C3D file at all")),
        lambda d: _with_file(d, b"\x02" + _packed(b"abc")),
        lambda d: _with_file(d, b"\x01\x00\x04\x40" + _packed(b"abc")),
        lambda d: _with_file(d, b"\x01\x00\x03\x01" + _packed(b"abcd")),
        lambda d: _with_file(d, _chunks(d)[1][1] + b"\x00"),
        lambda d: container.assemble(_chunks(d) + [("LABL", b"\x00")]),
        lambda d: _with_major(d, stored.STORED_MAJOR - 1),
    ],
    ids=["frames", "rate", "units", "not-c3d", "filter", "planes-past-end", "word-size", "trailing", "labl", "5.0"],
)
def test_a_damaged_stored_file_is_refused(tmp_path, damage):
    data = _file(tmp_path)
    bad = damage(data)
    with pytest.raises(FormatError):
        codec.decode(bad)
    with pytest.raises(ValueError):
        reference_decoder.decode(bad)


def test_a_stored_file_cut_short_or_flipped_is_refused(tmp_path):
    data = _file(tmp_path)
    for bad in (data[:-3], data[: len(data) // 2], data[:40] + bytes([data[40] ^ 1]) + data[41:]):
        with pytest.raises(FormatError):
            codec.decode(bad)


def test_a_file_chunk_in_a_model_file_is_refused(tmp_path):
    motion, source = _tiny_c3d(tmp_path)
    modelled = codec.encode(motion, lossless=True, store_source=False)
    chunks = _chunks(modelled)
    bad = container.assemble(chunks + [("FILE", stored.payload(source, 0, 4, 0))])
    with pytest.raises(FormatError):
        codec.decode(bad)


def test_the_head_major_is_the_format_major(tmp_path):
    data = _file(tmp_path)
    (major,) = struct.unpack_from("<H", next(container.iter_chunks(data)).payload)
    assert major == FORMAT_MAJOR


def test_the_cli_round_trip_of_a_stored_file(tmp_path):
    _tiny_c3d(tmp_path)
    src, bst, out = tmp_path / "tiny.c3d", tmp_path / "t.bst", tmp_path / "back.c3d"
    bstc = [sys.executable, "-m", "bstcodec"]
    subprocess.run([*bstc, "encode", "--lossless", str(src), str(bst)], check=True)
    subprocess.run([*bstc, "decode", str(bst), str(out)], check=True)
    assert out.read_bytes() == src.read_bytes()
    shown = subprocess.run([*bstc, "info", str(bst)], check=True, capture_output=True, text=True).stdout
    assert "FILE" in shown and "byte for byte" in shown
    assert subprocess.run([*bstc, "verify", str(bst)], capture_output=True).returncode == 0
