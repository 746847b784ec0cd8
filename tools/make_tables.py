"""Generate the normative token probability tables of the .bst format.

The tables are *data* of the format: decoders read them from
``bstcodec/data/token_weights.csv`` (a copy of which is ``spec/token_weights.csv``);
this script documents how they were made and regenerates them:

    python tools/make_tables.py            # writes both copies
    python tools/make_tables.py --check    # exits 1 if the committed copies differ

Table t models a two-sided geometric (discrete Laplace) distribution of the
quantised integer q with scale b = 2 ** ((t - SCALE_OFFSET) / TABLES_PER_OCTAVE):
P(q) is proportional to r ** |q| with r = exp(-1 / b). The probability of each
token (see bstcodec.coding.entropy) is the mass of the values it stands for; weights are
floor(P * FREE) with FREE = 2**24 - N_TOKENS, the remainder going to the most
probable token, so that frequency = weight + 1 sums to 2**24.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bstcodec.coding.entropy import (  # noqa: E402
    N_TABLES,
    N_TOKENS,
    PRECISION_BITS,
    SCALE_OFFSET,
    TABLE_FILE,
    TABLES_PER_OCTAVE,
    token_ranges,
)

SPEC_COPY = ROOT / "spec" / "token_weights.csv"


def table_weights(t: int) -> np.ndarray:
    """Integer weights of table ``t`` (sum 2**24 - N_TOKENS)."""
    b = 2.0 ** ((t - SCALE_OFFSET) / TABLES_PER_OCTAVE)
    lo, hi, sign = token_ranges()
    log_r = -1.0 / b
    r = np.exp(log_r)
    # One-sided mass of [lo, hi): (r**lo - r**hi) / (1 + r); the zero token is two-sided-free.
    mass = (np.exp(lo * log_r) - np.exp(hi * log_r)) / (1.0 + r)
    mass[0] = (1.0 - r) / (1.0 + r)
    mass /= mass.sum()
    free = 2**PRECISION_BITS - N_TOKENS
    w = np.floor(mass * free).astype(np.int64)
    w[int(np.argmax(mass))] += free - int(w.sum())
    assert w.min() >= 0 and int(w.sum()) == free
    del sign
    return w


def render() -> str:
    rows = [",".join(str(int(v)) for v in table_weights(t)) for t in range(N_TABLES)]
    return "\n".join(rows) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--check", action="store_true", help="compare instead of writing")
    args = parser.parse_args()
    text = render()
    targets = [TABLE_FILE, SPEC_COPY]
    if args.check:
        stale = [str(p) for p in targets if not p.exists() or p.read_text() != text]
        if stale:
            print("differs: " + ", ".join(stale))
            return 1
        print("tables match")
        return 0
    for path in targets:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)
        print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
