"""Round trips and error handling of the non-C3D formats (TRC, CSV, NPY, NPZ, HDF5)."""

from __future__ import annotations

import contextlib
import dataclasses
import re
import zipfile
from pathlib import Path

import h5py
import numpy as np
import pytest

import bstcodec
from bstcodec.apps.cli import main
from bstcodec.errors import DataLossWarning, InputError, OutputError, UsageError
from bstcodec.io import read, split_dataset_path, trc, write
from bstcodec.io.samples import SMALL_SAMPLE
from bstcodec.motion import Motion

#: A rate that is not a short decimal, to check it is written exactly.
ODD_RATE = 69.99261474609375
FIRST_FRAME = 7
#: Relative tolerance of a text round trip through a unit other than mm (division, 17 digits, product).
TEXT_RTOL = 1e-15
LABELS = ["LASI", "", "LASI", "R KNE", ""]


@dataclasses.dataclass(frozen=True)
class Spec:
    """What a format holds."""

    suffix: str
    labels: bool
    rate: bool
    first_frame: bool
    units: bool
    text: bool
    warns: bool


FORMATS = [
    Spec(".trc", labels=False, rate=True, first_frame=True, units=True, text=True, warns=True),
    Spec(".csv", labels=True, rate=True, first_frame=True, units=True, text=True, warns=False),
    Spec(".npy", labels=False, rate=False, first_frame=False, units=False, text=False, warns=True),
    Spec(".npz", labels=True, rate=True, first_frame=True, units=True, text=False, warns=False),
    Spec(".h5", labels=True, rate=True, first_frame=True, units=True, text=False, warns=False),
]
SPEC_IDS = [spec.suffix for spec in FORMATS]


def make_motion(units: str = "mm", labels: list[str] | None = None, frames: int = 12) -> Motion:
    """A recording with gaps (whole samples, a whole marker, the last field of a row)."""
    labels = LABELS if labels is None else labels
    rng = np.random.default_rng(1)
    points = rng.normal(scale=400.0, size=(frames, len(labels), 3))
    n = len(labels)
    points[2:5, 1 % n] = np.nan
    points[:, n - 1] = np.nan
    points[0, 0] = np.nan
    points[-1, (n - 2) % n] = np.nan
    return Motion(points, list(labels), rate=ODD_RATE, first_frame=FIRST_FRAME, units=units)


def write_checked(motion: Motion, path: Path | str, warns: bool, **kwargs) -> list:
    """Write; expect exactly one DataLossWarning when ``warns`` (any other warning fails the test)."""
    if not warns:
        write(motion, path, **kwargs)
        return []
    with pytest.warns(DataLossWarning) as record:
        write(motion, path, **kwargs)
    assert len(record) == 1
    return list(record)


def assert_points(actual: np.ndarray, expected: np.ndarray, exact: bool) -> None:
    assert actual.shape == expected.shape
    np.testing.assert_array_equal(np.isnan(actual), np.isnan(expected))
    if exact:
        np.testing.assert_array_equal(actual, expected)
    else:
        np.testing.assert_allclose(actual, expected, rtol=TEXT_RTOL, atol=0)


def assert_round_trip(original: Motion, back: Motion, spec: Spec) -> None:
    exact = not spec.text or original.units == "mm"
    assert_points(back.points, original.points, exact)
    if spec.labels:
        assert back.labels == original.labels
    elif spec.suffix == ".trc":
        assert back.labels == trc.trc_labels(original.labels)[0]
    else:
        assert back.labels == [""] * original.n_markers
    assert back.rate == (original.rate if spec.rate else ODD_RATE)
    assert back.first_frame == (original.first_frame if spec.first_frame else 0)
    assert back.units == (original.units if spec.units else "mm")


# --------------------------------------------------------------------------- round trips


@pytest.mark.parametrize("units", ["mm", "m"])
@pytest.mark.parametrize("spec", FORMATS, ids=SPEC_IDS)
def test_round_trip(tmp_path, spec, units):
    motion = make_motion(units)
    path = tmp_path / f"rec{spec.suffix}"
    write_checked(motion, path, spec.warns)
    assert_round_trip(motion, read(path, rate=ODD_RATE), spec)


