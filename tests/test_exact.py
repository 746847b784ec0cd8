"""``--lossless`` and ``--max-error`` through the API (``bstcodec.encode`` / ``decode``).

Lossless must give back the source's values bit for bit (float64 equality of
every valid coordinate) on the bundled samples, every shared recording and
generated float32 or lattice motions; a maximum error must hold on every
valid sample, alone or with an RMSE budget.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

import bstcodec
from bstcodec.extras import Extras
from bstcodec.format import container
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE
from tools import make_vectors

from . import reference_decoder
from .conftest import shared_recordings
from .strategies import motions

#: EXAC kinds (spec §14): what a lossless file of each bundled sample must use.
KIND_LATTICE, KIND_FLOAT32, KIND_MAX_ERROR, KIND_FLOAT32_LATTICE = 0, 1, 2, 3
SAMPLE_KINDS = [(DEMO_SAMPLE, KIND_LATTICE), (SMALL_SAMPLE, KIND_FLOAT32)]
#: Small generated motions (the encoder tries several layers per lossless or max-error
#: file); the number of examples is the hypothesis profile's (tests/conftest.py).
MAX_FRAMES, MAX_MARKERS = 150, 8
#: C3D-like point scales (mm per integer step); float32 values as a C3D stores them.
POINT_SCALES = [0.1, float(np.float32(1 / 12)), 0.5, float(np.float32(0.14490029))]
BOUNDS_MM = [0.05, 0.3, 1.0, 5.0]
#: The spec's vector of EXAC kind 3 (format 5.0).
VECTOR_FLOAT32_LATTICE = Path(__file__).resolve().parents[1] / "spec" / "vectors" / "lossless-float32-lattice.bst"
#: Slack for comparing our own distance computation with the encoder's (last-bit rounding).
DISTANCE_SLACK = 1 + 1e-12


def _exact_kind(data: bytes) -> int | None:
    """The kind byte of the file's EXAC chunk, None without one."""
    for chunk in container.iter_chunks(data):
        if chunk.type == "EXAC":
            return chunk.payload[0]
    return None


def _assert_lossless(source: bstcodec.Motion, decoded: bstcodec.Motion) -> None:
    """Same valid samples, every valid coordinate equal as a float64, missing ones NaN."""
    valid = source.valid()
    assert np.array_equal(decoded.valid(), valid)
    assert np.array_equal(decoded.points[valid], source.points[valid])
    assert np.isnan(decoded.points[~valid]).all()


def _worst_distance(source: bstcodec.Motion, decoded: bstcodec.Motion) -> float:
    valid = source.valid()
    if not valid.any():
        return 0.0
    return float(np.linalg.norm(decoded.points[valid] - source.points[valid], axis=1).max())


# --------------------------------------------------------------------------- lossless


@pytest.mark.parametrize(("path", "kind"), SAMPLE_KINDS, ids=[p.name for p, _ in SAMPLE_KINDS])
def test_lossless_is_exact_on_bundled_samples(path, kind):
    source = bstcodec.read(path)
    data = bstcodec.encode(source, lossless=True)
    decoded = bstcodec.decode(data)
    _assert_lossless(source, decoded)
    assert _exact_kind(data) == kind
    for name in ("residuals", "camera_masks"):
        original = getattr(source.extras, name)
        if original is not None:
            assert getattr(decoded.extras, name).tobytes() == original.tobytes()


@pytest.mark.skipif(not shared_recordings(), reason="../shared/data/mocap is not available on this machine")
@pytest.mark.filterwarnings("ignore::bstcodec.DataLossWarning")
@pytest.mark.parametrize("path", shared_recordings(), ids=lambda p: p.name)
def test_lossless_is_exact_on_every_shared_recording(path):
    """(One test per recording, so that the test workers share them out.)"""
    source = bstcodec.read(path)
    _assert_lossless(source, bstcodec.decode(bstcodec.encode(source, lossless=True, analogs="drop")))


def _float32_copy(motion: bstcodec.Motion) -> bstcodec.Motion:
    """The motion as a float C3D would hold it: float32 values in its own units."""
    factor = 1000.0 if motion.units == "m" else 1.0
    pts = (motion.points / factor).astype(np.float32).astype(np.float64) * factor
    return bstcodec.Motion(pts, motion.labels, motion.rate, motion.first_frame, motion.units)


