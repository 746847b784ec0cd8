"""The native C3D writer: ezc3d reads back exactly what it was given.

Every readable recording is read with ezc3d, written with
:func:`bstcodec.io.c3dwriter.write` (or through :func:`bstcodec.write`) and read
again: parameters (all but the layout ones), points, residuals, camera masks,
analogs and the first frame must be identical, floats bit for bit.
"""

from __future__ import annotations

import warnings
from pathlib import Path

import ezc3d
import numpy as np
import pytest

import bstcodec
from bstcodec.errors import DataLossWarning
from bstcodec.extras import METADATA, TYPE_BYTE, TYPE_CHAR, TYPE_FLOAT, TYPE_INT
from bstcodec.io import c3dwriter
from bstcodec.io.c3d import LAYOUT_PARAMETERS, _pack_cameras, _plain_parameters
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE
from bstcodec.motion import Motion

from .conftest import shared_recordings

#: Shared recordings ezc3d 1.7 cannot read (SGI/MIPS processor: bstcodec reads them, tests/test_real_recordings.py)
#: or whose data the writer does not hold (rotations).
UNREADABLE = ("sgi_int.c3d", "sgi_real.c3d")
NO_POINTS = ("no_points_rotation.c3d",)
SHARED = [p for p in shared_recordings() + shared_recordings("formats") if p.name not in UNREADABLE + NO_POINTS]
SHARED_IDS = [f"{p.parent.name}/{p.name}" for p in SHARED]


# --------------------------------------------------------------------------- comparison


def bits(a) -> np.ndarray:
    """float64 bit patterns, NaNs made one pattern."""
    a = np.array(a, dtype=np.float64)
    a[np.isnan(a)] = np.nan
    return a.view(np.uint64)


def assert_same_parameters(expected: dict, got: dict) -> None:
    """Every group and parameter identical (order, type, description, lock, value), layout ones aside."""
    assert list(got) == list(expected)
    for group, content in expected.items():
        assert got[group][METADATA] == content[METADATA], group
        assert list(got[group]) == list(content), group
        for name, p in content.items():
            if name == METADATA or (group, name) in LAYOUT_PARAMETERS:
                continue
            q = got[group][name]
            where = f"{group}:{name}"
            assert (q["type"], q["description"], q["is_locked"]) == (p["type"], p["description"], p["is_locked"]), where
            if p["type"] == TYPE_CHAR:
                assert list(q["value"]) == list(p["value"]), where
            else:
                a, b = np.asarray(p["value"]), np.asarray(q["value"])
                assert (a.shape, a.dtype) == (b.shape, b.dtype), where
                np.testing.assert_array_equal(bits(b), bits(a), err_msg=where)


def assert_same_c3d(original: ezc3d.c3d, written: ezc3d.c3d, *, points: bool = True) -> None:
    assert_same_parameters(_plain_parameters(original), _plain_parameters(written))
    if points:
        np.testing.assert_array_equal(bits(written["data"]["points"]), bits(original["data"]["points"]))
    else:
        assert written["data"]["points"].shape == original["data"]["points"].shape
    np.testing.assert_array_equal(bits(written["data"]["analogs"]), bits(original["data"]["analogs"]))
    for key in ("residuals", "camera_masks"):
        np.testing.assert_array_equal(written["data"]["meta_points"][key], original["data"]["meta_points"][key])
    for key in ("first_frame", "last_frame", "frame_rate"):
        assert written["header"]["points"][key] == original["header"]["points"][key], key
    assert written["header"]["analogs"]["frame_rate"] == original["header"]["analogs"]["frame_rate"]


def rewrite(c: ezc3d.c3d, path: Path) -> ezc3d.c3d:
    """Write what ezc3d read from a file with the native writer, and read it back."""
    analogs = c["data"]["analogs"][0]
    c3dwriter.write(
        path,
        parameters=_plain_parameters(c),
        points=np.transpose(c["data"]["points"][:3], (2, 1, 0)),
        residuals=c["data"]["meta_points"]["residuals"][0].T,
        camera_masks=_pack_cameras(c["data"]["meta_points"]["camera_masks"]),
        analogs=analogs if analogs.size else None,
        first_frame=c["header"]["points"]["first_frame"],
        rate=c["header"]["points"]["frame_rate"],
    )
    return ezc3d.c3d(str(path))


