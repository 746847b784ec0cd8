"""The committed vectors of spec/vectors decode as their manifest says, by the
library and by the independent reference decoder written from the spec.

Points match to 1e-9 mm (bit for bit for the lossless vectors); analogs,
residuals and camera masks bit for bit; parameters exactly."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import bstcodec
from bstcodec.coding.entropy import TABLE_FILE
from tools import make_vectors

from . import reference_decoder

VECTORS = Path(__file__).resolve().parents[1] / "spec" / "vectors"
MANIFEST = json.loads((VECTORS / "manifest.json").read_text())
TOLERANCE_MM = 1e-9
SPEC_TABLE_SHA256 = "69901843149aab7041ff0f8b596651a7cff69ac04e3032815e54dc2e044ff0bf"
#: The extra data a vector's JSON may hold, as (JSON key, Extras attribute).
EXTRA_KEYS = ("analogs", "residuals", "camera_masks")
#: Channel modes (§12) and EXAC kinds (§14) the vectors must exercise.
ALL_MODES = {0, 1, 2, 3}
ALL_CODINGS = {0, 1, 2}
ALL_ORDERS = {0, 1, 2}
ALL_EXACT_KINDS = {0, 1, 2, 3}


def _expected(name: str) -> dict:
    exp = json.loads((VECTORS / name).read_text())
    pts = np.array(
        [[[np.nan if v is None else v for v in p] for p in f] for f in exp["points_mm"]], dtype=np.float64
    ).reshape(exp["frames"], exp["markers"], 3)
    exp["points"] = pts
    return exp


def _close(decoded: np.ndarray, expected: np.ndarray) -> None:
    assert decoded.shape == expected.shape
    assert np.array_equal(np.isnan(decoded), np.isnan(expected))
    ok = ~np.isnan(expected)
    np.testing.assert_allclose(decoded[ok], expected[ok], rtol=0, atol=TOLERANCE_MM)


def _points(decoded: np.ndarray, exp: dict) -> None:
    """1e-9 mm, or float64 equality for the lossless vectors."""
    if exp.get("points_exact"):
        assert np.array_equal(decoded, exp["points"], equal_nan=True)
    else:
        _close(decoded, exp["points"])


def _bit_exact(decoded, expected: list, dtype) -> None:
    wanted = np.array(expected, dtype=dtype)
    assert decoded is not None
    assert decoded.dtype == wanted.dtype
    assert decoded.shape == wanted.shape
    assert decoded.tobytes() == wanted.tobytes()


def _dtype(key: str):
    return np.uint8 if key == "camera_masks" else np.float64


def _library_extras(motion: bstcodec.Motion) -> dict:
    """The extras of a decoded Motion, in the JSON's terms."""
    from tools.make_vectors import events_json, parameters_json

    ex = motion.extras
    if ex is None:
        return {}
    out = {key: getattr(ex, key) for key in EXTRA_KEYS if getattr(ex, key) is not None}
    if ex.parameters:
        out["parameters"] = parameters_json(ex.parameters)
    if ex.events is not None:
        out["header_events"] = events_json(ex.events)
    return out


#: Extras a C3D layout vector holds as CLAY fields (the C3D's 4th words), not in PMET.
LAYOUT_HELD = ("residuals", "camera_masks")


def _check_extras(found: dict, exp: dict) -> None:
    """Present exactly when expected; bit-exact arrays, equal parameters."""
    for key in EXTRA_KEYS:
        if key in LAYOUT_HELD and "source_c3d_sha256" in exp:
            continue  # CLAY's fields: checked in the written C3D (test_layout_vector_gives_its_c3d_back)
        assert (key in found) == (key in exp), key
        if key in exp:
            _bit_exact(np.asarray(found[key]), exp[key], _dtype(key))
    assert found.get("parameters") == exp.get("parameters")
    assert found.get("header_events") == exp.get("header_events")


VALID = [e for e in MANIFEST if e["valid"]]
INVALID = [e for e in MANIFEST if not e["valid"]]