@given(motion=motions(max_frames=MAX_FRAMES, max_markers=MAX_MARKERS))
def test_lossless_float32_motion_is_exact(motion):
    source = _float32_copy(motion)
    data = bstcodec.encode(source, lossless=True)
    _assert_lossless(source, bstcodec.decode(data))
    if source.valid().any():
        assert _exact_kind(data) == KIND_FLOAT32


@given(motion=motions(max_frames=MAX_FRAMES, max_markers=MAX_MARKERS), scale=st.sampled_from(POINT_SCALES))
def test_lossless_lattice_motion_is_exact(motion, scale):
    """Integers times POINT:SCALE (in the motion's units), as an integer C3D stores them."""
    factor = 1000.0 if motion.units == "m" else 1.0
    # + 0.0 turns -0.0 into 0.0: an integer C3D stores int16 0, which reads as +0.0
    pts = (np.round(motion.points / factor / scale) + 0.0) * scale * factor
    params = {"POINT": {"SCALE": {"type": 4, "description": "", "is_locked": False, "value": np.array([scale])}}}
    source = bstcodec.Motion(pts, motion.labels, motion.rate, motion.first_frame, motion.units, Extras(params))
    decoded = bstcodec.decode(bstcodec.encode(source, lossless=True))
    _assert_lossless(source, decoded)


@given(motion=motions(max_frames=MAX_FRAMES, max_markers=MAX_MARKERS), scale=st.sampled_from(POINT_SCALES))
def test_lossless_float32_lattice_motion_is_exact(motion, scale):
    """float32 of integers times |POINT:SCALE|, SCALE negative, as a float C3D converted from an integer one."""
    factor = 1000.0 if motion.units == "m" else 1.0
    lattice = (np.round(motion.points / factor / scale) + 0.0) * scale
    pts = lattice.astype(np.float32).astype(np.float64) * factor
    params = {"POINT": {"SCALE": {"type": 4, "description": "", "is_locked": False, "value": np.array([-scale])}}}
    source = bstcodec.Motion(pts, motion.labels, motion.rate, motion.first_frame, motion.units, Extras(params))
    data = bstcodec.encode(source, lossless=True)
    _assert_lossless(source, bstcodec.decode(data))
    if source.valid().any():
        kind = _exact_kind(data) & 0x7F
        assert kind == KIND_FLOAT32_LATTICE
        decoded = reference_decoder.decode(data)
        assert np.array_equal(decoded["points"][source.valid()], source.points[source.valid()])


def test_float32_lattice_beats_float32_residuals():
    """Kind 3 codes a float C3D's lattice in lattice steps: far fewer bytes than float32 steps (kind 1)."""
    rng = np.random.default_rng(3)
    scale = float(np.float32(1 / 12))
    walk = np.cumsum(rng.normal(0, 2, (200, 6, 3)), axis=0) + rng.normal(0, 300, (1, 6, 3))
    pts = (np.round(walk / scale) * scale).astype(np.float32).astype(np.float64)
    labels = [f"m{i}" for i in range(6)]
    negative = {"type": 4, "description": "", "is_locked": False, "value": np.array([-scale])}
    as_lattice = Extras({"POINT": {"SCALE": negative}})
    lattice = bstcodec.encode(bstcodec.Motion(pts, labels, 100.0, extras=as_lattice), lossless=True)
    plain = bstcodec.encode(bstcodec.Motion(pts, labels, 100.0), lossless=True)
    assert _exact_kind(lattice) == KIND_FLOAT32_LATTICE and _exact_kind(plain) == KIND_FLOAT32
    assert len(lattice) < 0.7 * len(plain)


def test_float32_lattice_is_refused_in_a_major_4_file():
    """EXAC kind 3 came with format 5.0: in a 4.x file both decoders refuse it."""
    data = make_vectors.as_major(VECTOR_FLOAT32_LATTICE.read_bytes(), 4)
    assert "EXAC" in {c.type for c in container.iter_chunks(data)}
    with pytest.raises(bstcodec.FormatError, match="kind 3"):
        bstcodec.decode(data)
    with pytest.raises(ValueError):
        reference_decoder.decode(data)


