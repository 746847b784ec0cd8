"""What a C3D holds besides points, through the API: parameters (``PARM``),
analog channels (``ANLG``: lossless in every channel mode, lossy within a
bound, or dropped), point residuals and camera masks (``PMET``), the C3D
header's event block (``evnt``), frame-range decoding of them, and the options
that select them.

Recordings are built in memory (``Motion`` + ``Extras``), not read from C3D
files, except for the shared recordings with analogs.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

import bstcodec
from bstcodec import extras as extras_module
from bstcodec.extras import MAX_HEADER_EVENTS, METADATA, Extras, HeaderEvents
from bstcodec.format import container
from tools.make_vectors import point_meta

from . import reference_decoder
from .conftest import shared_recordings

TYPE_CHAR, TYPE_BYTE, TYPE_INT, TYPE_FLOAT = -1, 1, 2, 4
#: Channel modes of spec §12.
MODE_LATTICE, MODE_FLOAT32, MODE_RAW, MODE_DICTIONARY = 0, 1, 2, 3
ALL_MODES = {MODE_LATTICE, MODE_FLOAT32, MODE_RAW, MODE_DICTIONARY}
FRAMES, MARKERS, PER_FRAME = 12, 3, 4
#: Points are not what these tests look at: a loose budget keeps the encoder fast.
POINT_RMSE = 5.0
#: ANALOG parameters of the generated C3D-like recordings.
ANALOG_SCALE, ANALOG_OFFSET, GEN_SCALE = 0.00305, 2048, 0.7
#: Slack of the lossy-analog bound, in ulps of each sample: the encoder's rounding
#: overshoots by an ulp or so (see test_lossy_analogs_never_exceed_the_bound).
BOUND_SLACK_ULPS = 4
#: Largest sample magnitude / bound ratio of the lossy property test (beyond, the
#: encoder rightly refuses: its lattice integers would not fit).
MAX_RANGE_RATIO = 1e8
#: Shared recordings with analogs: the bound of the lossy test (channel units).
SHARED_ANALOG_ERROR = 1e-3


def _param(kind: int, value, description: str = "", locked: bool = False) -> dict:
    return {"type": kind, "description": description, "is_locked": locked, "value": value}


def _parameters(n_channels: int) -> dict:
    """Groups of every parameter type, the ANALOG group the channels use, locks and descriptions."""
    return {
        "POINT": {
            METADATA: {"DESCRIPTION": "points", "IS_LOCKED": False},
            "USED": _param(TYPE_INT, np.array([MARKERS]), "markers", True),
            "LABELS": _param(TYPE_CHAR, ["RASI", "", "épaule"]),
            "RATE": _param(TYPE_FLOAT, np.array([100.0])),
        },
        "ANALOG": {
            METADATA: {"DESCRIPTION": "", "IS_LOCKED": True},
            "USED": _param(TYPE_INT, np.array([n_channels])),
            "SCALE": _param(TYPE_FLOAT, np.full(n_channels, ANALOG_SCALE)),
            "OFFSET": _param(TYPE_INT, np.full(n_channels, ANALOG_OFFSET)),
            "GEN_SCALE": _param(TYPE_FLOAT, np.array([GEN_SCALE])),
        },
        "CUSTOM": {
            METADATA: {"DESCRIPTION": "ünïcode ☃", "IS_LOCKED": True},
            "BYTES": _param(TYPE_BYTE, np.array([0, 3, 255]), "bytes"),
            "GRID": _param(TYPE_INT, np.arange(24).reshape(2, 3, 4) - 12, "3-D", True),
            "CAL": _param(TYPE_FLOAT, np.array([[0.5, -1e-7], [3e9, -0.0]])),
            "EMPTY": _param(TYPE_FLOAT, np.zeros(0)),
            "WORDS": _param(TYPE_CHAR, ["", "ascii", "日本語"]),
        },
        "NOTHING": {METADATA: {"DESCRIPTION": "", "IS_LOCKED": False}},
    }


def _analogs(n: int, rng: np.random.Generator) -> np.ndarray:
    """One channel per mode: C3D integers (lattice), float32, raw float64 with NaN and inf, few values."""
    t = np.arange(n)
    ints = ANALOG_OFFSET + np.round(1500 * np.sin(t / 9.0)).astype(np.int64)
    raw = rng.normal(0, 1, n)
    raw[[1, 5]] = [np.nan, np.inf]
    return np.vstack(
        [
            ((ints - ANALOG_OFFSET) * ANALOG_SCALE) * GEN_SCALE,
            np.float32(rng.normal(0, 100, n)).astype(np.float64),
            raw,
            np.float32(rng.choice([0.0, 1.5, -4.25], n)).astype(np.float64),
        ]
    )


def _recording(seed: int = 0, frames: int = FRAMES) -> bstcodec.Motion:
    """A C3D-like recording: points with gaps, parameters, analogs of every mode, residuals, camera masks."""
    rng = np.random.default_rng(seed)
    t = np.arange(frames)[:, None, None] / 100.0
    points = rng.normal(0, 300, (1, MARKERS, 3)) + 40 * np.sin(2 * np.pi * t + rng.uniform(0, 6, (1, MARKERS, 3)))
    points[3:5, 1] = np.nan
    analogs = _analogs(frames * PER_FRAME, rng)
    residuals, masks = point_meta(points, rng)
    extras = Extras(_parameters(len(analogs)), analogs, residuals, masks)
    return bstcodec.Motion(points, ["RASI", "", "épaule"], 100.0, first_frame=3, extras=extras)


def _roundtrip(motion: bstcodec.Motion, **options) -> bstcodec.Motion:
    options.setdefault("rmse", POINT_RMSE)
    return bstcodec.decode(bstcodec.encode(motion, **options))


def _same_bits(decoded: np.ndarray | None, source: np.ndarray) -> None:
    assert decoded is not None
    assert decoded.shape == source.shape
    assert decoded.tobytes() == np.asarray(source, dtype=decoded.dtype).tobytes()


def _within(decoded: np.ndarray, source: np.ndarray, bound: float) -> None:
    """Every sample within ``bound`` (plus a few ulps of the sample); non-finite samples kept as such."""
    finite = np.isfinite(source)
    assert np.array_equal(np.isfinite(decoded), finite)
    slack = BOUND_SLACK_ULPS * np.spacing(np.abs(source[finite]))
    assert (np.abs(decoded[finite] - source[finite]) <= bound + slack).all()


def _assert_same_parameters(decoded: dict, source: dict) -> None:
    """Same groups and parameters in the same order, same types, locks, descriptions and values."""
    assert list(decoded) == list(source)
    for group, content in source.items():
        assert list(decoded[group]) == list(content)
        assert decoded[group][METADATA] == content[METADATA]
        for name, p in content.items():
            if name == METADATA:
                continue
            q = decoded[group][name]
            assert (q["type"], q["description"], q["is_locked"]) == (p["type"], p["description"], p["is_locked"])
            if p["type"] == TYPE_CHAR:
                assert list(q["value"]) == list(p["value"])
            else:
                wanted = np.asarray(p["value"])
                assert q["value"].shape == wanted.shape
                assert q["value"].tobytes() == wanted.astype(q["value"].dtype).tobytes()


# --------------------------------------------------------------------------- lossless


def test_every_extra_survives_exactly():
    motion = _recording()
    decoded = _roundtrip(motion)
    _same_bits(decoded.extras.analogs, motion.extras.analogs)
    _same_bits(decoded.extras.residuals, motion.extras.residuals)
    _same_bits(decoded.extras.camera_masks, motion.extras.camera_masks)
    assert decoded.extras.camera_masks.dtype == np.uint8
    _assert_same_parameters(decoded.extras.parameters, motion.extras.parameters)


def test_lossless_analogs_use_every_channel_mode():
    """The four channels are coded lattice, float32, raw and dictionary (read by the reference decoder)."""
    data = bstcodec.encode(_recording(), rmse=POINT_RMSE)
    layout = reference_decoder.decode(data)["layout"]["analogs"]
    assert [mode for mode, *_ in layout] == [MODE_LATTICE, MODE_FLOAT32, MODE_RAW, MODE_DICTIONARY]


@st.composite
def _channels(draw) -> np.ndarray:
    """A mix of channels, each C3D integers times a scale, float32, float64 or few distinct values."""
    kinds = draw(st.lists(st.sampled_from(["lattice", "float32", "float64", "few"]), min_size=1, max_size=5))
    per_frame = draw(st.integers(1, 6))
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    n = FRAMES * per_frame
    rows = []
    for kind in kinds:
        if kind == "lattice":
            scale = draw(st.sampled_from([1.0, 0.5, 0.00305, 1e-6]))
            rows.append(rng.integers(-(2**15), 2**15, n) * scale)
        elif kind == "float32":
            rows.append(np.float32(rng.normal(0, draw(st.sampled_from([1e-3, 1.0, 1e6])), n)).astype(np.float64))
        elif kind == "float64":
            rows.append(rng.standard_cauchy(n))
        else:
            rows.append(np.float32(rng.choice(rng.normal(0, 10, 3), n)).astype(np.float64))
    return np.vstack(rows)


@given(analogs=_channels())
def test_lossless_analogs_roundtrip_bit_exact(analogs):
    motion = _recording()
    motion.extras.analogs = analogs
    motion.extras.parameters = {}
    _same_bits(_roundtrip(motion).extras.analogs, analogs)


def test_lossless_analogs_keep_the_sign_of_zero():
    motion = _recording()
    motion.extras.analogs = np.tile([0.0, -0.0, 1.0, 2.0], (1, FRAMES))
    _same_bits(_roundtrip(motion).extras.analogs, motion.extras.analogs)


@pytest.mark.parametrize("part", ["residuals", "camera_masks"])
def test_point_meta_survives_alone(part):
    motion = _recording()
    motion.extras = Extras(**{part: getattr(motion.extras, part)})
    decoded = _roundtrip(motion)
    _same_bits(getattr(decoded.extras, part), getattr(motion.extras, part))
    other = "camera_masks" if part == "residuals" else "residuals"
    assert getattr(decoded.extras, other) is None
    assert decoded.extras.analogs is None
    assert not decoded.extras.parameters


def test_extras_survive_lossless_and_max_error_points():
    motion = _recording()
    motion.points = np.float32(motion.points).astype(np.float64)
    for options in (dict(lossless=True), dict(max_error=1.0)):
        decoded = bstcodec.decode(bstcodec.encode(motion, **options))
        _same_bits(decoded.extras.analogs, motion.extras.analogs)
        _same_bits(decoded.extras.residuals, motion.extras.residuals)
        _assert_same_parameters(decoded.extras.parameters, motion.extras.parameters)


# --------------------------------------------------------------------------- lossy and drop


@given(
    seed=st.integers(0, 2**32 - 1),
    magnitude=st.sampled_from([1e-2, 1.0, 1e3, 1e5]),
    bound=st.sampled_from([1e-4, 1e-3, 0.05, 1.0]),
)
def test_lossy_analogs_within_the_bound(seed, magnitude, bound):
    rng = np.random.default_rng(seed)
    motion = _recording()
    source = rng.normal(0, magnitude, (3, FRAMES * PER_FRAME))
    motion.extras.analogs = source
    assume(np.abs(source).max() / bound < MAX_RANGE_RATIO)
    decoded = _roundtrip(motion, analogs="lossy", analog_error=bound).extras.analogs
    assert decoded.shape == source.shape
    _within(decoded, source, bound)


def test_lossy_analogs_never_exceed_the_bound():
    """Samples half-way between two lattice points: the error is the bound plus a rounding error."""
    bound = 1e-3
    motion = _recording()
    motion.extras.analogs = (np.arange(FRAMES * PER_FRAME)[None] + 0.5) * (2 * bound)
    decoded = _roundtrip(motion, analogs="lossy", analog_error=bound).extras.analogs
    assert np.abs(decoded - motion.extras.analogs).max() <= bound


@pytest.mark.filterwarnings("ignore::bstcodec.DataLossWarning")
def test_lossy_analogs_of_shared_recordings(shared_mocap):
    with_analogs = [m for m in map(bstcodec.read, shared_recordings()) if m.extras and m.extras.analogs is not None]
    if not with_analogs:
        pytest.skip(f"no shared recording in {shared_mocap} has analogs")
    for motion in with_analogs:
        decoded = _roundtrip(motion, analogs="lossy", analog_error=SHARED_ANALOG_ERROR).extras.analogs
        _within(decoded, motion.extras.analogs, SHARED_ANALOG_ERROR)


def test_drop_analogs_keeps_the_rest():
    motion = _recording()
    decoded = _roundtrip(motion, analogs="drop")
    assert decoded.extras.analogs is None
    _same_bits(decoded.extras.residuals, motion.extras.residuals)
    _same_bits(decoded.extras.camera_masks, motion.extras.camera_masks)
    _assert_same_parameters(decoded.extras.parameters, motion.extras.parameters)


def test_no_extras_decode_as_none():
    motion = _recording()
    motion.extras = None
    assert _roundtrip(motion).extras is None


# --------------------------------------------------------------------------- frame ranges


@pytest.mark.parametrize("options", [dict(rmse=POINT_RMSE, segment=4), dict(max_error=2.0, segment=4)], ids=str)
@pytest.mark.parametrize(("start", "stop"), [(0, 1), (3, 9), (5, FRAMES), (FRAMES - 1, FRAMES)])
def test_frame_range_cuts_extras_consistently(options, start, stop):
    motion = _recording(frames=FRAMES)
    data = bstcodec.encode(motion, **options)
    whole = bstcodec.decode(data)
    part = bstcodec.decode(data, frames=slice(start, stop))
    ex = motion.extras
    _same_bits(part.extras.analogs, ex.analogs[:, start * PER_FRAME : stop * PER_FRAME])
    _same_bits(part.extras.residuals, ex.residuals[start:stop])
    _same_bits(part.extras.camera_masks, ex.camera_masks[start:stop])
    _assert_same_parameters(part.extras.parameters, ex.parameters)
    assert part.points.shape == (stop - start, MARKERS, 3)
    np.testing.assert_allclose(part.points, whole.points[start:stop], rtol=0, atol=1e-9)
    assert part.first_frame == motion.first_frame + start


# --------------------------------------------------------------------------- options


@pytest.mark.parametrize(
    "options",
    [
        dict(analogs="lossy"),
        dict(analog_error=0.1),
        dict(analogs="lossless", analog_error=0.1),
        dict(analogs="drop", analog_error=0.1),
        dict(analogs="bogus"),
        dict(analogs="lossy", analog_error=0.0),
        dict(analogs="lossy", analog_error=-1.0),
        dict(analogs="lossy", analog_error=float("nan")),
        dict(analogs="lossy", analog_error=float("inf")),
        dict(analogs="lossy", analog_error=1e-300),
    ],
    ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()),
)
def test_bad_analog_options_are_usage_errors(options):
    with pytest.raises(bstcodec.UsageError):
        bstcodec.encode(_recording(), rmse=POINT_RMSE, **options)


def test_extras_of_another_type_are_refused_not_dropped():
    """What the codec cannot store is refused: it does not encode the points alone."""
    motion = _recording()
    motion.extras = {"analogs": motion.extras.analogs}
    with pytest.raises(bstcodec.InputError, match="Extras or None"):
        bstcodec.encode(motion, rmse=POINT_RMSE)


def test_bad_analog_error_is_refused_without_extras():
    motion = _recording()
    motion.extras = None
    with pytest.raises(bstcodec.UsageError):
        bstcodec.encode(motion, rmse=POINT_RMSE, analogs="lossy", analog_error=-1.0)


def test_analogs_not_a_whole_number_per_frame_are_refused():
    motion = _recording()
    motion.extras.analogs = np.zeros((2, FRAMES * PER_FRAME + 1))
    with pytest.raises(bstcodec.InputError):
        bstcodec.encode(motion, rmse=POINT_RMSE)


@pytest.mark.parametrize(
    "broken",
    [
        dict(analogs=np.zeros(FRAMES)),
        dict(parameters={"G": {"X": _param(TYPE_INT, ["not a number"])}}),
        dict(parameters={"G": {"X": {"type": TYPE_FLOAT}}}),
    ],
    ids=["1-D analogs", "text in an int parameter", "parameter without value"],
)
def test_malformed_extras_are_input_errors(broken):
    motion = _recording()
    motion.extras = Extras(**broken)
    with pytest.raises(bstcodec.InputError):
        bstcodec.encode(motion, rmse=POINT_RMSE)


# --------------------------------------------------------------------------- header events (evnt, format 1.1)


def _events(count: int = 3) -> HeaderEvents:
    times = np.zeros(MAX_HEADER_EVENTS, dtype=np.float32)
    times[:count] = np.linspace(0.1, 2.0, count)
    times[-1] = np.nan  # an unused slot's bits are kept too
    display = np.zeros(MAX_HEADER_EVENTS, dtype=np.uint8)
    display[:count] = 1
    labels = [b"RHS ", b"\xe9t\x00 ", b"STOP"][:count] + [b"    "] * (MAX_HEADER_EVENTS - count)
    return HeaderEvents(key=12345, count=count, times=times, display=display, labels=labels)


def _walk_motion(extras: Extras) -> bstcodec.Motion:
    rng = np.random.default_rng(7)
    pts = np.cumsum(rng.normal(0, 2, size=(FRAMES, MARKERS, 3)), axis=0)
    return bstcodec.Motion(pts, ["a", "b", "c"], 100.0, extras=extras)


def test_header_events_survive_the_codec_verbatim():
    events = _events()
    decoded = bstcodec.decode(bstcodec.encode(_walk_motion(Extras(events=events)), rmse=POINT_RMSE))
    assert decoded.extras.events == events
    assert decoded.extras.events.times.tobytes() == events.times.tobytes()  # NaN bits included


def test_header_events_survive_a_c3d_round_trip(tmp_path):
    import ezc3d

    events = _events()
    path = tmp_path / "events.c3d"
    bstcodec.write(_walk_motion(Extras(events=events)), path)
    assert bstcodec.read(path).extras.events == events
    header = ezc3d.c3d(str(path))["header"]["events"]
    assert header["events_time"][:3] == tuple(float(t) for t in events.times[:3])
    assert header["events_label"][0] == "RHS "


def test_an_all_zero_event_block_is_not_stored(tmp_path):
    path = tmp_path / "none.c3d"
    bstcodec.write(_walk_motion(Extras()), path)
    assert bstcodec.read(path).extras.events is None  # our writer's empty block reads as nothing
    empty = HeaderEvents(0, 0, np.zeros(MAX_HEADER_EVENTS), np.zeros(MAX_HEADER_EVENTS), [bytes(4)] * MAX_HEADER_EVENTS)
    data = bstcodec.encode(_walk_motion(Extras(events=empty)), rmse=POINT_RMSE)
    assert extras_module.HEADER_EVENTS not in {c.type for c in container.iter_chunks(data)}


@pytest.mark.parametrize("size", [0, 165, 167])
def test_a_malformed_event_chunk_is_refused(size):
    data = bstcodec.encode(_walk_motion(Extras(events=_events())), rmse=POINT_RMSE)
    chunks = [(c.type, c.payload) for c in container.iter_chunks(data) if c.type != container.END]
    broken = [(t, (p + b"\0" * size)[:size] if t == extras_module.HEADER_EVENTS else p) for t, p in chunks]
    with pytest.raises(bstcodec.FormatError, match="evnt"):
        bstcodec.decode(container.assemble(broken))


def test_header_events_must_be_header_events():
    with pytest.raises(bstcodec.InputError, match="HeaderEvents"):
        bstcodec.encode(_walk_motion(Extras(events={"count": 1})), rmse=POINT_RMSE)
    with pytest.raises(ValueError, match="18 times"):
        HeaderEvents(12345, 1, np.zeros(3), np.zeros(3), [b"    "] * 3)