def is_integer(c: ezc3d.c3d) -> bool:
    return bool(c["parameters"]["POINT"]["SCALE"]["value"][0] > 0)


# --------------------------------------------------------------------------- (1), (2): ezc3d -> write -> ezc3d


@pytest.mark.parametrize("path", SHARED, ids=SHARED_IDS)
def test_shared_recordings_round_trip(shared_mocap, path, tmp_path):
    original = ezc3d.c3d(str(path))
    written = rewrite(original, tmp_path / "out.c3d")
    assert_same_c3d(original, written)


@pytest.mark.parametrize("path", [SMALL_SAMPLE, DEMO_SAMPLE], ids=["small", "demo"])
def test_bundled_samples_round_trip(path, tmp_path):
    original = ezc3d.c3d(str(path))
    written = rewrite(original, tmp_path / "out.c3d")
    assert_same_c3d(original, written)
    assert is_integer(written) == is_integer(original)


# --------------------------------------------------------------------------- (3): bstcodec.read -> bstcodec.write


@pytest.mark.parametrize("path", SHARED, ids=SHARED_IDS)
def test_shared_recordings_through_write_c3d(shared_mocap, path, tmp_path):
    out = tmp_path / "out.c3d"
    bstcodec.write(bstcodec.read(path), out)
    original, written = ezc3d.c3d(str(path)), ezc3d.c3d(str(out))
    # read() converts to mm and back: still bit-exact, for float32 and integer sources alike
    assert_same_c3d(original, written)


@pytest.mark.parametrize("path", [SMALL_SAMPLE, DEMO_SAMPLE], ids=["small-float", "demo-integer"])
def test_bundled_samples_lossless_bst_to_c3d(path, tmp_path):
    motion = bstcodec.decode(bstcodec.encode(bstcodec.read(path), lossless=True))
    out = tmp_path / "out.c3d"
    bstcodec.write(motion, out)
    assert_same_c3d(ezc3d.c3d(str(path)), ezc3d.c3d(str(out)))


def test_motion_without_extras_is_a_float_c3d(tmp_path):
    points = np.arange(5 * 3 * 3, dtype=np.float64).reshape(5, 3, 3) * 0.25
    points[2, 1] = np.nan
    motion = Motion(points=points, labels=["a", "b", ""], rate=120.0, first_frame=7, units="mm")
    out = tmp_path / "plain.c3d"
    bstcodec.write(motion, out)
    c = ezc3d.c3d(str(out))
    p = c["parameters"]
    assert p["POINT"]["LABELS"]["value"] == ["a", "b", ""]
    assert p["POINT"]["UNITS"]["value"] == ["mm"]
    assert p["POINT"]["RATE"]["value"][0] == 120.0
    assert p["POINT"]["SCALE"]["value"][0] == -1.0
    assert p["ANALOG"]["USED"]["value"][0] == 0
    assert list(p) == ["POINT", "ANALOG", "FORCE_PLATFORM"]
    assert c["header"]["points"]["first_frame"] == 7
    np.testing.assert_array_equal(np.transpose(c["data"]["points"][:3], (2, 1, 0)), points)
    back = bstcodec.read(out)
    np.testing.assert_array_equal(back.points, points)
    assert back.labels == motion.labels


def test_motion_in_metres_with_many_markers(tmp_path):
    rng = np.random.default_rng(1)
    points = rng.normal(size=(4, 300, 3)).astype(np.float32).astype(np.float64)
    labels = [f"M{i}" for i in range(300)]
    out = tmp_path / "many.c3d"
    bstcodec.write(Motion(points=points * 1000.0, labels=labels, rate=50.0, units="m"), out)
    c = ezc3d.c3d(str(out))
    assert len(c["parameters"]["POINT"]["LABELS"]["value"]) == 255
    assert c["parameters"]["POINT"]["LABELS2"]["value"] == labels[255:]
    np.testing.assert_array_equal(np.transpose(c["data"]["points"][:3], (2, 1, 0)), points)
    assert bstcodec.read(out).labels == labels