def test_lossless_mean_at_the_symbol_limit_is_exact():
    """Means of +-peak quantised at the finest step: their differences (what SHAP stores) still fit a symbol.

    Hypothesis found this one: the mean step made 500 mm into 2**30 and -500 into -2**30, whose
    difference 2**31 was one more than the largest symbol.
    """
    pts = np.array([[[0.0, 0.0, 500.0], [0.0, -500.0, 0.0], [500.0, 500.0, -500.0]]])
    params = {"POINT": {"SCALE": {"type": 4, "description": "", "is_locked": False, "value": np.array([0.5])}}}
    source = bstcodec.Motion(pts, ["a", "b", "c"], 30.0, units="m", extras=Extras(params))
    _assert_lossless(source, bstcodec.decode(bstcodec.encode(source, lossless=True)))


def test_lossless_refuses_a_negative_zero_it_cannot_store():
    """-0.0 on an integer lattice is no integer C3D's value: refused, not silently made +0.0."""
    pts = np.array([[[100.0, -0.0, 300.0], [300.0, -400.0, 200.0]]])
    params = {"POINT": {"SCALE": {"type": 4, "description": "", "is_locked": False, "value": np.array([0.1])}}}
    with pytest.raises(bstcodec.InputError):
        bstcodec.encode(bstcodec.Motion(pts, ["a", "b"], 30.0, units="m", extras=Extras(params)), lossless=True)


def test_lossless_refuses_other_float64_values():
    """Neither float32 nor integers times POINT:SCALE: nothing exact to reproduce."""
    rng = np.random.default_rng(7)
    source = bstcodec.Motion(rng.normal(0, 300, (20, 3, 3)), ["a", "b", "c"], 100.0)
    with pytest.raises(bstcodec.InputError):
        bstcodec.encode(source, lossless=True)


def test_lossless_frame_range_is_exact():
    source = bstcodec.read(DEMO_SAMPLE)
    data = bstcodec.encode(source, lossless=True, segment=64)
    part = bstcodec.decode(data, frames=slice(100, 300))
    cut = bstcodec.Motion(source.points[100:300], source.labels, source.rate)
    _assert_lossless(cut, part)
    assert part.first_frame == source.first_frame + 100


# --------------------------------------------------------------------------- maximum error


@given(
    motion=motions(max_frames=MAX_FRAMES, max_markers=MAX_MARKERS),
    bound=st.sampled_from(BOUNDS_MM),
    rmse_share=st.sampled_from([None, 0.3, 0.8, 3.0]),
)
def test_max_error_holds_on_every_valid_sample(motion, bound, rmse_share):
    """Alone, or with an RMSE budget below or above the bound."""
    options = {} if rmse_share is None else {"rmse": bound * rmse_share}
    decoded = bstcodec.decode(bstcodec.encode(motion, max_error=bound, **options))
    assert _worst_distance(motion, decoded) <= bound * DISTANCE_SLACK
    if rmse_share is not None:
        rmse, _ = bstcodec.error_of(motion, decoded)
        assert rmse <= bound * rmse_share * DISTANCE_SLACK
    assert np.array_equal(decoded.valid(), motion.valid())


def test_max_error_on_bundled_sample_with_units():
    """A string bound with a unit, on a real recording."""
    source = bstcodec.read(SMALL_SAMPLE)
    decoded = bstcodec.decode(bstcodec.encode(source, max_error="0.05cm"))
    assert _worst_distance(source, decoded) <= 0.5 * DISTANCE_SLACK


# --------------------------------------------------------------------------- options


@pytest.mark.parametrize(
    "options",
    [
        dict(lossless=True, rmse=1.0),
        dict(lossless=True, bytes=10_000),
        dict(lossless=True, max_error=1.0),
        dict(max_error=1.0, bytes=10_000),
        dict(max_error=0),
        dict(max_error="-2mm"),
        dict(max_error=float("nan")),
        dict(max_error="3 furlongs"),
    ],
    ids=lambda o: ",".join(f"{k}={v}" for k, v in o.items()),
)
def test_bad_exactness_options_are_usage_errors(options):
    motion = bstcodec.Motion(np.ones((4, 1, 3)), ["a"], 100.0)
    with pytest.raises(bstcodec.UsageError):
        bstcodec.encode(motion, **options)


