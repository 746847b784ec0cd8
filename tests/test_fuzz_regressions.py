"""Inputs found by the fuzz harness (``tools/fuzz/``) and by review: each must be refused cleanly.

Every file of ``tests/fuzz_regressions/`` is decoded with warnings turned into
errors; the decode must raise a :class:`bstcodec.BstError` or return a
well-formed Motion (some hostile files are valid: once fixed, a 65535-marker
identity-basis file simply decodes) within ``oracle.TIME_LIMIT_S``, and its
traced memory peak must stay within ``oracle.memory_bound`` (64 x input size +
64 MiB).

The files marked ``xfail(strict=True)`` still break the decoder; the reason
names the fix (see ``tests/fuzz_regressions/README.md``). Remove the mark when
the fix lands: a strict xfail that starts passing fails the suite.
"""

from __future__ import annotations

import contextlib
import warnings
from pathlib import Path

import numpy as np
import pytest

import bstcodec
from tools.fuzz import oracle

HERE = Path(__file__).resolve().parent / "fuzz_regressions"
VECTORS = Path(__file__).resolve().parents[1] / "spec" / "vectors"

#: File -> why it currently fails (None: it passes today).
XFAIL: dict[str, str] = {}
#: Files that decode (legitimately) to a Motion, and their (F, P).
DECODES: dict[str, tuple[int, int]] = {"expansion-all-missing.bst": (20, 65535)}
#: Float64 arrays of the decoded size a decode may hold at once (output, mask, temporaries).
DECODED_COPIES = 4


def _files() -> list:
    params = []
    for path in sorted(HERE.glob("*.bst")):
        if path.name in DECODES:
            continue
        marks = [pytest.mark.xfail(strict=True, reason=XFAIL[path.name])] if path.name in XFAIL else []
        params.append(pytest.param(path, id=path.stem, marks=marks))
    return params


@pytest.fixture(scope="module", autouse=True)
def compiled_kernels() -> None:
    """Decode the spec's vectors first: the time limit is the decode's, not numba's first compile
    of the kernels (seconds, when this module runs alone after the kernels changed)."""
    for path in sorted(VECTORS.glob("*.bst")):
        with contextlib.suppress(bstcodec.BstError):  # vectors of refused files compile the kernels too
            bstcodec.decode(path.read_bytes())


def test_every_regression_file_is_listed():
    """A new file needs a decision: expected to pass, to decode, or xfail with a reason."""
    names = {p.name for p in HERE.glob("*.bst")}
    assert names, "no regression files"
    assert set(XFAIL) <= names and set(DECODES) <= names


@pytest.mark.parametrize("path", _files())
def test_regression_file_is_handled_cleanly(path: Path):
    data = path.read_bytes()
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        outcome, peak = oracle.run_decode_traced(data)
    assert not outcome.is_finding, f"{outcome.signature}: {outcome.detail}"
    if outcome.kind == "refused":
        assert isinstance(outcome.error, bstcodec.BstError)
    else:  # hostile but valid: the Motion was checked well-formed (finite valid samples, shapes)
        assert outcome.kind == "decoded"
    assert peak <= oracle.memory_bound(len(data))


def test_all_missing_expansion_stays_within_the_design_bound():
    """Spec §4 lets 216 bytes declare 3.9 million NaN coordinates; memory is bounded by that output size."""
    data = (HERE / "expansion-all-missing.bst").read_bytes()
    frames, markers = DECODES["expansion-all-missing.bst"]
    motion = bstcodec.decode(data)
    assert motion.points.shape == (frames, markers, 3)
    assert np.isnan(motion.points).all()
    outcome, peak = oracle.run_decode_traced(data)
    assert outcome.kind in ("decoded", "finding")  # "finding" here means only: above 64 x size + 64 MiB
    assert peak <= oracle.MEMORY_BASE_BYTES + DECODED_COPIES * 8 * motion.points.size