@pytest.mark.parametrize("entry", VALID, ids=[e["file"] for e in VALID])
def test_library_decodes_vector(entry):
    exp = _expected(entry["expected"])
    motion = bstcodec.decode((VECTORS / entry["file"]).read_bytes())
    _points(motion.points, exp)
    assert motion.labels == exp["labels"]
    assert motion.rate == exp["rate"]
    assert motion.first_frame == exp["first_frame"]
    assert motion.units == exp["units"]
    _check_extras(_library_extras(motion), exp)


@pytest.mark.parametrize("entry", VALID, ids=[e["file"] for e in VALID])
def test_reference_decoder_decodes_vector(entry):
    exp = _expected(entry["expected"])
    out = reference_decoder.decode((VECTORS / entry["file"]).read_bytes())
    _points(out["points"], exp)
    assert out["labels"] == exp["labels"]
    assert out["first_frame"] == exp["first_frame"]
    assert out["rate"] == exp["rate"]
    assert out["units"] == exp["units"]
    if "stored_source" in out:  # §19: the C3D itself (its values read by the c3d package)
        assert hashlib.sha256(out["stored_source"]).hexdigest() == exp["source_c3d_sha256"]
        return
    if "source_c3d_sha256" in exp:  # its parameters and 4th words are CLAY's prefix and fields, read as bytes
        assert "source_layout" in out and "parameters" not in out
        return
    _check_extras(out, exp)


@pytest.mark.parametrize("entry", INVALID, ids=[e["file"] for e in INVALID])
def test_library_refuses_invalid_vector(entry):
    with pytest.raises(bstcodec.FormatError):
        bstcodec.decode((VECTORS / entry["file"]).read_bytes())


@pytest.mark.parametrize("entry", INVALID, ids=[e["file"] for e in INVALID])
def test_reference_decoder_refuses_invalid_vector(entry):
    with pytest.raises(ValueError):
        reference_decoder.decode((VECTORS / entry["file"]).read_bytes())


def test_vectors_cover_every_channel_mode_and_exact_kind():
    """Every channel mode, coding and prediction order, a held channel, and every EXAC kind with positions listed."""
    channels, exact = [], []
    for entry in VALID:
        layout = reference_decoder.decode((VECTORS / entry["file"]).read_bytes())["layout"]
        channels += [c for key in EXTRA_KEYS for c in layout.get(key, [])]
        exact += [layout["exact"]] if "exact" in layout else []
    assert {mode for mode, _, _, _ in channels} == ALL_MODES
    assert {coding for mode, coding, _, _ in channels if mode != 2} == ALL_CODINGS
    assert {order for mode, _, order, _ in channels if mode != 2} == ALL_ORDERS
    assert any(hold > 1 for _, _, _, hold in channels)
    assert {kind for kind, n in exact if n > 0} == ALL_EXACT_KINDS


def test_vectors_cover_every_label_coding_both_stored_filters_and_both_level_predictions():
    """LABL codings 0, 1 and 2 (§5), FILE filters 0 and 1 (§19) and MODL's level predictions (flag bit 2
    clear and set, §6), each in some valid vector."""
    from bstcodec.format import stored

    label_codings, filters, axis = set(), set(), set()
    for entry in VALID:
        data = (VECTORS / entry["file"]).read_bytes()
        found = {c.type: c.payload for c in bstcodec.format.container.iter_chunks(data)}
        if stored.is_stored(data):
            filters.add(found[stored.STORED][0])
        elif int.from_bytes(found["HEAD"][:2], "little") >= 6:
            label_codings.add(found["LABL"][0])
            axis.add(bool(found["MODL"][1] & bstcodec.format.values.FLAG_AXIS_LEVELS))
    assert label_codings == {0, 1, 2} and filters == {0, 1} and axis == {False, True}


def test_token_tables_are_the_spec_tables():
    spec_copy = VECTORS.parent / "token_weights.csv"
    assert hashlib.sha256(spec_copy.read_bytes()).hexdigest() == SPEC_TABLE_SHA256
    assert TABLE_FILE.read_bytes() == spec_copy.read_bytes()