# --------------------------------------------------------------------------- any float32 (issue 27)

#: Adversarial recordings: every float32 bit pattern (denormals, -0.0, ±3.4e38, values either side
#: of zero); NaN and infinities are missing samples.
ANY_FLOAT32 = hnp.arrays(
    np.uint32, st.tuples(st.integers(1, 40), st.integers(1, 4), st.just(3)), elements=st.integers(0, 2**32 - 1)
)


def _bits(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64).view(np.uint64)


@given(words=ANY_FLOAT32)
def test_lossless_never_refuses_float32_values(words):
    with np.errstate(invalid="ignore"):  # (a signalling NaN's cast warns)
        values = words.view(np.float32).astype(np.float64)
    values[~np.isfinite(values).all(axis=-1)] = np.nan
    source = bstcodec.Motion(values, [f"m{i}" for i in range(values.shape[1])], 100.0)
    data = bstcodec.encode(source, lossless=True)
    decoded = bstcodec.decode(data)
    valid = source.valid()
    assert np.array_equal(decoded.valid(), valid)
    assert np.array_equal(_bits(decoded.points[valid]), _bits(source.points[valid]))  # -0.0 stays -0.0
    # (Not compared with the reference decoder here: near 0 mm, within about 1e-4 of the largest
    # coordinate, a float32 prediction depends on the decoder's rounding of x; spec §14.)


def test_one_huge_sample_is_still_lossless():
    """One frame, one marker at 3.9e13 mm (hypothesis found it): the mean's float32 step alone misses
    every layer of the lossless list; the encoder falls back to a coarse layer and EXAC's escapes
    carry the residuals (codec.LOSSLESS_FALLBACK_FACTOR) instead of refusing."""
    values = np.array([[[3.86327191e13, 0.0, 0.0]]], dtype=np.float32).astype(np.float64)
    source = bstcodec.Motion(values, ["m0"], 100.0)
    data = bstcodec.encode(source, lossless=True)
    assert np.array_equal(_bits(bstcodec.decode(data).points), _bits(values))
    assert np.array_equal(_bits(reference_decoder.decode(data)["points"]), _bits(values))


def test_float32_coordinates_across_zero_are_escaped():
    """Coordinates that spread over every decade (one sample at ±3e38 mm): the lossy layer cannot
    follow the small ones, whose residuals are escaped (EXAC kind bit 7) instead of refused."""
    rng = np.random.default_rng(3)
    t = np.linspace(0, 2, 300)[:, None, None]
    values = (np.sin(5 * t + np.arange(4)[None, :, None]) * 2 + rng.normal(0, 0.5, (300, 4, 3))).astype(np.float32)
    values[10, 1] = [3e38, -3e38, 1e-45]
    source = bstcodec.Motion(values.astype(np.float64), ["a", "b", "c", "d"], 100.0)
    data = bstcodec.encode(source, lossless=True)
    assert _exact_kind(data) == KIND_FLOAT32 | 0x80
    assert np.array_equal(_bits(bstcodec.decode(data).points), _bits(source.points))


def test_both_decoders_read_escapes():
    """A layer on the other side of zero (ordered float32 residuals beyond 2^31): the library's EXAC
    reader and the reference decoder's give the source back from the same escaped payload."""
    from bstcodec.model import exact

    rng = np.random.default_rng(5)
    source = rng.normal(0, 500.0, (50, 3, 3)).astype(np.float32).astype(np.float64)
    layer = -source
    valid = np.ones(source.shape[:2], dtype=bool)
    payload = exact.lossless_payload(source, layer, valid, 1.0, exact.KIND_FLOAT32, 0.0)
    assert payload[0] == exact.KIND_FLOAT32 | exact.ESCAPES
    assert np.array_equal(_bits(exact.apply(payload, 0, layer, valid, 1.0)), _bits(source))
    reference, _ = reference_decoder.apply_exact(payload, layer, valid, 1.0)
    assert np.array_equal(_bits(reference), _bits(source))
    with pytest.raises(bstcodec.FormatError):  # an escape flag on a payload without escapes
        exact.apply(payload[:1] + exact.lossless_payload(source, source, valid, 1.0, 1, 0.0)[1:], 0, source, valid, 1.0)
