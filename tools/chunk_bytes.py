"""The bytes of each chunk type over the (recording, target) pairs of ``tools/bench.py --curves``.

    python tools/chunk_bytes.py                     # this tree
    python tools/chunk_bytes.py --base a6f20fb      # and another revision's, side by side

Each shared recording, points only (as the bench encodes them), is encoded at every target of
TARGETS_MM with the default model; the files' bytes are summed per chunk type, each chunk with its
framing (type, length and, in files before 7.0, its CRC), the signature apart. ``--base REV``
encodes the same with that revision (``git archive``, imported as ``tools/ab_speed.py`` does) and
adds its column and the change, and how many files came out smaller, equal and larger: the A/B of
a format change chunk by chunk, which anyone can rerun at both revisions.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bstcodec  # noqa: E402
from bstcodec.format import container  # noqa: E402
from tools import shared_recordings  # noqa: E402
from tools.ab_speed import import_base  # noqa: E402

TARGETS_MM = (0.5, 1.0, 2.0)
SIGNATURE = "signature"


def chunk_bytes(data: bytes) -> Counter:
    """Bytes of ``data`` per chunk type (each with its framing), and of the signature."""
    out = Counter({SIGNATURE: len(container.SIGNATURE)})
    for chunk in container.iter_chunks(data):
        out[chunk.type] += chunk.framed
    return out


def files(tree, names: list[str]) -> dict[tuple[str, float], bytes]:
    """Every (recording, target) file ``tree`` encodes."""
    out = {}
    for name in names:
        motion = shared_recordings.read(name) if tree is bstcodec else _read_base(tree, name)
        for target in TARGETS_MM:
            out[name, target] = tree.encode(motion, rmse=target)
    return out


def _read_base(tree, name: str):
    """A shared recording as ``tree`` reads it (its own Motion type), extras dropped."""
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        motion = tree.read(shared_recordings.SHARED / f"{name}.c3d")
    motion.extras = None
    return motion


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", help="also encode with this git revision")
    shared_recordings.add_option(parser)
    args = parser.parse_args(argv)
    names = shared_recordings.names(args.recordings)
    mine = files(bstcodec, names)
    totals = sum((chunk_bytes(d) for d in mine.values()), Counter())
    theirs = base_totals = None
    if args.base:
        with tempfile.TemporaryDirectory() as tmp:
            theirs = files(import_base(args.base, Path(tmp)), names)
        base_totals = sum((chunk_bytes(d) for d in theirs.values()), Counter())
    print(f"{len(mine)} files ({len(names)} recordings x {len(TARGETS_MM)} targets), bytes per chunk type\n")
    print("| chunk | this tree |" + (f" {args.base} | change |" if theirs else ""))
    print("|---|---|" + ("---|---|" if theirs else ""))
    types = sorted(set(totals) | set(base_totals or {}), key=lambda t: -max(totals[t], (base_totals or {}).get(t, 0)))
    for t in [*types, "all"]:
        now = sum(totals.values()) if t == "all" else totals[t]
        row = f"| {t} | {now} |"
        if base_totals is not None:
            before = sum(base_totals.values()) if t == "all" else base_totals[t]
            row += f" {before} | {now - before:+d} |"
        print(row)
    if theirs:
        sign = Counter((len(mine[k]) > len(theirs[k])) - (len(mine[k]) < len(theirs[k])) for k in mine)
        print(f"\nfiles smaller than {args.base}'s: {sign[-1]}, equal: {sign[0]}, larger: {sign[1]}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
