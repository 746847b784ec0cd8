"""The property every input must satisfy, and how a violation is named.

``bstcodec.decode(data)`` must, within :data:`TIME_LIMIT_S` and
:func:`memory_bound` bytes, either

* return a well-formed :class:`bstcodec.Motion` (``(F, P, 3)`` float64, one
  label per marker, every sample either fully NaN (missing) or fully finite),
  or
* raise a :class:`bstcodec.BstError`,

and emit no warning (the CLI would print it as an extra stderr line). Anything
else is a *finding*, identified by a short signature so that one bug found a
thousand times is reported once.
"""

from __future__ import annotations

import time
import traceback
import tracemalloc
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

import bstcodec

#: A decode slower than this is a finding (seconds).
TIME_LIMIT_S = 1.0
#: Memory a decode may use whatever its input: interpreter noise, numpy temporaries.
MEMORY_BASE_BYTES = 64 << 20
#: ...plus this many bytes per input byte.
MEMORY_PER_INPUT_BYTE = 64
_PACKAGE_DIR = str(Path(bstcodec.__file__).resolve().parent)


def memory_bound(n_bytes: int) -> int:
    """Largest peak memory (bytes) a decode of ``n_bytes`` of input may use: 64 x size + 64 MiB."""
    return MEMORY_BASE_BYTES + MEMORY_PER_INPUT_BYTE * n_bytes


@dataclass
class Outcome:
    """What one decode did.

    ``kind`` is ``"decoded"``, ``"refused"`` (a BstError) or ``"finding"``;
    ``signature`` names a finding (exception type and innermost bstcodec frame,
    or ``slow``/``memory``/``warning``/``malformed``); ``detail`` is a one-line
    description.
    """

    kind: str
    seconds: float
    signature: str = ""
    detail: str = ""
    error: BaseException | None = None

    @property
    def is_finding(self) -> bool:
        return self.kind == "finding"


def exception_signature(exc: BaseException) -> str:
    """``Type@file:line`` of the innermost frame inside the bstcodec package (else the innermost frame)."""
    frames = traceback.extract_tb(exc.__traceback__)
    ours = [f for f in frames if f.filename.startswith(_PACKAGE_DIR)]
    frame = (ours or frames or [None])[-1]
    where = f"{Path(frame.filename).name}:{frame.lineno}" if frame else "?"
    return f"{type(exc).__name__}@{where}"


def motion_problem(motion: object) -> str:
    """Why a decoded value is not a well-formed Motion ("" when it is)."""
    if not isinstance(motion, bstcodec.Motion):
        return f"decode returned {type(motion).__name__}"
    pts = motion.points
    if pts.dtype != np.float64 or pts.ndim != 3 or pts.shape[2] != 3:
        return f"points have dtype {pts.dtype} and shape {pts.shape}"
    if len(motion.labels) != pts.shape[1]:
        return f"{len(motion.labels)} labels for {pts.shape[1]} markers"
    nan = np.isnan(pts)
    if (nan.any(axis=2) != nan.all(axis=2)).any():
        return "a sample is partly NaN"
    if not np.isfinite(pts[~nan]).all():
        return "a valid sample is not finite"
    return ""


def run_decode(data: bytes, frames: slice | None = None) -> Outcome:
    """Decode ``data`` (optionally only ``frames``) and classify the result.

    Time is checked here; memory by the caller (:func:`run_decode_traced`, or
    the harness's RSS check).
    """
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            motion = bstcodec.decode(data, frames=frames)
        except bstcodec.BstError as exc:
            outcome = Outcome("refused", 0.0, detail=str(exc), error=exc)
        except Exception as exc:  # noqa: BLE001 - every other exception is what we hunt
            outcome = Outcome("finding", 0.0, exception_signature(exc), f"{type(exc).__name__}: {exc}", exc)
        else:
            problem = motion_problem(motion)
            outcome = Outcome("finding", 0.0, "malformed", problem) if problem else Outcome("decoded", 0.0)
    outcome.seconds = time.perf_counter() - start
    if not outcome.is_finding and caught:
        w = caught[0]
        outcome = Outcome("finding", outcome.seconds, f"warning@{Path(w.filename).name}:{w.lineno}", str(w.message))
    if not outcome.is_finding and outcome.seconds > TIME_LIMIT_S:
        outcome = Outcome("finding", outcome.seconds, "slow", f"decode took {outcome.seconds:.2f} s")
    return outcome


def run_decode_traced(data: bytes, frames: slice | None = None) -> tuple[Outcome, int]:
    """:func:`run_decode`, then (if it passed) a second decode under tracemalloc for the memory peak.

    numpy reports its array buffers to tracemalloc, so the peak covers the
    arrays a decode allocates. The time limit applies to the first, untraced
    decode (tracemalloc slows Python code down several times). Returns the
    outcome and the traced peak in bytes (0 when the first decode failed).
    """
    outcome = run_decode(data, frames)
    if outcome.is_finding:
        return outcome, 0
    tracemalloc.start()
    try:
        run_decode(data, frames)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    if peak > memory_bound(len(data)):
        outcome = Outcome("finding", outcome.seconds, "memory", f"traced peak {peak >> 20} MiB > bound")
    return outcome, peak