@pytest.mark.parametrize("spec", FORMATS, ids=SPEC_IDS)
def test_uppercase_suffix(tmp_path, spec):
    path = tmp_path / f"REC{spec.suffix.upper()}"
    write_checked(make_motion(), path, spec.warns)
    assert path.is_file()
    assert_round_trip(make_motion(), read(path, rate=ODD_RATE), spec)


@pytest.mark.parametrize("spec", FORMATS, ids=SPEC_IDS)
def test_extras_are_reported_lost(tmp_path, spec):
    motion = make_motion()
    motion.extras = object()
    record = write_checked(motion, tmp_path / f"rec{spec.suffix}", warns=True)
    assert "analog channels and C3D parameters" in str(record[0].message)


def test_npy_warning_lists_what_is_lost(tmp_path):
    record = write_checked(make_motion("m"), tmp_path / "rec.npy", warns=True)
    message = str(record[0].message)
    for item in ("labels", "frame rate", "first frame", "source unit"):
        assert item in message


def test_npy_of_unlabelled_motion_at_frame_0_reports_only_the_rate(tmp_path):
    motion = dataclasses.replace(make_motion(labels=[""] * 3), first_frame=0)
    record = write_checked(motion, tmp_path / "rec.npy", warns=True)
    message = str(record[0].message)
    assert "frame rate" in message and "labels" not in message and "first frame" not in message


def test_npy_needs_a_rate(tmp_path):
    path = tmp_path / "rec.npy"
    write_checked(make_motion(), path, warns=True)
    with pytest.raises(UsageError, match="rate"):
        read(path)


@pytest.mark.parametrize("suffix", [".trc", ".csv"])
def test_text_formats_write_partly_missing_samples_as_missing(tmp_path, suffix):
    motion = make_motion()
    motion.points[3, 0, 1] = np.nan
    motion.points[4, 2, 2] = np.inf
    path = tmp_path / f"rec{suffix}"
    record = write_checked(motion, path, warns=True)
    assert "2, written as missing" in str(record[0].message)
    back = read(path)
    assert np.isnan(back.points[3, 0]).all() and np.isnan(back.points[4, 2]).all()


def test_csv_keeps_awkward_labels(tmp_path):
    labels = ["a,b", 'q"uote', "line\nbreak", "", "a,b", " padded "]
    motion = make_motion(labels=labels)
    path = tmp_path / "rec.csv"
    write(motion, path)
    assert read(path).labels == labels


def test_csv_layout(tmp_path):
    path = tmp_path / "rec.csv"
    write(make_motion("m"), path)
    lines = path.read_text().splitlines()
    assert lines[0] == f"# rate={ODD_RATE!r} units=m frames=12"
    assert lines[1].startswith("frame,time,LASI_x,LASI_y,LASI_z,_x,_y,_z,LASI_x")
    assert lines[2].startswith(f"{FIRST_FRAME + 1},{'%.17g' % (FIRST_FRAME / ODD_RATE)},,,,")