def test_integer_recording_in_inches_stays_integer(tmp_path):
    """read() multiplies by 25.4 and write() divides, which alone is off by an ulp for some values: the
    lattice values are recovered exactly."""
    scale = float(np.float32(0.1))
    points = np.random.default_rng(6).integers(-30000, 30000, size=(20, 5, 3)) * scale
    source = tmp_path / "inches.c3d"
    point = _point_group(scale)
    point["UNITS"]["value"] = ["in"]
    c3dwriter.write(source, parameters={"POINT": point}, points=points, rate=100.0)
    out = tmp_path / "out.c3d"
    bstcodec.write(bstcodec.read(source), out)
    original, written = ezc3d.c3d(str(source)), ezc3d.c3d(str(out))
    assert is_integer(written)
    assert_same_c3d(original, written)


def test_relabelled_motion_rewrites_labels(tmp_path):
    motion = bstcodec.read(SMALL_SAMPLE)
    motion.labels = [f"X{i}" for i in range(motion.n_markers)]
    out = tmp_path / "relabelled.c3d"
    bstcodec.write(motion, out)
    assert bstcodec.read(out).labels == motion.labels


# --------------------------------------------------------------------------- the writer's choices


def _group(**members) -> dict:
    return {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}, **members}


def _param(kind: int, value, description: str = "", locked: bool = False) -> dict:
    return {"type": kind, "description": description, "is_locked": locked, "value": value}


def _point_group(scale: float, rate: float = 100.0) -> dict:
    return _group(
        SCALE=_param(TYPE_FLOAT, np.array([scale])),
        RATE=_param(TYPE_FLOAT, np.array([rate])),
        UNITS=_param(TYPE_CHAR, ["mm"]),
    )


def _points(c: ezc3d.c3d) -> np.ndarray:
    return np.transpose(c["data"]["points"][:3], (2, 1, 0))


def test_integer_format_when_every_value_fits(tmp_path):
    scale = float(np.float32(0.1))
    points = np.random.default_rng(2).integers(-32767, 32768, size=(6, 4, 3)) * scale
    points[1, 2] = np.nan
    residuals = np.where(np.isnan(points[..., 0]), -1.0, np.arange(24).reshape(6, 4) * scale)
    cameras = np.arange(24, dtype=np.uint8).reshape(6, 4) * 5 % 128
    out = tmp_path / "int.c3d"
    c3dwriter.write(
        out,
        parameters={"POINT": _point_group(scale)},
        points=points,
        residuals=residuals,
        camera_masks=cameras,
        rate=100.0,
    )
    c = ezc3d.c3d(str(out))
    assert c["parameters"]["POINT"]["SCALE"]["value"][0] == scale
    np.testing.assert_array_equal(bits(_points(c)), bits(points))
    np.testing.assert_array_equal(c["data"]["meta_points"]["residuals"][0].T, residuals)
    np.testing.assert_array_equal(_pack_cameras(c["data"]["meta_points"]["camera_masks"]), cameras)


@pytest.mark.parametrize(
    "change",
    ["off-lattice", "too-large", "residual-too-large", "analog-off-lattice"],
)
def test_integer_request_falls_back_to_float(tmp_path, change):
    scale = float(np.float32(0.5))
    points = np.ones((3, 2, 3)) * scale
    residuals, analogs = None, None
    if change == "off-lattice":
        points[0, 0, 0] = 0.3
    elif change == "too-large":
        points[0, 0, 0] = 40000 * scale
    elif change == "residual-too-large":
        residuals = np.full((3, 2), 200 * scale)
    else:
        analogs = np.array([[0.0, 0.25, 1.0]])
    parameters = {"POINT": _point_group(scale), "ANALOG": _analog_parameters([1.0], [0], rate=100.0)}
    out = tmp_path / "float.c3d"
    c3dwriter.write(out, parameters=parameters, points=points, residuals=residuals, analogs=analogs, rate=100.0)
    c = ezc3d.c3d(str(out))
    assert c["parameters"]["POINT"]["SCALE"]["value"][0] == -scale
    np.testing.assert_array_equal(_points(c), points.astype(np.float32))
    if residuals is not None:
        np.testing.assert_array_equal(c["data"]["meta_points"]["residuals"][0].T, residuals)
    if analogs is not None:
        np.testing.assert_array_equal(bits(c["data"]["analogs"][0]), bits(analogs))


