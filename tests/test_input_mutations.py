"""Damaged recordings in every input format: read, or refused with a BstError; never a crash, a hang or gigabytes.

A small sample of what ``tools/fuzz/input_mutations.py`` runs thousands of
times, then the cases it found, each built by hand: ezc3d looping forever on a
C3D cut inside its parameter section or with a damaged dimension count, and
reading zeros or NaN for one cut elsewhere in it; C3D and text files cut in
their data read as shorter recordings without a word; h5py, zipfile, zlib and
Python's tokenizer raising their own exceptions; array headers making numpy
and h5py allocate what they claim.
"""

from __future__ import annotations

import io
import struct
import time
import warnings
import zipfile

import h5py
import numpy as np
import pytest

import bstcodec
from bstcodec import InputError, TruncatedInputWarning
from bstcodec.io import c3dcheck
from bstcodec.io.c3ddata import POINT_VALUES
from bstcodec.io.c3dheader import (
    BLOCK_BYTES,
    H_DATA_START,
    PARAMETER_BLOCK,
    PROCESSOR_INTEL,
    SECTION_HEADER_BYTES,
    SIGNATURE,
)
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE
from tools.fuzz import input_mutations

#: Mutants per format and kind in the sampled run.
PER_KIND = 1
SEED = 20261224


@pytest.fixture(scope="module")
def bases(tmp_path_factory) -> dict[str, bytes]:
    return input_mutations.base_files(tmp_path_factory.mktemp("bases"))


def test_sampled_mutants_are_read_or_refused():
    count = PER_KIND * len(input_mutations.SUFFIXES) * len(input_mutations.KINDS)
    results = input_mutations.run(count, SEED)
    assert len(results) == count
    assert {(r.suffix, r.kind) for r in results} == {
        (s, k) for s in input_mutations.SUFFIXES for k in input_mutations.KINDS
    }
    assert not [r for r in results if r.problem], input_mutations.summary(results)


def test_the_isolated_reader_reports_a_hang_and_a_crash(tmp_path, monkeypatch):
    path = tmp_path / "x.npy"
    path.write_bytes(b"")
    monkeypatch.setattr(input_mutations, "CALL_TIMEOUT_S", 0.5)
    monkeypatch.setattr(input_mutations, "read_outcome", lambda p: time.sleep(5))
    assert input_mutations.isolated_outcome(path) == input_mutations.OUTCOME_TIMEOUT
    monkeypatch.setattr(input_mutations, "read_outcome", lambda p: 1 / 0)
    assert input_mutations.isolated_outcome(path).startswith("crashed")


# --------------------------------------------------------------------------- C3D


def _c3d(bases, tmp_path, edit) -> object:
    data = bytearray(bases[".c3d"])
    edit(data)
    path = tmp_path / "damaged.c3d"
    path.write_bytes(bytes(data))
    return path


def _section(data: bytearray) -> int:
    """Offset of the parameter section."""
    return (data[0] - 1) * BLOCK_BYTES


def _data_start(data: bytes) -> int:
    """Offset of the data section (header word 9, a 1-based block number)."""
    return (struct.unpack_from("<H", data, H_DATA_START)[0] - 1) * BLOCK_BYTES


@pytest.mark.parametrize("into", [SECTION_HEADER_BYTES, 80, 300, BLOCK_BYTES - 1])
def test_c3d_cut_inside_its_parameter_section(bases, tmp_path, into):
    # ezc3d looped forever on some of these cuts and read zeros, ones or NaN for others
    path = _c3d(bases, tmp_path, lambda d: d.__delitem__(slice(_section(d) + into, None)))
    assert input_mutations.isolated_outcome(path) == input_mutations.OUTCOME_REFUSED
    with pytest.raises(InputError, match="ends inside its parameter section"):
        bstcodec.read(path)


