"""The plain-Python rANS decoder (bstcodec/coding/interpreted.py) against the compiled kernels, and
``bstc info`` without numba or scipy (issue 25)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import bstcodec
from bstcodec.apps import info
from bstcodec.coding import entropy, interpreted, kernels
from bstcodec.format import bitstream, container
from bstcodec.format.binary import ByteReader
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE

seeds = st.integers(0, 2**31 - 1)
#: The spec's vectors (spec/vectors/manifest.json).
VECTORS = Path(__file__).resolve().parents[1] / "spec" / "vectors"


def test_constants_agree_with_the_kernels():
    for name in ("PRECISION_BITS", "WORD_BITS", "READ_OK", "READ_BAD_TABLE", "READ_BITS_PAST_END", "READ_TOO_LONG"):
        assert getattr(interpreted, name) == getattr(kernels, name), name
    for status, message in interpreted.READ_ERRORS.items():
        assert kernels.READ_ERRORS[status] == message


def _blocks(rng, n_blocks: int, scale: float) -> tuple[list[bytes], list[list[tuple[np.ndarray, np.ndarray | int]]]]:
    """Blocks of three groups each: one table for all, a table per value, and a wide one (extra bits)."""
    blocks, groups = [], []
    for _ in range(n_blocks):
        n = int(rng.integers(0, 400))
        group = [
            (np.round(rng.laplace(0.0, scale, int(rng.integers(0, 50)))).astype(np.int64), int(rng.integers(0, 64))),
            (np.round(rng.laplace(0.0, scale, n)).astype(np.int64), rng.integers(0, entropy.N_TABLES, n)),
            (np.round(rng.laplace(0.0, 1e5, 7)).astype(np.int64), entropy.FIXED_TABLE),
        ]
        writer = entropy.SymbolWriter()
        for values, tables in group:
            writer.add(values, tables)
        blocks.append(writer.getvalue())
        groups.append(group)
    return blocks, groups


def _read_all(blocks, groups, use_python: bool):
    data = b"".join(blocks)
    offsets = np.cumsum([0] + [len(b) for b in blocks])
    readers = [ByteReader(data[a:b], int(a)) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    out = []
    with entropy.symbol_budget(len(data) + (1 << 20)):
        with entropy.interpreted() if use_python else entropy.compiled():
            reader = entropy.SymbolReader(readers if len(readers) > 1 else readers[0])
        assert (reader._pick(1)[0] is interpreted) is use_python
        for g in range(3):
            counts = np.array([len(group[g][0]) for group in groups])
            tables = [group[g][1] for group in groups]
            tables = np.concatenate(tables) if g == 1 else np.array(tables) if len(set(tables)) > 1 else tables[0]
            if isinstance(tables, np.ndarray) and g != 1:
                tables = np.repeat(tables, counts)
            out.append(reader.read_each(counts, tables))
        reader.finish()
        return out, reader._state.copy(), reader._bits.copy()


@settings(max_examples=40, deadline=None)
@given(seed=seeds, n_blocks=st.integers(1, 4), scale=st.floats(0.05, 3000))
def test_interpreted_reads_what_the_kernels_read(seed, n_blocks, scale):
    """Every value, the final states and bit positions: the same as the compiled decoder's, and what was written."""
    rng = np.random.default_rng(seed)
    blocks, groups = _blocks(rng, n_blocks, scale)
    python = _read_all(blocks, groups, use_python=True)
    compiled = _read_all(blocks, groups, use_python=False)
    for a, b in zip(python[0], compiled[0], strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(python[1], compiled[1])
    np.testing.assert_array_equal(python[2], compiled[2])
    for g in range(3):
        np.testing.assert_array_equal(python[0][g], np.concatenate([group[g][0] for group in groups]))


def test_interpreted_refuses_as_the_kernels_do():
    """A table index out of range, a read too long, extra bits past the end: the same status as the kernel's."""
    writer = entropy.SymbolWriter()
    writer.add(np.array([100000, -3, 0, 7]), entropy.FIXED_TABLE)
    data = writer.getvalue()
    with entropy.symbol_budget(1 << 20):
        reader = entropy.SymbolReader(ByteReader(data))
    words, raw = reader._words, reader._raw
    cases = [
        (4, np.array([0, 1, 2, entropy.N_TABLES + 1], dtype=np.uint8), len(raw) * 8),
        (kernels.MAX_READ, np.array([entropy.FIXED_TABLE], dtype=np.uint8), len(raw) * 8),
        (4, np.array([entropy.FIXED_TABLE], dtype=np.uint8), 3),  # (the extra bits cut short)
    ]
    for count, tables, n_bits in cases:
        statuses = []
        for k, coding in ((interpreted, entropy.interpreted_tables()), (kernels, entropy.coding_tables())):
            state, bits = kernels.initial_state(words), np.array([0, n_bits], dtype=np.int64)
            statuses.append(k.decode_read(words, state, raw, bits, count, tables, coding, np.zeros(4, np.int64)))
        assert statuses[0] == statuses[1] != kernels.READ_OK


@pytest.fixture(scope="module")
def encoded_kinds() -> list[bytes]:
    """Files of every kind info describes: auto and paper models, mask-adaptive runs, copies, several segments."""
    rng = np.random.default_rng(1)
    pts = np.cumsum(rng.normal(0, 3, (900, 6, 3)), axis=0)
    pts[:, 5] = pts[:, 0] + 80.0  # a copy
    pts[100:180, 2] = np.nan  # a gap
    synthetic = bstcodec.Motion(pts, [f"m{i}" for i in range(6)], 100.0)
    out = []
    for motion in (bstcodec.read(SMALL_SAMPLE), bstcodec.read(DEMO_SAMPLE), synthetic):
        for options in ({"rmse": "2mm"}, {"rmse": "1mm", "model": "paper"}, {"rmse": "0.5mm", "segment": 128}):
            out.append(bstcodec.encode(motion, **options))
    return out


def test_info_without_coefficients_says_what_the_full_read_says(encoded_kinds):
    """coefficients=False: the segments' coefficient shapes are those of the decoded coefficients,
    and info's description does not depend on which decoder read the head."""
    for data in encoded_kinds:
        full = bitstream.read(data)
        heads = bitstream.read(data, coefficients=False)
        assert heads.coefficient_shapes == [seg.q.shape for seg in full.coded.segments]
        assert all(seg.q is None for seg in heads.coded.segments)
        for a, b in zip(heads.coded.segments, full.coded.segments, strict=True):
            assert a.length == b.length
            np.testing.assert_array_equal(a.gains, b.gains)
        with entropy.interpreted():
            python = info.summary(data)
        assert python == info.summary(data)


def _modules_loaded_by_cli(args: list[str], watched: set[str]) -> list[str]:
    """Which of ``watched`` a fresh process imports to run ``bstc ARGS`` (its output discarded)."""
    script = (
        "import sys, io, contextlib\n"
        "from bstcodec.apps import cli\n"
        "with contextlib.redirect_stdout(io.StringIO()) as out:\n"
        f"    status = cli.main({args!r})\n"
        "assert status == 0, out.getvalue()\n"
        f"print(sorted({{m.split('.')[0] for m in sys.modules}} & set({sorted(watched)!r})))\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr.decode()
    return json.loads(proc.stdout.decode().splitlines()[-1].replace("'", '"'))  # (the printed list of names)


def test_info_imports_neither_numba_nor_scipy(tmp_path, small_sample):
    """``bstc info`` decodes a file's head in plain Python: numba (and scipy, which numba imports) cost
    a short command most of its time."""
    bst = tmp_path / "s.bst"
    bst.write_bytes(bstcodec.encode(bstcodec.read(small_sample), rmse="2mm"))
    assert _modules_loaded_by_cli(["info", str(bst)], {"numba", "scipy", "h5py", "ezc3d"}) == []


def test_decoding_a_small_file_does_not_import_numba(tmp_path, small_sample):
    """``bstc decode`` of a small recording decodes in plain Python (entropy.INTERPRETED_VALUES): the
    same C3D as the compiled decoder writes, without numba's half second. (scipy comes for the
    stored PCA basis, LAPACK's Householder product; an identity-basis file needs neither.)"""
    bst = tmp_path / "s.bst"
    bst.write_bytes(bstcodec.encode(bstcodec.read(small_sample), rmse="2mm"))
    assert _modules_loaded_by_cli(["decode", str(bst), str(tmp_path / "python.c3d")], {"numba"}) == []
    with entropy.compiled():
        bstcodec.write(bstcodec.decode(bst.read_bytes()), tmp_path / "compiled.c3d")
    assert (tmp_path / "python.c3d").read_bytes() == (tmp_path / "compiled.c3d").read_bytes()


@settings(max_examples=20, deadline=None)
@given(seed=seeds, n_reads=st.integers(0, 6))
def test_interpreted_read_many_is_the_kernels(seed, n_reads):
    """Consecutive reads in one call (a channel block's): the same values and the same final state."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 150, n_reads)
    tables = rng.integers(0, entropy.N_TABLES, n_reads)
    writer = entropy.SymbolWriter()
    for n, t in zip(counts, tables, strict=True):
        writer.add(np.round(rng.laplace(0.0, float(rng.uniform(0.1, 5000)), n)).astype(np.int64), int(t))
    data = writer.getvalue()
    got = []
    for use_python in (True, False):
        with entropy.symbol_budget(len(data) + (1 << 20)):
            if use_python:
                with entropy.interpreted():
                    reader = entropy.SymbolReader(ByteReader(data))
            else:
                reader = entropy.SymbolReader(ByteReader(data))
            got.append(reader.read_many(counts, tables))
            reader.finish()
    np.testing.assert_array_equal(got[0], got[1])


@settings(max_examples=20, deadline=None)
@given(seed=seeds, n_blocks=st.integers(1, 3))
def test_interpreted_bands_read_what_the_kernels_read(seed, n_blocks):
    """A segment's coefficients (read_bands): the same values, states and bit positions either way."""
    rng = np.random.default_rng(seed)
    n_bands, width = int(rng.integers(1, 5)), int(rng.integers(1, 6))
    layouts, blocks = [], []
    for _ in range(n_blocks):
        rows = np.concatenate([[0], np.cumsum(rng.integers(0, 30, n_bands))])
        tables = rng.integers(0, entropy.N_TABLES, (n_bands, width))
        per_value = np.repeat(tables, np.diff(rows), axis=0).ravel()
        values = np.where(rng.random(per_value.size) < 0.7, 0, rng.integers(-300, 300, per_value.size))
        writer = entropy.SymbolWriter()
        writer.add(values, per_value)
        layouts.append((rows, tables, values))
        blocks.append(writer.getvalue())
    data = b"".join(blocks)
    offsets = np.cumsum([0] + [len(b) for b in blocks])
    results = []
    for decoder in (entropy.interpreted, entropy.compiled):
        readers = [ByteReader(data[a:b], int(a)) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
        with entropy.symbol_budget(len(data) + (1 << 20)), decoder():
            reader = entropy.SymbolReader(readers if n_blocks > 1 else readers[0])
            got = reader.read_bands(np.stack([r for r, _, _ in layouts]), np.stack([t for _, t, _ in layouts]))
            reader.finish()
        results.append((got, reader._state.copy(), reader._bits.copy()))
    for a, b in zip(*results, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(results[0][0], np.concatenate([v for _, _, v in layouts]))


def _decoded_or_error(data: bytes, decoder) -> tuple:
    """(points with NaN as a fixed pattern, analogs) of a decode with ``decoder``, or the refusal's message."""
    try:
        with decoder():
            motion = bstcodec.decode(data)
    except bstcodec.FormatError as exc:
        return ("refused", str(exc))
    analogs = None if motion.extras is None or motion.extras.analogs is None else motion.extras.analogs.tobytes()
    return (np.nan_to_num(motion.points, nan=-1e300).tobytes(), analogs)


@pytest.fixture(scope="module")
def vectors() -> list[bytes]:
    """The spec's valid vectors: every chunk kind and coding the decoders read."""
    manifest = json.loads((VECTORS / "manifest.json").read_text())
    return [(VECTORS / e["file"]).read_bytes() for e in manifest if e["valid"]]


@settings(max_examples=60, deadline=None)
@given(data=st.data())
def test_damaged_files_decode_or_are_refused_the_same_by_both_decoders(vectors, data):
    """A payload byte changed (its CRC recomputed): plain Python and the kernels decode the same
    values or refuse with the same message (a process decodes in either, chosen read by read)."""
    original = data.draw(st.sampled_from(vectors))
    chunks = [(c.type, bytearray(c.payload)) for c in container.iter_chunks(original)][:-1]
    index = data.draw(st.integers(0, len(chunks) - 1))
    payload = chunks[index][1]
    if payload:
        payload[data.draw(st.integers(0, len(payload) - 1))] = data.draw(st.integers(0, 255))
    damaged = container.assemble([(t, bytes(p)) for t, p in chunks])
    assert _decoded_or_error(damaged, entropy.interpreted) == _decoded_or_error(damaged, entropy.compiled)