def test_nan_points_with_a_residual_stay_present(tmp_path):
    """NaN coordinates with residual 0 (kinematics_tennis_serve_nan.c3d) are not made missing."""
    points = np.ones((2, 2, 3))
    points[1, 1] = np.nan
    out = tmp_path / "nan.c3d"
    c3dwriter.write(
        out, parameters={"POINT": _point_group(-1.0)}, points=points, residuals=np.zeros((2, 2)), rate=100.0
    )
    c = ezc3d.c3d(str(out))
    np.testing.assert_array_equal(c["data"]["meta_points"]["residuals"][0], np.zeros((2, 2)))
    assert np.isnan(_points(c)[1, 1]).all()


def _analog_parameters(scale: list[float], offset: list[int], gen: float = 1.0, rate: float = 200.0) -> dict:
    return _group(
        SCALE=_param(TYPE_FLOAT, np.array(scale)),
        OFFSET=_param(TYPE_INT, np.array(offset)),
        GEN_SCALE=_param(TYPE_FLOAT, np.array([gen])),
        RATE=_param(TYPE_FLOAT, np.array([rate])),
    )


def test_writing_analogs_codes_nothing(tmp_path, monkeypatch):
    """A writer only needs each channel's exact representation: a float32 channel with few distinct
    values (which the encoder weighs as a dictionary, with zstd trials) costs it no coding."""

    def refuse(*_):
        raise AssertionError("the C3D writer coded a channel")

    monkeypatch.setattr(bstcodec.coding.channels, "_best_coding", refuse)
    analogs = np.tile(np.float32([0.1, -2.5, 7.25]).astype(np.float64), (2, 40))  # float32, 3 values
    parameters = {"POINT": _point_group(-1.0), "ANALOG": _analog_parameters([1.0, 1.0], [0, 0], rate=300.0)}
    out = tmp_path / "few.c3d"
    c3dwriter.write(out, parameters=parameters, points=np.ones((40, 1, 3)), analogs=analogs, rate=100.0)
    np.testing.assert_array_equal(bits(ezc3d.c3d(str(out))["data"]["analogs"][0]), bits(analogs))


@pytest.mark.parametrize("point_scale", [0.25, -0.25], ids=["integer", "float"])
def test_analog_scale_offset_and_gen_scale(tmp_path, point_scale):
    scale = [float(np.float32(-0.86)), float(np.float32(1.5e-3))]
    raw = np.random.default_rng(3).integers(0, 4096, size=(2, 8))
    offset = [2048, -100]  # ezc3d uses |OFFSET|
    gen = 0.5
    analogs = np.vstack([((raw[i] - abs(offset[i])) * scale[i]) * gen for i in range(2)])
    out = tmp_path / "analogs.c3d"
    parameters = {"POINT": _point_group(point_scale), "ANALOG": _analog_parameters(scale, offset, gen)}
    c3dwriter.write(out, parameters=parameters, points=np.ones((4, 1, 3)) * 0.25, analogs=analogs, rate=100.0)
    c = ezc3d.c3d(str(out))
    assert (c["parameters"]["POINT"]["SCALE"]["value"][0] > 0) == (point_scale > 0)
    np.testing.assert_array_equal(bits(c["data"]["analogs"][0]), bits(analogs))
    assert c["parameters"]["ANALOG"]["OFFSET"]["value"].tolist() == offset