def _record(data: bytearray, group: str, name: str) -> int:
    """Offset of the parameter record ``group:name`` (the base file's groups come before their parameters)."""
    at, ids = _section(data) + SECTION_HEADER_BYTES, {}
    while True:
        length, owner = struct.unpack_from("<bb", data, at)
        found = bytes(data[at + 2 : at + 2 + abs(length)]).decode()
        if owner < 0:
            ids[found] = -owner
        elif found == name and owner == ids.get(group):
            return at
        at += 2 + abs(length) + struct.unpack_from("<H", data, at + 2 + abs(length))[0]


def _dimensions(group: str, name: str, dims: bytes):
    """An edit giving parameter ``group:name`` the dimension count and dimensions ``dims``."""

    def edit(data: bytearray) -> None:
        count = _record(data, group, name) + 2 + len(name) + 2 + 1  # past the name, the link and the type
        data[count : count + len(dims)] = dims

    return edit


def _negative_description(group: str, name: str):
    """An edit making the description length of ``group:name`` -1."""

    def edit(data: bytearray) -> None:
        described = _record(data, group, name) + 2 + len(name) + 2
        kind, n_dims = struct.unpack_from("<bB", data, described)
        values = abs(kind) * int(np.prod(list(data[described + 2 : described + 2 + n_dims])))
        data[described + 2 + n_dims + values] = 0xFF

    return edit


#: Hand-built damage that ezc3d could not survive: case -> (edit, the refusal); what ezc3d did beside each.
C3D_DAMAGE = {
    "values-past-the-section": (
        _dimensions("POINT", "USED", bytes([4, 200, 200, 200, 200])),
        "4 dimensions overrun",
    ),  # ezc3d reads as many values as the dimensions multiply to: 200**4
    "zero-after-large-dimensions": (
        _dimensions("POINT", "USED", bytes([5, 200, 200, 200, 200, 0])),
        "5 dimensions overrun",
    ),  # ezc3d looped over 200**4 before the zero one
    "text-empty-length-then-dimensions": (
        _dimensions("POINT", "DESCRIPTIONS", bytes([5, 0, 200, 200, 200, 200])),
        "'DESCRIPTIONS': its 5 dimensions overrun",
    ),  # SIGSEGV: 200**4 strings of no character
    "text-with-no-dimension": (
        _dimensions("ANALOG", "UNITS", bytes([0])),
        "'UNITS' is text with no dimension",
    ),  # SIGSEGV: the first dimension of none
    "empty-first-value": (
        _dimensions("ANALOG", "USED", bytes([3])),
        "ANALOG:USED has no value",
    ),  # SIGSEGV: dimensions 1, 0, 0 leave no value to take the first of
    "negative-description-length": (
        _negative_description("ANALOG", "RATE"),
        "'RATE' has a negative description length",
    ),  # SIGSEGV: read as 4 GiB
}


@pytest.mark.parametrize("case", list(C3D_DAMAGE))
def test_c3d_damage_refused_before_ezc3d_reads_it(bases, tmp_path, case):
    edit, refusal = C3D_DAMAGE[case]
    path = _c3d(bases, tmp_path, edit)
    # in a child first: without the check the read hangs or kills its process
    assert input_mutations.isolated_outcome(path) == input_mutations.OUTCOME_REFUSED
    with pytest.raises(InputError, match=refusal):
        bstcodec.read(path)


def _section_file(tmp_path, processor: int, kind: int, value: bytes):
    """A C3D header and a parameter section holding only POINT:FRAMES of ``kind`` and ``value``."""
    header = bytearray(BLOCK_BYTES)
    header[0:2] = bytes([PARAMETER_BLOCK, SIGNATURE])
    group = bytes([len("POINT"), 0xFF]) + b"POINT" + struct.pack("<H", 3) + b"\x00"
    parameter = bytes([len("FRAMES"), 1]) + b"FRAMES" + struct.pack("<Hb", 4 + len(value), kind)
    parameter += b"\x00" + value + b"\x00"  # scalar (no dimension), the value, no description
    section = bytes([1, SIGNATURE, 1, processor]) + group + parameter + b"\x00"
    path = tmp_path / "frames.c3d"
    path.write_bytes(bytes(header) + section.ljust(BLOCK_BYTES, b"\x00"))
    return path


