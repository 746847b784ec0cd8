"""How much an adaptive, context-modelled coefficient coder could save (issue 28: "first measure").

    python tools/adaptive_estimate.py                      # the shared recordings at 0.5, 1, 2 mm
    python tools/adaptive_estimate.py --recordings qualisys,optotrak

Each recording's points are encoded as ``bstcodec.encode(motion, rmse=R)`` does; the quantised
coefficients of its ``COEF`` chunks are then costed, without writing anything, by an ideal
adaptive arithmetic coder: each value as a magnitude class (0, or the bit length of |q|), whose
probability is a Krichevsky-Trofimov estimate learnt as the values go, in a context of what a
decoder already has (the band of the value's DCT frequency, the classes of the previous
frequency and of the previous component at this frequency; the component's band too made it
worse), then its sign and the bits below its leading one, raw. Printed per (recording, target):
the file, its COEF bytes, the estimate, and the file with COEF replaced by the estimate; then the
geometric mean of best peer / file over the pairs that ``docs/bench/bench.json`` holds, as it is
and as it would be. An ideal code length is a bound the real coder approaches; the context model
is one choice among many, so the saving is what this model finds, not the most there is.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(ROOT))  # after PYTHONPATH: a bstcodec given there wins

import bstcodec  # noqa: E402
from bstcodec.format import bitstream  # noqa: E402
from bstcodec.format.values import COEFFICIENTS, FLAG_RUNS  # noqa: E402
from tools import shared_recordings  # noqa: E402

BENCH_JSON = ROOT / "docs" / "bench" / "bench.json"
TARGETS_MM = (0.5, 1.0, 2.0)
#: Magnitude classes: 0, then the bit length of |q| (1 .. MAX_CLASS).
MAX_CLASS = 33
#: Context: the band of a frequency u is min(bit length of u, BANDS - 1); a neighbour's class is cut at NEIGHBOUR.
BANDS = 8
NEIGHBOUR = 3
#: The Krichevsky-Trofimov estimator's prior count per symbol.
KT_PRIOR = 0.5


def magnitude_class(q: np.ndarray) -> np.ndarray:
    """0 for 0, else the bit length of |q|."""
    a = np.abs(q.astype(np.int64))
    out = np.zeros(a.shape, dtype=np.int64)
    nz = a > 0
    out[nz] = np.floor(np.log2(a[nz])).astype(np.int64) + 1
    return out


def segment_bits(q: np.ndarray, counts: dict) -> float:
    """Ideal bits of a segment's Kt x Ks coefficients (frequency u down, component k across),
    updating the adaptive ``counts`` (context -> per-class counts) as a decoder would."""
    classes = magnitude_class(q)
    raw = float(np.maximum(classes - 1, 0).sum() + (classes > 0).sum())  # bits below the leading one, signs
    above = np.minimum(np.vstack([np.zeros((1, q.shape[1]), np.int64), classes[:-1]]), NEIGHBOUR)
    left = np.minimum(np.hstack([np.zeros((q.shape[0], 1), np.int64), classes[:, :-1]]), NEIGHBOUR)
    band = np.minimum([int(u).bit_length() for u in range(q.shape[0])], BANDS - 1)
    bits = 0.0
    for k in range(q.shape[1]):  # component by component, frequencies in order
        for u in range(q.shape[0]):
            ctx = (band[u], above[u, k], left[u, k])
            table = counts.setdefault(ctx, np.zeros(MAX_CLASS + 1))
            c = classes[u, k]
            bits -= math.log2((table[c] + KT_PRIOR) / (table.sum() + KT_PRIOR * len(table)))
            table[c] += 1
    return bits + raw


def estimate(data: bytes) -> tuple[int, float] | None:
    """(COEF bytes, estimated bytes) of a file; None when its coefficients are mask-adaptive runs."""
    parsed = bitstream.read(data)
    coded = parsed.coded
    if coded.flags & FLAG_RUNS:
        return None
    coef_chunks = [c for c in parsed.chunks if c.type == COEFFICIENTS]
    coef_bytes = sum(c.framed for c in coef_chunks)
    framing = coef_bytes - sum(len(c.payload) for c in coef_chunks)
    counts: dict = {}
    bits = sum(segment_bits(np.asarray(seg.q), counts) for seg in coded.segments if seg.q is not None and seg.q.size)
    gains = sum(8 * len(seg.gains) for seg in coded.segments)  # (the segments' table gains, about a byte each)
    return coef_bytes, (bits + gains) / 8 + framing


def best_peers() -> dict[tuple[str, float], int]:
    """(recording, target) -> the smallest peer's bytes in docs/bench/bench.json."""
    out = {}
    for rec in json.loads(BENCH_JSON.read_text())["recordings"]:
        for r in rec["results"]:
            if r["method"] not in ("bst", "bst-paper") and r["nbytes"] and not r["error"]:
                key = (rec["name"], float(r["target_mm"]))
                out[key] = min(out.get(key, r["nbytes"]), r["nbytes"])
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    shared_recordings.add_option(parser)
    args = parser.parse_args(argv)
    peers = best_peers()
    now, then = [], []
    print("| recording | target mm | file | COEF | COEF estimated | file with it |")
    print("|---|---|---|---|---|---|")
    for name in shared_recordings.names(args.recordings):
        motion = shared_recordings.read(name)
        for target in TARGETS_MM:
            data = bstcodec.encode(motion, rmse=target)
            found = estimate(data)
            if found is None:
                print(f"| {name} | {target:g} | {len(data)} | (runs: not estimated) | | |")
                continue
            coef, guess = found
            projected = len(data) - coef + guess
            print(f"| {name} | {target:g} | {len(data)} | {coef} | {guess:.0f} | {projected:.0f} |")
            if (name, target) in peers:
                now.append(math.log(peers[name, target] / len(data)))
                then.append(math.log(peers[name, target] / projected))
    if now:
        print(
            f"\nBest peer / bstcodec over the {len(now)} pairs estimated: {math.exp(np.mean(now)):.3f} now, "
            f"{math.exp(np.mean(then)):.3f} with the estimated COEF."
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