def test_csv_without_rate_line(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("frame,time,A_x,A_y,A_z\n1,0,1,2,3\n2,0.01,4,,6\n3,0.02,7,8,9\n")
    motion = read(path)
    assert motion.rate == pytest.approx(100.0)
    assert motion.units == "mm" and motion.first_frame == 0
    assert np.isnan(motion.points[1, 0]).all()
    assert read(path, rate=250).rate == 250


def test_csv_single_frame_without_rate_needs_one(tmp_path):
    path = tmp_path / "plain.csv"
    path.write_text("frame,time,A_x,A_y,A_z\n1,0,1,2,3\n")
    with pytest.raises(UsageError, match="rate"):
        read(path)


def tokenize_like_opensim(line: str) -> list[str]:
    """OpenSim 4 ``FileAdapter::tokenize`` on tabs: empty fields kept, an empty remainder dropped."""
    tokens = [token.strip() for token in line.split("\t")]
    return tokens[:-1] if tokens and tokens[-1] == "" else tokens


def test_trc_layout_is_what_opensim_reads(tmp_path):
    motion = make_motion("m")
    path = tmp_path / "rec.trc"
    write_checked(motion, path, warns=True)
    lines = path.read_text().splitlines()
    assert lines[0].split("\t")[:3] == ["PathFileType", "4", "(X/Y/Z)"]
    assert lines[1].split("\t") == list(trc.METADATA_KEYS)
    values = lines[2].split("\t")
    assert values == [repr(ODD_RATE), repr(ODD_RATE), "12", "5", "m", repr(ODD_RATE), str(FIRST_FRAME + 1), "12"]
    labels = [token for token in tokenize_like_opensim(lines[3]) if token]
    assert labels == ["Frame#", "Time", "LASI", "Marker2", "LASI", "R KNE", "Marker5"]
    xyz = [token for token in tokenize_like_opensim(lines[4]) if token]
    assert xyz == [f"{axis}{i}" for i in range(1, 6) for axis in "XYZ"]
    assert lines[5] == ""
    rows = [tokenize_like_opensim(line) for line in lines[6:]]
    assert all(len(row) == 2 + 3 * motion.n_markers for row in rows)
    assert [row[0] for row in rows] == [str(FIRST_FRAME + 1 + i) for i in range(motion.n_frames)]
    assert rows[0][2:5] == ["", "", ""]


def test_trc_placeholder_warning_names_the_labels(tmp_path):
    record = write_checked(make_motion(), tmp_path / "rec.trc", warns=True)
    assert "'Marker2', 'Marker5'" in str(record[0].message)


def test_trc_from_another_tool(tmp_path):
    """No trailing tabs, short rows for trailing missing markers, CRLF, labels tabbed once."""
    text = (
        "PathFileType\t4\t(X/Y/Z)\tother.trc\r\n"
        "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\r\n"
        "50.00\t50.00\t2\t2\tm\t50.00\t10\t2\r\n"
        "Frame#\tTime\tA\tB\r\n"
        "\t\tX1\tY1\tZ1\tX2\tY2\tZ2\r\n"
        "\r\n"
        "10\t0.18\t0.1\t0.2\t0.3\t0.4\t0.5\t0.6\r\n"
        "11\t0.2\t0.1\t\t0.3\r\n"
    )
    path = tmp_path / "other.trc"
    path.write_bytes(text.encode())
    motion = read(path)
    assert motion.labels == ["A", "B"] and motion.rate == 50.0 and motion.first_frame == 9
    np.testing.assert_allclose(motion.points[0], [[100, 200, 300], [400, 500, 600]])
    assert np.isnan(motion.points[1]).all()


# --------------------------------------------------------------------------- HDF5


def test_split_dataset_path():
    assert split_dataset_path("a/trial.h5:/g/walk") == (Path("a/trial.h5"), "/g/walk")
    assert split_dataset_path("trial.HDF5:x") == (Path("trial.HDF5"), "x")
    assert split_dataset_path("trial.h5") == (Path("trial.h5"), None)
    assert split_dataset_path("dir.h5/rec.trc") == (Path("dir.h5/rec.trc"), None)
    assert split_dataset_path("rec.c3d") == (Path("rec.c3d"), None)
    with pytest.raises(UsageError):
        split_dataset_path("trial.h5:")


def test_hdf5_datasets_in_groups(tmp_path):
    file = tmp_path / "trial.h5"
    walk, run = make_motion("m"), make_motion(labels=["x", "y"])
    write(walk, f"{file}:/subject1/walk")
    write(run, f"{file}:/subject1/sub/run")
    with h5py.File(file, "r") as h5:
        assert set(h5["subject1"]) == {"walk", "sub"}
        attrs = h5["subject1/walk"].attrs
        assert (attrs["units"], attrs["source_units"]) == (b"mm", b"m")  # fixed-length UTF-8: bytes in h5py
        # no variable-length string: those live in the global heap, on which HDF5 can hang when it is damaged
        assert {attrs.get_id(name).dtype.kind for name in ("labels", "units", "source_units")} == {"S"}
    spec = FORMATS[SPEC_IDS.index(".h5")]
    assert_round_trip(walk, read(f"{file}:/subject1/walk"), spec)
    assert_round_trip(run, read(f"{file}:subject1/sub/run"), spec)
    with pytest.raises(InputError, match="2 datasets"):
        read(file)


def test_hdf5_refuses_to_overwrite_unless_told(tmp_path):
    target = f"{tmp_path / 'trial.h5'}:/g/walk"
    write(make_motion(), target)
    with pytest.raises(OutputError, match="already exists"):
        write(make_motion(labels=["x"]), target)
    assert read(target).labels == LABELS
    write(make_motion(labels=["x"]), target, overwrite=True)
    assert read(target).labels == ["x"]
    with h5py.File(tmp_path / "trial.h5", "r") as h5:
        assert list(h5["g"]) == ["walk"]


def test_hdf5_group_is_not_replaced(tmp_path):
    file = tmp_path / "trial.h5"
    write(make_motion(), f"{file}:/g/walk")
    with pytest.raises(OutputError, match="group"):
        write(make_motion(), f"{file}:/g", overwrite=True)


def test_hdf5_into_an_empty_file(tmp_path):
    """The CLI writes to a temporary file that already exists, empty."""
    path = tmp_path / "tmp.h5"
    path.touch()
    write(make_motion(), path)
    assert read(path).labels == LABELS


def test_hdf5_into_a_file_that_is_not_hdf5(tmp_path):
    path = tmp_path / "text.h5"
    path.write_text("not hdf5")
    with pytest.raises(OutputError):
        write(make_motion(), path)
    assert path.read_text() == "not hdf5"


def test_hdf5_from_another_tool(tmp_path):
    path = tmp_path / "other.h5"
    with h5py.File(path, "w") as h5:
        dataset = h5.create_dataset("markers", data=np.ones((4, 2, 3), dtype=np.float32))
        dataset.attrs["labels"] = np.array([b"A", b"B"])
        dataset.attrs["units"] = "m"
    with pytest.raises(UsageError, match="rate"):
        read(path)
    motion = read(path, rate=100)
    assert motion.labels == ["A", "B"] and motion.units == "m"
    np.testing.assert_array_equal(motion.points, 1000.0)


# --------------------------------------------------------------------------- malformed input

TRC_HEAD = (
    "PathFileType\t4\t(X/Y/Z)\tx.trc\n"
    "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames\n"
)
TRC_GOOD_VALUES = "100\t100\t1\t1\tmm\t100\t1\t1\n"
TRC_LABELS = "Frame#\tTime\tA\t\t\t\n\t\tX1\tY1\tZ1\t\n\n"
CSV_HEAD = "# rate=100 units=mm\nframe,time,A_x,A_y,A_z\n"

BAD_TEXT = {
    "trc-empty": ("x.trc", ""),
    "trc-no-magic": ("x.trc", "Hello\n" + TRC_HEAD[TRC_HEAD.index("\n") + 1 :] + TRC_GOOD_VALUES + TRC_LABELS),
    "trc-missing-key": ("x.trc", TRC_HEAD.replace("DataRate\t", "") + TRC_GOOD_VALUES + TRC_LABELS + "1\t0\t1\t2\t3\n"),
    "trc-bad-rate": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES.replace("100", "fast", 1) + TRC_LABELS + "1\t0\t1\t2\t3\n"),
    "trc-zero-rate": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES.replace("100", "0", 1) + TRC_LABELS + "1\t0\t1\t2\t3\n"),
    "trc-bad-units": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES.replace("mm", "furlong") + TRC_LABELS + "1\t0\t1\t2\t3\n"),
    "trc-label-count": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES + TRC_LABELS.replace("A", "A\tB") + "1\t0\t1\t2\t3\n"),
    "trc-no-frame-col": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES + TRC_LABELS.replace("Frame#", "F") + "1\t0\t1\t2\t3\n"),
    "trc-text-value": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES + TRC_LABELS + "1\t0\t1\tabc\t3\n"),
    "trc-long-row": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES + TRC_LABELS + "1\t0\t1\t2\t3\t4\n"),
    "trc-num-frames": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES + TRC_LABELS + "1\t0\t1\t2\t3\n2\t0\t1\t2\t3\n"),
    "trc-no-frame-number": ("x.trc", TRC_HEAD + TRC_GOOD_VALUES + TRC_LABELS + "\t0\t1\t2\t3\n"),
    "trc-binary": ("x.trc", "\udcff"),
    "csv-empty": ("x.csv", ""),
    "csv-no-frame": ("x.csv", "t,time,A_x,A_y,A_z\n1,0,1,2,3\n"),
    "csv-bad-suffix": ("x.csv", "frame,time,A_x,A_y,A_w\n1,0,1,2,3\n"),
    "csv-mixed-stems": ("x.csv", "frame,time,A_x,B_y,A_z\n1,0,1,2,3\n"),
    "csv-no-markers": ("x.csv", "frame,time\n1,0\n"),
    "csv-no-frames": ("x.csv", CSV_HEAD),
    "csv-text-value": ("x.csv", CSV_HEAD + "1,0,1,x,3\n"),
    "csv-long-row": ("x.csv", CSV_HEAD + "1,0,1,2,3,4\n"),
    "csv-bad-rate": ("x.csv", CSV_HEAD.replace("rate=100", "rate=fast") + "1,0,1,2,3\n"),
    "npy-text": ("x.npy", "this is not numpy"),
    "npz-text": ("x.npz", "this is not numpy"),
    "h5-text": ("x.h5", "this is not hdf5"),
}


