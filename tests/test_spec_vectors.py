"""The committed vectors of spec/vectors decode as their manifest says, by the
library and by the independent reference decoder written from the spec."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

import bstcodec
from bstcodec.entropy import TABLE_FILE

from . import reference_decoder

VECTORS = Path(__file__).resolve().parents[1] / "spec" / "vectors"
MANIFEST = json.loads((VECTORS / "manifest.json").read_text())
TOLERANCE_MM = 1e-9
SPEC_TABLE_SHA256 = "69901843149aab7041ff0f8b596651a7cff69ac04e3032815e54dc2e044ff0bf"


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


VALID = [e for e in MANIFEST if e["valid"]]
INVALID = [e for e in MANIFEST if not e["valid"]]


@pytest.mark.parametrize("entry", VALID, ids=[e["file"] for e in VALID])
def test_library_decodes_vector(entry):
    exp = _expected(entry["expected"])
    motion = bstcodec.decode((VECTORS / entry["file"]).read_bytes())
    _close(motion.points, exp["points"])
    assert motion.labels == exp["labels"]
    assert motion.rate == exp["rate"]
    assert motion.first_frame == exp["first_frame"]
    assert motion.units == exp["units"]


@pytest.mark.parametrize("entry", VALID, ids=[e["file"] for e in VALID])
def test_reference_decoder_decodes_vector(entry):
    exp = _expected(entry["expected"])
    out = reference_decoder.decode((VECTORS / entry["file"]).read_bytes())
    _close(out["points"], exp["points"])
    assert out["labels"] == exp["labels"]
    assert out["first_frame"] == exp["first_frame"]


@pytest.mark.parametrize("entry", INVALID, ids=[e["file"] for e in INVALID])
def test_invalid_vector_is_refused(entry):
    data = (VECTORS / entry["file"]).read_bytes()
    with pytest.raises(bstcodec.FormatError):
        bstcodec.decode(data)
    with pytest.raises(ValueError):
        reference_decoder.decode(data)


def test_token_tables_are_the_spec_tables():
    spec_copy = VECTORS.parent / "token_weights.csv"
    assert hashlib.sha256(spec_copy.read_bytes()).hexdigest() == SPEC_TABLE_SHA256
    assert TABLE_FILE.read_bytes() == spec_copy.read_bytes()


def test_encoder_is_deterministic():
    """Same input and options give the same bytes (the vectors are reproducible)."""
    from tools import make_vectors

    case = make_vectors.cases()[1]
    assert bstcodec.encode(case["motion"], **case["options"]) == (VECTORS / "pca-segments.bst").read_bytes()
