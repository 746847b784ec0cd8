"""How much a context model of the labels could save against LABL's packed codings (issue 28).

    python tools/labels_estimate.py                        # the shared recordings' labels
    python tools/labels_estimate.py --recordings qualisys,optotrak

For each recording: the bytes of today's ``LABL`` payload (``bstcodec.format.labels.payload``: the
smallest of its codings, each packed by the smallest of stored, zstd and LZMA2), and the ideal code
length of an adaptive order-``ORDER`` PPM model (method C escapes, no exclusion, an order -1 of the
256 byte values; counts learnt from scratch as the bytes go) of the bytes the codings hold: the
labels as lines of text, the front codes, and the split front codes (codes, then the suffixes as
lines). An ideal length is a bound a real arithmetic coder approaches within a few bytes (its
flush, the length of what it codes), which the table does not add. The model is one choice among
many: the saving is what it finds, not the most there is.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.append(str(ROOT))  # after PYTHONPATH: a bstcodec given there wins

from bstcodec.format import labels  # noqa: E402
from tools import shared_recordings  # noqa: E402

#: The model's longest context, in bytes.
ORDER = 2
#: Byte values the order -1 model spreads its probability over.
ALPHABET = 256


def ppm_bits(data: bytes, order: int = ORDER) -> float:
    """Ideal bits of ``data`` under an adaptive PPM model (method C: a context's escape count is its
    number of distinct bytes; no exclusion), updated after each byte as a decoder would."""
    counts: list[dict[bytes, dict[int, int]]] = [defaultdict(lambda: defaultdict(int)) for _ in range(order + 1)]
    bits = 0.0
    for i, byte in enumerate(data):
        escape = 1.0
        probability = None
        for k in range(min(order, i), -1, -1):
            seen = counts[k][data[i - k : i]]
            total = sum(seen.values())
            if not total:
                continue
            if byte in seen:
                probability = escape * seen[byte] / (total + len(seen))
                break
            escape *= len(seen) / (total + len(seen))
        bits -= math.log2(probability if probability is not None else escape / ALPHABET)
        for k in range(min(order, i) + 1):
            counts[k][data[i - k : i]][byte] += 1
    return bits


def blobs(names: list[str]) -> dict[str, bytes]:
    """The bytes LABL's codings would pack: lines of text, front codes, split front codes."""
    encoded = [name.encode("utf-8") for name in names]
    out = {"lines": b"".join(e + labels.SUFFIX_END for e in encoded), "front": labels.front_codes(encoded)}
    split = labels.split_front_codes(encoded)
    if split is not None:
        out["split"] = split
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    shared_recordings.add_option(parser)
    args = parser.parse_args(argv)
    print(f"| recording | labels | LABL payload | PPM order {ORDER}: lines | front codes | split | saving |")
    print("|---|---|---|---|---|---|---|")
    total_now = total_ppm = 0.0
    for name in shared_recordings.names(args.recordings):
        motion = shared_recordings.read(name)
        now = len(labels.payload(motion.labels))
        ideal = {kind: ppm_bits(blob) / 8 for kind, blob in blobs(motion.labels).items()}
        best = min(min(ideal.values()), now)
        total_now, total_ppm = total_now + now, total_ppm + best
        cells = " | ".join(f"{ideal[k]:.0f}" if k in ideal else "-" for k in ("lines", "front", "split"))
        print(f"| {name} | {len(motion.labels)} | {now} | {cells} | {now - best:.0f} |")
    print(
        f"\nIn all: {total_now:.0f} bytes of LABL payload; {total_ppm:.0f} with the smaller of it and the best model."
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