def test_float_analogs_with_an_offset(tmp_path):
    stored = (2048 + 100 * np.random.default_rng(4).normal(size=(1, 6))).astype(np.float32)
    values = (stored - np.float32(2048)).astype(np.float64) * 2.0  # as ezc3d computes them
    out = tmp_path / "offset.c3d"
    parameters = {"POINT": _point_group(-1.0), "ANALOG": _analog_parameters([2.0], [2048], rate=300.0)}
    c3dwriter.write(out, parameters=parameters, points=np.ones((2, 1, 3)), analogs=values, rate=100.0)
    np.testing.assert_array_equal(bits(ezc3d.c3d(str(out))["data"]["analogs"][0]), bits(values))


def test_unrepresentable_analogs_are_reported(tmp_path):
    """SCALE 0 turns every sample into 0: the nearest representable value, with a warning."""
    out = tmp_path / "zero.c3d"
    parameters = {"POINT": _point_group(-1.0), "ANALOG": _analog_parameters([0.0, 1.0], [0, 0])}
    analogs = np.array([[1.0, 2.0], [0.5, 0.75]])
    with pytest.warns(DataLossWarning, match="1 analog channels cannot be stored exactly"):
        c3dwriter.write(out, parameters=parameters, points=np.ones((1, 1, 3)), analogs=analogs, rate=100.0)
    got = ezc3d.c3d(str(out))["data"]["analogs"][0]
    np.testing.assert_array_equal(got, [[0.0, 0.0], [0.5, 0.75]])


def test_missing_analog_scales_are_completed(tmp_path):
    out = tmp_path / "short.c3d"
    parameters = {"POINT": _point_group(-1.0), "ANALOG": _analog_parameters([2.0], [0])}
    analogs = np.array([[2.0, 4.0], [1.0, 3.0]])
    with pytest.warns(DataLossWarning, match="ANALOG:SCALE has 1 values for 2 channels"):
        c3dwriter.write(out, parameters=parameters, points=np.ones((1, 1, 3)), analogs=analogs, rate=100.0)
    c = ezc3d.c3d(str(out))
    np.testing.assert_array_equal(c["data"]["analogs"][0], analogs)
    assert c["parameters"]["ANALOG"]["SCALE"]["value"].tolist() == [2.0, 1.0]


def test_analog_rate_is_corrected_when_ezc3d_would_misread(tmp_path):
    out = tmp_path / "rate.c3d"
    parameters = {"POINT": _point_group(-1.0), "ANALOG": _analog_parameters([1.0], [0], rate=1.0)}
    analogs = np.arange(6, dtype=np.float64)[None]
    with pytest.warns(DataLossWarning, match="ANALOG:RATE 1 does not give 3 samples per frame"):
        c3dwriter.write(out, parameters=parameters, points=np.ones((2, 1, 3)), analogs=analogs, rate=100.0)
    c = ezc3d.c3d(str(out))
    np.testing.assert_array_equal(c["data"]["analogs"][0], analogs)
    assert c["parameters"]["ANALOG"]["RATE"]["value"][0] == 300.0


