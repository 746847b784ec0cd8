"""Report the copies the encoder finds in a recording, and what they save.

A recording assembled from overlapping windows of one capture holds the same
motion twice; byte-matching compressors (xz, zstd) find such repeats, and
since format 3.0 the encoder stores them as copies (``COPY``, spec §17) with
:func:`bstcodec.model.copies.find`. This prints each copy and, with ``--sizes``, the
``.bst`` bytes (points only, extras dropped) with and without copy search:

    python tools/find_copies.py /work/shared/data/mocap/kinematics_tennis_serve_2players.c3d
    python tools/find_copies.py FILE --sizes 0.5,1,2
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import bstcodec  # noqa: E402
from bstcodec.model import copies  # noqa: E402


def describe(motion: bstcodec.Motion) -> list[str]:
    """One line per copy found in ``motion``, then a total."""
    found = copies.find(motion.points)
    valid = int(bstcodec.valid_mask(motion.points).sum())
    lines = []
    n = 0 if found is None else len(found)
    for c in range(n):
        dst, src, lag = (int(getattr(found, name)[c]) for name in ("dst", "src", "lag"))
        start, count = int(found.start[c]), int(found.count[c])
        offset = ", ".join(f"{v:g}" for v in found.offset[c] * found.step)
        lines.append(
            f"{motion.labels[dst]!r} frames {start}..{start + count - 1} = {motion.labels[src]!r} "
            f"{lag:+d} frames + ({offset}) mm"
        )
    copied = 0 if found is None else int(found.count.sum())
    lines.append(
        f"{n} copies: {copied} of {valid} valid samples ({100 * copied / max(valid, 1):.0f} %) repeat other samples"
    )
    return lines


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("path", type=Path, help="a recording bstcodec reads (C3D, TRC, ...)")
    parser.add_argument("--sizes", help="comma-separated RMSE targets (mm) to encode at")
    args = parser.parse_args()
    motion = bstcodec.read(args.path)
    print("\n".join(describe(motion)))
    if args.sizes:
        points = bstcodec.Motion(motion.points, motion.labels, motion.rate)
        for target in (float(t) for t in args.sizes.split(",")):
            found = len(bstcodec.encode(points, rmse=target))
            coded = len(bstcodec.encode(points, rmse=target, find_copies=False))
            print(f"@ {target:g} mm: {found} B with copies, {coded} B without copy search")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