@pytest.mark.parametrize("name", list(BAD_TEXT))
def test_malformed_text_is_an_input_error(tmp_path, name):
    filename, text = BAD_TEXT[name]
    path = tmp_path / filename
    path.write_bytes(text.encode("utf-8", "surrogateescape"))
    with pytest.raises(InputError) as info:
        read(path, rate=100)
    assert "\n" not in str(info.value)


def save_npz(path: Path, **arrays) -> Path:
    np.savez(path, **arrays)
    return path


GOOD = np.zeros((2, 1, 3))
BAD_ARRAYS = {
    "npy-2d": lambda p: np.save(p / "x.npy", np.zeros((4, 3))) or p / "x.npy",
    "npy-not-xyz": lambda p: np.save(p / "x.npy", np.zeros((4, 2, 2))) or p / "x.npy",
    "npy-strings": lambda p: np.save(p / "x.npy", np.full((1, 1, 3), "a")) or p / "x.npy",
    "npy-no-frames": lambda p: np.save(p / "x.npy", np.zeros((0, 1, 3))) or p / "x.npy",
    "npy-object": lambda p: np.save(p / "x.npy", np.array([None, 1], dtype=object)) or p / "x.npy",
    "npy-is-npz": lambda p: save_npz(p / "x.npz", points=GOOD).rename(p / "x.npy"),
    "npz-no-points": lambda p: save_npz(p / "x.npz", labels=np.array(["a"])),
    "npz-labels-count": lambda p: save_npz(p / "x.npz", points=GOOD, labels=np.array(["a", "b"])),
    "npz-labels-numbers": lambda p: save_npz(p / "x.npz", points=GOOD, labels=np.array([1.0])),
    "npz-rate-array": lambda p: save_npz(p / "x.npz", points=GOOD, rate=np.array([1.0, 2.0])),
    "npz-rate-text": lambda p: save_npz(p / "x.npz", points=GOOD, rate=np.array("fast")),
    "npz-negative-rate": lambda p: save_npz(p / "x.npz", points=GOOD, rate=np.array(-5.0)),
    "npz-bad-units": lambda p: save_npz(p / "x.npz", points=GOOD, units=np.array("furlong")),
    "npz-object": lambda p: save_npz(p / "x.npz", points=np.array([None], dtype=object)),
    "npz-is-npy": lambda p: np.save(p / "x.npy", GOOD) or (p / "x.npy").rename(p / "x.npz"),
}