def test_declared_frames_as_int_intel_float_and_dec_float(tmp_path):
    # -1 as an int says 'more than 65535' (the count is then elsewhere): unknown, no truncation warning
    intel = struct.pack("<f", 70000.0)
    dec = struct.pack("<f", 70000.0 * c3dcheck.DEC_FLOAT_FACTOR)
    dec = dec[2:] + dec[:2]  # DEC: the high word first, four times the value
    assert c3dcheck.declared_frames(_section_file(tmp_path, PROCESSOR_INTEL, 2, struct.pack("<H", 65534))) == 65534
    assert c3dcheck.declared_frames(_section_file(tmp_path, PROCESSOR_INTEL, 2, struct.pack("<h", -1))) is None
    assert c3dcheck.declared_frames(_section_file(tmp_path, PROCESSOR_INTEL, 4, intel)) == 70000
    assert c3dcheck.declared_frames(_section_file(tmp_path, c3dcheck.PROCESSOR_DEC, 4, dec)) == 70000
    assert c3dcheck.declared_frames(_section_file(tmp_path, PROCESSOR_INTEL + 2, 2, b"\x01\x00")) is None  # MIPS


def test_c3d_cut_in_its_data_is_read_with_a_warning(bases, tmp_path):
    whole = bstcodec.read(_c3d(bases, tmp_path, lambda d: None))
    frame_bytes = POINT_VALUES * whole.n_markers * np.dtype("<f4").itemsize  # the base is a float C3D
    cut_at = _data_start(bases[".c3d"]) + 2 * frame_bytes + 5
    path = _c3d(bases, tmp_path, lambda d: d.__delitem__(slice(cut_at, None)))
    with pytest.warns(TruncatedInputWarning, match=f"declares {whole.n_frames} frames, the file holds 2"):
        cut = bstcodec.read(path)
    np.testing.assert_array_equal(cut.points, whole.points[:2])


def test_c3d_cut_before_any_frame(bases, tmp_path):
    cut_at = _data_start(bases[".c3d"]) + 3
    path = _c3d(bases, tmp_path, lambda d: d.__delitem__(slice(cut_at, None)))
    with pytest.raises(InputError, match="no frames .truncated: POINT:FRAMES declares 6"):
        bstcodec.read(path)


def test_bundled_samples_and_their_declared_frames():
    with pytest.warns(TruncatedInputWarning, match="declares 1149 frames, the file holds 29"):
        assert bstcodec.read(SMALL_SAMPLE).n_frames == 29
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert bstcodec.read(DEMO_SAMPLE).n_frames == 3361


# --------------------------------------------------------------------------- text


