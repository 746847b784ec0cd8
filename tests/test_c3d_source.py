"""Every shared C3D back byte for byte after --lossless, and with only its points' coordinate words
changed after --rmse 2mm (issue 27): DEC, MIPS, integer and float, a file cut short, any tail."""

from __future__ import annotations

import contextlib
import warnings

import numpy as np
import pytest

from bstcodec import codec
from bstcodec.apps import info
from bstcodec.io import c3d, c3draw
from bstcodec.motion import rmse_3d

from .conftest import shared_recordings

RECORDINGS = [p for p in shared_recordings() + shared_recordings("formats")]
#: Read by the reader (the others, e.g. a file without points, are refused before any layout).
READABLE = []
for _path in RECORDINGS:
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            c3d.read_c3d(_path)
        READABLE.append(_path)
    except Exception:  # noqa: BLE001 - the reader's refusals are tested elsewhere
        pass


def _round_trip(path, tmp_path, **options) -> tuple[bytes, bytes, bytes]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = c3d.read_c3d(path)
        data = codec.encode(motion, **options)
        out = tmp_path / "out.c3d"
        c3d.write_c3d(codec.decode(data), out)
    return path.read_bytes(), out.read_bytes(), data


def _point_coordinate_bytes(source: bytes) -> np.ndarray:
    """Mask of the bytes of the x, y, z words of the points in a C3D's data section."""
    raw = c3draw.parse(source)
    mask = np.zeros(len(source), dtype=bool)
    words = np.zeros((raw.n_frames, raw.frame_words), dtype=bool)
    words[:, : 4 * raw.n_points].reshape(raw.n_frames, raw.n_points, 4)[..., :3] = True
    mask[raw.data_offset : raw.data_end] = np.repeat(words.ravel(), raw.word_bytes)
    return mask


@pytest.mark.skipif(not READABLE, reason="../shared/data/mocap is not available on this machine")
@pytest.mark.parametrize("path", READABLE, ids=lambda p: p.name)
def test_lossless_gives_the_source_back_byte_for_byte(path, tmp_path):
    source, out, data = _round_trip(path, tmp_path, lossless=True)
    assert out == source
    assert info.summary(data)["source_c3d"] == "byte for byte"


@pytest.mark.skipif(not READABLE, reason="../shared/data/mocap is not available on this machine")
@pytest.mark.parametrize("path", READABLE, ids=lambda p: p.name)
def test_lossy_changes_only_the_points_coordinate_words(path, tmp_path):
    source, out, data = _round_trip(path, tmp_path, rmse=2)
    assert len(out) == len(source)
    a, b = np.frombuffer(source, dtype=np.uint8), np.frombuffer(out, dtype=np.uint8)
    changed = a != b
    assert not (changed & ~_point_coordinate_bytes(source)).any()
    assert info.summary(data)["source_c3d"] == "layout"
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        original, written = c3d.read_c3d(path), c3d.read_c3d(tmp_path / "out.c3d")
    assert rmse_3d(original.points, written.points) <= 2.0  # checked on what the C3D stores
    assert written.extras.layout.integer == original.extras.layout.integer
    assert written.extras.layout.processor == original.extras.layout.processor


@pytest.mark.skipif(not READABLE, reason="../shared/data/mocap is not available on this machine")
@pytest.mark.parametrize(
    "path", [p for p in READABLE if c3draw.parse(p.read_bytes()).processor == 84], ids=lambda p: p.name
)
def test_the_c3d_package_reads_the_lossy_file_as_the_source_besides_coordinates(path, tmp_path):
    import c3d as c3dpkg

    source, out, _ = _round_trip(path, tmp_path, rmse=2)

    def frames(blob: bytes):
        import io

        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            reader = c3dpkg.Reader(io.BytesIO(blob))
            return [(p[:, 3:].copy(), a.copy()) for _, p, a in reader.read_frames()]

    try:
        theirs = frames(source)
    except AssertionError as exc:  # (the c3d package cannot read e.g. a scalar ANALOG:SCALE of the source)
        pytest.skip(f"the c3d package cannot read the source: {exc}")
    for (p1, a1), (p2, a2) in zip(theirs, frames(out), strict=True):
        assert np.array_equal(p1, p2) and np.array_equal(a1, a2, equal_nan=True)


def test_the_bundled_truncated_optotrak_file_comes_back_byte_for_byte(small_sample, tmp_path):
    """Without ../shared too: the bundled file cut short in its data."""
    source, out, data = _round_trip(small_sample, tmp_path, lossless=True)
    assert out == source


def test_the_reference_decoder_reads_the_layout_chunk(small_sample, tmp_path):
    from bstcodec.io import c3dlayout

    from . import reference_decoder

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = c3d.read_c3d(small_sample)
    data = codec.encode(motion, lossless=True)
    got = reference_decoder.decode(data)["source_layout"]
    layout = motion.extras.layout
    assert got["prefix"] == layout.prefix and got["tail"] == layout.tail
    assert np.array_equal(got["fields"], c3dlayout.fourth_fields(layout)[0])
    assert got["flags"] & 1 and got["processor"] == layout.processor


def test_damaged_layout_chunks_are_refused_with_a_format_error(small_sample):
    from bstcodec.errors import BstError
    from bstcodec.format import container

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = c3d.read_c3d(small_sample)
    data = codec.encode(motion, rmse=2)
    chunks = [(c.type, bytes(c.payload)) for c in container.iter_chunks(data) if c.type != container.END]
    index = next(i for i, (t, _) in enumerate(chunks) if t == "CLAY")
    payload = chunks[index][1]
    rng = np.random.default_rng(27)
    for trial in range(60):
        damaged = bytearray(payload)
        if trial % 3 == 0:
            damaged = damaged[: rng.integers(0, len(damaged))]
        else:
            for at in rng.integers(0, len(damaged), size=1 + trial % 4):
                damaged[at] = rng.integers(0, 256)
        blob = container.assemble([*chunks[:index], ("CLAY", bytes(damaged)), *chunks[index + 1 :]])
        with contextlib.suppress(BstError):  # (any other exception, a crash or a hang fails the test)
            codec.decode(blob)


def test_an_edited_recording_is_not_written_from_its_stale_layout(small_sample, tmp_path):
    """Labels changed after reading: neither the encoder (no CLAY) nor the writer uses the old bytes."""
    from bstcodec.format import container

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = c3d.read_c3d(small_sample)
        motion.labels = [f"X{i}" for i in range(motion.n_markers)]
        data = codec.encode(motion, lossless=True)
        assert "CLAY" not in {c.type for c in container.iter_chunks(data)}
        assert info.summary(data)["source_c3d"] == "none"
        c3d.write_c3d(codec.decode(data), tmp_path / "out.c3d")
        assert c3d.read_c3d(tmp_path / "out.c3d").labels == motion.labels


def test_a_lossy_layout_stores_no_coordinates_of_missing_samples(demo_sample, tmp_path):
    """Hidden mode 2 (spec §18): the bundled recording's 9,380 missing-sample words are not kept at
    2 mm (they were 6.7 kB); they read back missing, and the reference decoder reads the mode."""
    from . import reference_decoder

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = c3d.read_c3d(demo_sample)
        data = codec.encode(motion, rmse=2)
        c3d.write_c3d(codec.decode(data), tmp_path / "out.c3d")
        written = c3d.read_c3d(tmp_path / "out.c3d")
    assert reference_decoder.decode(data)["source_layout"]["hidden_mode"] == 2
    assert np.array_equal(written.valid(), motion.valid()) and not motion.valid().all()
    assert info.summary(data)["source_c3d"] == "layout"