@pytest.mark.parametrize("name", list(BAD_ARRAYS))
def test_malformed_numpy_is_an_input_error(tmp_path, name):
    path = BAD_ARRAYS[name](tmp_path)
    with pytest.raises(InputError) as info:
        read(path, rate=100)
    assert "\n" not in str(info.value)


def test_truncated_npz_is_an_input_error(tmp_path):
    path = tmp_path / "x.npz"
    write(make_motion(), path)
    path.write_bytes(path.read_bytes()[:-200])
    with pytest.raises(InputError):
        read(path)


def test_npz_member_that_is_not_an_array(tmp_path):
    path = tmp_path / "x.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("points.npy", b"garbage")
    with pytest.raises(InputError):
        read(path)


@pytest.mark.parametrize(
    "build",
    [
        lambda h5: h5.create_dataset("points", data=np.zeros((3, 3))),
        lambda h5: h5.create_dataset("points", data=np.array([[["a", "b", "c"]]], dtype=h5py.string_dtype())),
        lambda h5: h5.create_group("points"),
        lambda h5: h5.create_dataset("points", data=np.zeros((3, 1, 3))).attrs.create("labels", [1, 2]),
        lambda h5: h5.create_dataset("points", data=np.zeros((3, 1, 3))).attrs.create("rate", [1.0, 2.0]),
        lambda h5: h5.create_dataset("points", data=np.zeros((3, 1, 3))).attrs.create("units", "furlong"),
    ],
    ids=["2d", "strings", "group", "label-numbers", "rate-array", "bad-units"],
)
def test_malformed_hdf5_is_an_input_error(tmp_path, build):
    path = tmp_path / "x.h5"
    with h5py.File(path, "w") as h5:
        build(h5)
    with pytest.raises(InputError) as info:
        read(path, rate=100)
    assert "\n" not in str(info.value)


