"""The rANS token coder against zstd on the codec's own integer streams.

    python tools/entropy_check.py [recordings...]   (default ../shared/data/mocap, 2 mm)

For each recording, the quantised coefficients the encoder produces at --rmse
are coded (a) as the file codes them (bstcodec.format.bitstream COEF chunks: tokens,
frozen tables, rANS) and (b) as int32 little-endian through zstd -19 (the
plain alternative), and (c) their ideal cost under the chosen tables.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
import zstandard

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bstcodec  # noqa: E402
from bstcodec.coding import entropy, tablemodel  # noqa: E402
from bstcodec.format import bitstream  # noqa: E402

DEFAULT = ROOT.parent / "shared" / "data" / "mocap"
ZSTD_LEVEL = 19


def sizes(path: Path, rmse: float) -> tuple[int, int, float]:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.DataLossWarning)
        motion = bstcodec.read(path)
    motion.extras = None
    coded = bitstream.read(bstcodec.encode(motion, rmse=rmse)).coded
    t_gain = bitstream.gain_table(coded)
    ours = len(bitstream.coef_payload(coded.tables, t_gain, 0, coded.segments))
    ints = np.concatenate([s.q.ravel() for s in coded.segments]).astype("<i4")
    plain = len(zstandard.ZstdCompressor(level=ZSTD_LEVEL).compress(ints.tobytes()))
    ideal = (
        sum(
            entropy.cost_bits(s.q, tablemodel.coef_tables(coded.tables, s.gains, s.q.shape[0], s.length))
            for s in coded.segments
        )
        / 8
    )
    return ours, plain, ideal


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", type=Path)
    parser.add_argument("--rmse", type=float, default=2.0)
    args = parser.parse_args()
    paths = args.paths or sorted(DEFAULT.glob("*.c3d"))
    print("| recording | rANS tokens (bytes) | zstd -19 of int32 | ratio | ideal cost |")
    print("|---|---|---|---|---|")
    total_ours = total_plain = 0
    for path in paths:
        ours, plain, ideal = sizes(path, args.rmse)
        total_ours, total_plain = total_ours + ours, total_plain + plain
        print(f"| {path.stem} | {ours} | {plain} | {plain / ours:.2f}x | {ideal:.0f} |")
    print(f"| all | {total_ours} | {total_plain} | {total_plain / total_ours:.2f}x | |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