@pytest.mark.parametrize("suffix", [".trc", ".csv"])
def test_text_cut_inside_its_last_row(bases, tmp_path, suffix):
    text = bases[suffix]
    last = text.rstrip(b"\t\n").rindex(b"\n") + 1
    cut = text[: last + (len(text) - last) // 2]  # half the last row: a short row, no line end
    path = tmp_path / f"cut{suffix}"
    path.write_bytes(cut)
    with pytest.raises(InputError, match="truncated: its last row has"):
        bstcodec.read(path)
    path.write_bytes(text.rstrip(b"\t\n")[:-3])  # a full row with its last value cut
    with pytest.warns(TruncatedInputWarning, match="no line end after the last row"):
        bstcodec.read(path)


def test_csv_cut_at_a_line_end(bases, tmp_path):
    text = bases[".csv"]
    path = tmp_path / "cut.csv"
    path.write_bytes(text[: text.rstrip(b"\n").rindex(b"\n") + 1])
    with pytest.raises(InputError, match="5 data rows but the comment line says frames=6"):
        bstcodec.read(path)


# --------------------------------------------------------------------------- arrays


def _npy_header(shape: tuple[int, ...]) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(buffer, {"descr": "<f8", "fortran_order": False, "shape": shape})
    return buffer.getvalue()


#: A zip local header: its fixed part, and where the name and extra-field lengths are in it.
LOCAL_HEADER_BYTES, LOCAL_NAME_LENGTH = 30, 26
#: Signature of a zip central-directory entry, and where its general-purpose flags are.
CENTRAL_SIGNATURE, CENTRAL_FLAGS = b"PK\x01\x02", 8

#: A claim of 960 GB in a file of about a kilobyte: numpy and h5py allocate what is claimed before
#: reading (so large that the allocation fails at once rather than exhausting the machine).
HUGE = (40_000_000_000, 1, 3)


def test_npy_header_claiming_gigabytes(tmp_path):
    path = tmp_path / "huge.npy"
    path.write_bytes(_npy_header(HUGE) + bytes(1000))
    with pytest.raises(InputError, match="claims 960000000000 bytes, implausible"):
        bstcodec.read(path, rate=100)


def test_npz_member_claiming_gigabytes(tmp_path):
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w", zipfile.ZIP_DEFLATED) as archive:
        archive.writestr("points.npy", _npy_header(HUGE) + bytes(1000))
    with pytest.raises(InputError, match="implausible"):
        bstcodec.read(path, rate=100)


def test_hdf5_dataset_claiming_gigabytes(tmp_path):
    # a chunked dataset with no chunk written: 1.4 KB that h5py reads as 960 GB of fill values
    path = tmp_path / "huge.h5"
    with h5py.File(path, "w") as h5:
        h5.create_dataset("points", shape=HUGE, dtype="f8", chunks=(1000, 1, 3), compression="gzip")
    with pytest.raises(InputError, match="implausible"):
        bstcodec.read(path, rate=100)


def test_npy_header_that_python_cannot_tokenize(bases, tmp_path):
    data = bases[".npy"].replace(b"), }", b"   }", 1)  # the shape tuple left open
    assert data != bases[".npy"]
    path = tmp_path / "x.npy"
    path.write_bytes(data)
    with pytest.raises(InputError, match="not a readable NumPy file"):
        bstcodec.read(path, rate=100)


def test_npz_with_a_damaged_deflate_stream(bases, tmp_path):
    data = bytearray(bases[".npz"])
    with zipfile.ZipFile(io.BytesIO(bases[".npz"])) as archive:
        info = archive.getinfo("points.npy")
    name_length, extra_length = struct.unpack_from("<HH", data, info.header_offset + LOCAL_NAME_LENGTH)
    start = info.header_offset + LOCAL_HEADER_BYTES + name_length + extra_length
    middle = start + info.compress_size // 2
    data[middle : middle + 8] = b"\xff" * 8  # invalid deflate codes: zlib.error, or a CRC mismatch
    path = tmp_path / "x.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError):
        bstcodec.read(path)


def test_npz_with_an_unsupported_zip_feature(bases, tmp_path):
    data = bytearray(bases[".npz"])
    entry = data.index(CENTRAL_SIGNATURE)
    data[entry + CENTRAL_FLAGS] |= 1 << 5  # "compressed patched data": zipfile raises NotImplementedError
    path = tmp_path / "x.npz"
    path.write_bytes(bytes(data))
    with pytest.raises(InputError):
        bstcodec.read(path)


def test_hdf5_single_byte_damage(bases, tmp_path):
    # h5py raises RuntimeError and KeyError for some of these (damaged heaps and object headers)
    path = tmp_path / "x.h5"
    raw = {}
    for at in range(0, input_mutations.HEADER_BYTES):
        data = bytearray(bases[".h5"])
        data[at] ^= 0xFF
        path.write_bytes(bytes(data))
        assert input_mutations.read_outcome(path) in ("read", "refused"), at
        try:
            with h5py.File(path, "r") as h5:
                "points" in h5 and h5["points"][()]
        except Exception as exc:  # noqa: BLE001 - which exceptions h5py raises is the point
            raw[type(exc).__name__] = at
    assert {"RuntimeError", "KeyError"} & set(raw), raw