def test_encoder_is_deterministic():
    """Same input and options give the same bytes: three encodes, on one thread and on two (the parts
    a computation is split into depend on its size, never on the threads)."""
    from tools import make_vectors

    case = make_vectors.cases()[1]
    first = bstcodec.encode(case["motion"], **case["options"])
    bstcodec.threads.set_threads(1)
    try:
        one_thread = bstcodec.encode(case["motion"], **case["options"])
    finally:
        bstcodec.threads.set_threads(None)
    assert one_thread == first == bstcodec.encode(case["motion"], **case["options"])


def test_encoder_reproduces_the_vector_up_to_float_rounding():
    """The encoder writes the committed vector again, bit for bit where the float64 arithmetic is the
    vector writer's. Elsewhere (other BLAS kernels: OpenBLAS picks them by CPU) the last bits of
    the analysis differ, and so may the steps found (within the range that quantises to
    the same coefficients) and the stored errors: the file must then keep the vector's layout, size
    (to 2%) and budget."""
    from tools import make_vectors

    case = make_vectors.cases()[1]
    data = bstcodec.encode(case["motion"], **case["options"])
    vector = (VECTORS / "pca-segments.bst").read_bytes()
    if data == vector:
        return
    chunks = {c.type: bytes(c.payload) for c in bstcodec.format.container.iter_chunks(data)}
    wanted = {c.type: bytes(c.payload) for c in bstcodec.format.container.iter_chunks(vector)}
    assert list(chunks) == list(wanted)
    assert all(chunks[t] == wanted[t] for t in ("HEAD", "LABL", "MASK"))
    got, want = bstcodec.format.bitstream.read(data).coded, bstcodec.format.bitstream.read(vector).coded
    assert (got.ks, got.shape.kind, list(got.segment_lengths)) == (want.ks, want.shape.kind, list(want.segment_lengths))
    assert abs(len(data) - len(vector)) <= 0.02 * len(vector)
    rmse = bstcodec.error_of(case["motion"], bstcodec.decode(data))[0]
    assert rmse <= case["options"]["rmse"]


@pytest.mark.parametrize("major", [2, 6, 7])
@pytest.mark.parametrize("name", ["pca-segments", "identity-runs", "pca-groups", "lossless-float32"])
def test_an_older_file_decodes_as_before(name, major):
    """Format 3.0 only adds COPY and SHAP kind 3: a 2.0 file without them decodes to the same values, both
    decoders; so do a 6.0 file (a CRC per chunk, f64 steps: §2, §16) and a 7.0 one (4-letter types, a u16
    version, stat's encoder as one text)."""
    from bstcodec.apps import info

    data = make_vectors.as_major((VECTORS / f"{name}.bst").read_bytes(), major)
    expected = _expected(f"{name}.json")["points"]
    assert info.summary(data)["format_version"] == f"{major}.0"
    np.testing.assert_allclose(bstcodec.decode(data).points, expected, atol=TOLERANCE_MM)
    np.testing.assert_allclose(reference_decoder.decode(data)["points"], expected, atol=TOLERANCE_MM)


@pytest.mark.parametrize("entry", [e for e in VALID if "source_c3d_sha256" in _expected(e["expected"])])
def test_layout_vector_gives_its_c3d_back(entry, tmp_path):
    """CLAY (§18): the library writes the source C3D back byte for byte; the reference decoder reads
    the chunk's stored parts (the prediction of the other words needs a C3D writer)."""
    import warnings

    from bstcodec.io import c3d

    exp = _expected(entry["expected"])
    data = (VECTORS / entry["file"]).read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        c3d.write_c3d(bstcodec.decode(data), tmp_path / "out.c3d")
    written = (tmp_path / "out.c3d").read_bytes()
    assert len(written) == exp["source_c3d_bytes"]
    assert hashlib.sha256(written).hexdigest() == exp["source_c3d_sha256"]
    out = reference_decoder.decode(data)
    if "stored_source" in out:
        assert out["stored_source"] == written
        return
    layout = out["source_layout"]
    assert layout["flags"] & 1 and layout["tail"].endswith(b"tail\x01\x02")
