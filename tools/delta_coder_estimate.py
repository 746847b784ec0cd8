"""Estimate what a time-domain coder would cost: quantise, 2nd-order delta per trajectory, token tables.

A lever measured for the size issue, not a coding mode of the format. For each
recording and target 3D RMSE it bisects a uniform quantiser step on the valid
samples (the error a decoder of such a mode would have), takes the 2nd-order
differences of each trajectory's valid samples (gaps skipped, initial values
not counted), and prints the ideal size in bytes of those residuals under
bstcodec's frozen token tables (``entropy.best_tables``):

- memoryless: one table for every residual;
- context: one table per context, the context being min(|r[t-1]| + |r[t-2]|, N - 1).

Neither counts the mask, the step or the table indices.

    python tools/delta_coder_estimate.py ../shared/data/mocap/BTS.c3d --targets 0.5,1
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bstcodec  # noqa: E402
from bstcodec.coding import entropy  # noqa: E402

#: Bisection of the quantiser step: iterations, and the bracket (x the target).
STEP_ITERATIONS = 40
STEP_BRACKET = (0.01, 10.0)
#: Order of the temporal difference, and the number of contexts of the context coder.
DELTA_ORDER = 2
CONTEXTS = 8


def quantiser_step(points: np.ndarray, valid: np.ndarray, rmse: float) -> float:
    """Largest step whose rounding error on the valid samples is within ``rmse`` (3D RMSE)."""
    x = points[valid]
    budget = rmse * rmse * len(x)
    lo, hi = STEP_BRACKET[0] * rmse, STEP_BRACKET[1] * rmse
    for _ in range(STEP_ITERATIONS):
        step = float(np.sqrt(lo * hi))
        if ((x - np.round(x / step) * step) ** 2).sum() <= budget:
            lo = step
        else:
            hi = step
    return lo


def residuals(points: np.ndarray, valid: np.ndarray, step: float) -> tuple[np.ndarray, np.ndarray]:
    """2nd-order differences of every trajectory's quantised valid samples, and their contexts."""
    values, contexts = [], []
    for p in range(points.shape[1]):
        for c in range(points.shape[2]):
            q = np.round(points[valid[:, p], p, c] / step).astype(np.int64)
            r = np.diff(q, n=DELTA_ORDER)
            previous = np.abs(np.concatenate([[0], r[:-1]])) + np.abs(np.concatenate([[0, 0], r[:-2]]))[: len(r)]
            values.append(r)
            contexts.append(np.minimum(previous, CONTEXTS - 1))
    return np.concatenate(values), np.concatenate(contexts)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="+", type=Path)
    parser.add_argument("--targets", default="0.5,1,2", help="3D RMSE targets in mm (default 0.5,1,2)")
    args = parser.parse_args()
    for path in args.paths:
        motion = bstcodec.read(path)
        valid = bstcodec.valid_mask(motion.points)
        for target in (float(t) for t in args.targets.split(",")):
            step = quantiser_step(motion.points, valid, target)
            r, ctx = residuals(motion.points, valid, step)
            memoryless = entropy.best_tables(r, np.zeros(len(r), dtype=np.int64), 1)[1].sum() / 8
            context = entropy.best_tables(r, ctx, CONTEXTS)[1].sum() / 8
            print(
                f"{path.stem} @ {target:g} mm: step {step:.3f} mm, {len(r)} residuals: "
                f"memoryless {memoryless:.0f} B, {CONTEXTS} contexts {context:.0f} B"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