def test_missing_hdf5_dataset(tmp_path):
    path = tmp_path / "x.h5"
    write(make_motion(), path)
    with pytest.raises(InputError, match="no dataset"):
        read(f"{path}:/elsewhere")


@pytest.mark.parametrize("suffix", [*SPEC_IDS, ".c3d", ".bst"])
def test_missing_file_is_an_input_error(tmp_path, suffix):
    with pytest.raises(InputError, match="no such file"):
        read(tmp_path / f"absent{suffix}", rate=100)


@pytest.mark.parametrize("spec", FORMATS, ids=SPEC_IDS)
def test_missing_directory_is_an_output_error(tmp_path, spec):
    with pytest.raises(OutputError), pytest.warns(DataLossWarning) if spec.warns else contextlib.nullcontext():
        write(make_motion(), tmp_path / "absent" / f"rec{spec.suffix}")


@pytest.mark.parametrize("name", ["x.txt", "x", "x.mat"])
def test_unknown_extension_is_a_usage_error(tmp_path, name):
    with pytest.raises(UsageError, match="unknown input format"):
        read(tmp_path / name)
    with pytest.raises(UsageError, match="unknown output format"):
        write(make_motion(), tmp_path / name)


# --------------------------------------------------------------------------- real recordings


def round_trip_every_format(motion: Motion, folder: Path) -> None:
    """Write and read back ``motion`` in every format (its C3D extras, which none holds, aside)."""
    motion = dataclasses.replace(motion, extras=None)
    trc_labels, trc_changes = trc.trc_labels(motion.labels)
    for spec in FORMATS:
        path = folder / f"rec{spec.suffix}"
        is_trc = spec.suffix == ".trc"
        write_checked(motion, path, bool(trc_changes) if is_trc else spec.warns)
        back = read(path, rate=motion.rate)
        assert_points(back.points, motion.points, exact=not spec.text or motion.units == "mm")
        expected_labels = trc_labels if is_trc else motion.labels if spec.labels else [""] * motion.n_markers
        assert back.labels == expected_labels
        assert back.rate == motion.rate
        assert (back.first_frame, back.units) == ((motion.first_frame, motion.units) if spec.units else (0, "mm"))


def test_bundled_sample_in_every_format(tmp_path):
    round_trip_every_format(bstcodec.read(SMALL_SAMPLE), tmp_path)


@pytest.mark.parametrize("suffix", [".trc", ".csv", ".npy", ".npz", ".h5"])
def test_c3d_extras_are_reported_lost(tmp_path, suffix):
    """A C3D's parameters (and analogs) cannot go into the other formats: said, not silent."""
    motion = bstcodec.read(SMALL_SAMPLE)
    assert motion.extras is not None
    with pytest.warns(bstcodec.DataLossWarning, match="C3D parameters"):
        write(motion, tmp_path / f"rec{suffix}")


def test_shared_recording_with_gaps_in_every_format(tmp_path, shared_mocap):
    motion = bstcodec.read(shared_mocap / "kinematics_racing_full.c3d")
    assert np.isnan(motion.points).any() and motion.units == "m"
    round_trip_every_format(motion, tmp_path)


# --------------------------------------------------------------------------- command line


@pytest.fixture(scope="module")
def small_bst(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("bst") / "small.bst"
    path.write_bytes(bstcodec.encode(bstcodec.read(SMALL_SAMPLE), rmse="1mm"))
    return path


@pytest.mark.parametrize("spec", FORMATS, ids=SPEC_IDS)
def test_cli_decode_to_every_format(tmp_path, small_bst, spec, capsys):
    out = tmp_path / f"out{spec.suffix}"
    assert main(["decode", str(small_bst), str(out)]) == 0
    expected = read(small_bst)
    back = read(out, rate=expected.rate)
    assert_points(back.points, expected.points, exact=True)
    assert back.rate == expected.rate
    warned = re.search(r"warning: \.npy cannot hold", capsys.readouterr().err)
    assert bool(warned) == (spec.suffix == ".npy")
    assert not list(tmp_path.glob(".bstc-*"))