def test_parameters_of_every_shape_round_trip(tmp_path):
    parameters = {
        "POINT": _point_group(-1.0),
        "ANALOG": _group(USED=_param(TYPE_INT, np.array([0]), "* used", locked=True)),
        "": _group(),  # an unused group id, as ezc3d reads BTS.c3d
        "ODD": {
            METADATA: {"DESCRIPTION": "odd values", "IS_LOCKED": True},
            "EMPTY_TEXT": _param(TYPE_CHAR, []),
            "ONE_EMPTY": _param(TYPE_CHAR, [""]),
            "BLANKS": _param(TYPE_CHAR, ["", "", ""]),
            "LEADING": _param(TYPE_CHAR, ["  left", "x"], "  described  "),
            "MANY": _param(TYPE_CHAR, [f"s{i}" for i in range(510)]),
            "EMPTY_INT": _param(TYPE_INT, np.zeros(0, dtype=np.int64)),
            "EMPTY_3D": _param(TYPE_FLOAT, np.zeros((3, 4, 0))),
            "BYTES": _param(TYPE_BYTE, np.array([-128, 0, 127]), locked=True),
            "WORDS": _param(TYPE_INT, np.array([[-32768, 32767], [1, 2], [3, 4]])),
            "FLOATS": _param(TYPE_FLOAT, np.arange(24, dtype=np.float64).reshape(2, 3, 4, order="F") / 4),
            "SCALAR": _param(TYPE_FLOAT, np.array([0.1], dtype=np.float32).astype(np.float64)),
        },
    }
    out = tmp_path / "params.c3d"
    c3dwriter.write(out, parameters=parameters, points=np.ones((1, 1, 3)), rate=100.0)
    got = _plain_parameters(ezc3d.c3d(str(out)))
    expected = {g: c for g, c in parameters.items()}
    for name in ("USED", "DATA_START", "FRAMES", "LABELS", "DESCRIPTIONS"):  # layout, and what ezc3d adds
        expected["POINT"].setdefault(name, got["POINT"][name])
    for name, p in got["ANALOG"].items():
        expected["ANALOG"].setdefault(name, p)
    expected["FORCE_PLATFORM"] = got["FORCE_PLATFORM"]  # ezc3d's mandatory group
    expected = {g: {n: expected[g][n] for n in got[g]} for g in got}
    assert_same_parameters(expected, got)
    assert list(got)[:4] == ["POINT", "ANALOG", "", "ODD"]


def test_long_recording(tmp_path):
    points = np.random.default_rng(5).normal(size=(40000, 1, 3)).astype(np.float32).astype(np.float64)
    out = tmp_path / "long.c3d"
    c3dwriter.write(out, parameters={"POINT": _point_group(-1.0)}, points=points, first_frame=30000, rate=100.0)
    c = ezc3d.c3d(str(out))
    assert c["header"]["points"]["first_frame"] == 30000
    np.testing.assert_array_equal(_points(c), points)


def test_rotations_are_reported_and_disabled(tmp_path):
    rotation = _group(
        USED=_param(TYPE_INT, np.array([2])),
        DATA_START=_param(TYPE_INT, np.array([99])),
        RATIO=_param(TYPE_INT, np.array([1])),
        FRAMES=_param(TYPE_INT, np.array([1])),
        LABELS=_param(TYPE_CHAR, ["r1", "r2"]),
    )
    out = tmp_path / "rot.c3d"
    with pytest.warns(DataLossWarning, match="rotation data is not written"):
        c3dwriter.write(
            out, parameters={"POINT": _point_group(-1.0), "ROTATION": rotation}, points=np.ones((2, 1, 3)), rate=10.0
        )
    c = ezc3d.c3d(str(out))
    assert c["parameters"]["ROTATION"]["USED"]["value"][0] == 0
    assert c["parameters"]["ROTATION"]["LABELS"]["value"] == ["r1", "r2"]
    np.testing.assert_array_equal(_points(c), np.ones((2, 1, 3)))


def test_bad_input_is_refused(tmp_path):
    out = tmp_path / "bad.c3d"
    with pytest.raises(ValueError, match=r"\(F, P, 3\)"):
        c3dwriter.write(out, parameters={}, points=np.ones((2, 3)), rate=1.0)
    with pytest.raises(ValueError, match="whole number per frame"):
        c3dwriter.write(out, parameters={}, points=np.ones((2, 1, 3)), analogs=np.ones((1, 3)), rate=1.0)
    with pytest.raises(ValueError, match="outside"):
        bad = {"G": _group(B=_param(TYPE_BYTE, np.array([300])))}
        c3dwriter.write(out, parameters=bad, points=np.ones((1, 1, 3)), rate=1.0)


def test_write_c3d_reports_extras_that_do_not_fit(tmp_path):
    motion = bstcodec.read(SMALL_SAMPLE)
    motion.extras.camera_masks = np.zeros((3, 3), dtype=np.uint8)
    with pytest.warns(DataLossWarning, match="camera masks do not match"):
        bstcodec.write(motion, tmp_path / "cut.c3d")
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert bstcodec.read(tmp_path / "cut.c3d").n_markers == motion.n_markers
