"""Check that ``--bytes`` reaches every size ``--rmse`` produces for the same recording.

    python tools/bytes_reach.py [files or folders] [--rmse 0.5 1 2 5] [--base REV]
    (default: the C3D files of ../shared/data/mocap)

For each recording (as ``bstc encode`` reads it, extras included) and RMSE target r:
``encode(rmse=r)`` gives S bytes, then ``encode(bytes=S)`` must give a file of at most S
bytes. One line per case: S, the byte-budget file's size, both files' achieved 3D RMSE (mm)
and the time of each encode (s; one untimed byte budget per recording and tree loads the
compiled loops first; ``--rounds N``: the median of N byte budgets, the trees in turn).
``--base REV`` does the same with another revision (``git archive``, imported as
``tools/ab_speed.py`` does), in turn with this tree, each with its own S; the last lines
give the median and largest ratio of the byte budget's RMSE to the RMSE budget's (this
tree), and the geometric mean of the paired ratios of the byte budget's times (where both
trees fit). Recordings above STREAM_FRAMES frames (no byte budget there) are skipped. Exit
1 if this tree refuses or exceeds a byte budget.
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import time
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import bstcodec  # noqa: E402
from bstcodec.model.stream import STREAM_FRAMES  # noqa: E402
from tools.ab_speed import import_base  # noqa: E402

DEFAULT = ROOT.parent / "shared" / "data" / "mocap"
TARGETS_MM = (0.5, 1.0, 2.0, 5.0)


def recordings(paths: list[str]) -> list[Path]:
    out = []
    for p in map(Path, paths or [str(DEFAULT)]):
        out += sorted(p.glob("*.c3d")) if p.is_dir() else [p]
    return out


def read(tree, path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tree.read(path)


def fit(tree, motion, size: int, source: int) -> tuple[str, float, float]:
    """(size or the refusal, achieved 3D RMSE, seconds) of ``tree``'s byte budget."""
    start = time.perf_counter()
    try:
        data = tree.encode(motion, bytes=size, source_bytes=source)
    except tree.BudgetError as exc:
        return f"REFUSED ({exc})", math.nan, time.perf_counter() - start
    seconds = time.perf_counter() - start
    mark = "" if len(data) <= size else " OVER"
    return f"{len(data)}{mark}", tree.error_of(motion, tree.decode(data))[0], seconds


def case(tree, motion, rmse: float, source: int) -> tuple[tuple[int, float, float], tuple[str, float, float]]:
    """``tree``'s (size, achieved RMSE, seconds) under the RMSE budget, and then :func:`fit` of that size."""
    start = time.perf_counter()
    data = tree.encode(motion, rmse=rmse, source_bytes=source)
    seconds = time.perf_counter() - start
    achieved = tree.error_of(motion, tree.decode(data))[0]
    return (len(data), achieved, seconds), fit(tree, motion, len(data), source)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("paths", nargs="*", help=f"recordings or folders (default {DEFAULT})")
    parser.add_argument("--rmse", type=float, nargs="+", default=list(TARGETS_MM), help="RMSE targets in mm")
    parser.add_argument("--base", help="also run this git revision's byte budget, in turn")
    parser.add_argument("--rounds", type=int, default=1, help="timed byte budgets per case and tree (median)")
    args = parser.parse_args(argv)
    files = recordings(args.paths)
    if not files:
        print(f"no recordings found in {' '.join(args.paths) or DEFAULT}", file=sys.stderr)
        return 1
    with tempfile.TemporaryDirectory() as tmp:
        base = import_base(args.base, Path(tmp)) if args.base else None
        head = "recording | rmse target | --rmse bytes, rmse, s | --bytes bytes, rmse, s"
        print(head + (f" | {args.base}: --rmse bytes, rmse | --bytes bytes, rmse, s" if base else ""))
        failures, logs, worse = 0, [], []
        for path in files:
            motion = read(bstcodec, path)
            if motion.n_frames > STREAM_FRAMES:
                print(f"{path.stem} | skipped: {motion.n_frames} frames (above {STREAM_FRAMES})")
                continue
            theirs = read(base, path) if base else None
            source = path.stat().st_size
            for tree, m in ((bstcodec, motion), (base, theirs)) if base else ((bstcodec, motion),):
                # compiled loops loaded (each tree's own) before any timing: one untimed byte budget
                fit(tree, m, len(tree.encode(m, rmse=args.rmse[0], source_bytes=source)), source)
            for i, r in enumerate(args.rmse):
                runs = [(bstcodec, motion), (base, theirs)] if base else [(bstcodec, motion)]
                if i % 2:  # (the trees take turns going first)
                    runs.reverse()
                out = {tree: case(tree, m, r, source) for tree, m in runs}
                times = {tree: [out[tree][1][2]] for tree in out}
                for _ in range(args.rounds - 1):  # more timed byte budgets, in turn: the median time
                    for tree, m in runs:
                        times[tree].append(fit(tree, m, out[tree][0][0], source)[2])
                out = {
                    tree: (res, (*fitted[:2], statistics.median(times[tree]))) for tree, (res, fitted) in out.items()
                }
                (size, e_rmse, s_rmse), (fitted, e_bytes, s_bytes) = out[bstcodec]
                failures += not fitted.isdigit()
                if fitted.isdigit():
                    worse.append(e_bytes / e_rmse)
                line = (
                    f"{path.stem} | {r:g} | {size}, {e_rmse:.4g}, {s_rmse:.2f} | {fitted}, {e_bytes:.4g}, {s_bytes:.2f}"
                )
                if base:
                    (b_size, b_rmse, _), (b_fitted, b_err, b_s) = out[base]
                    if b_fitted.isdigit() and fitted.isdigit():  # (a refusal is quick: no ratio)
                        logs.append(math.log(s_bytes / b_s))
                    line += f" | {b_size}, {b_rmse:.4g} | {b_fitted}, {b_err:.4g}, {b_s:.2f}"
                print(line, flush=True)
        if worse:
            worse.sort()
            print(
                f"--bytes RMSE / --rmse RMSE at the same size: median {worse[len(worse) // 2]:.3f}, "
                f"largest {worse[-1]:.3f} ({len(worse)} cases)"
            )
        if logs:
            ratio = math.exp(sum(logs) / len(logs))
            print(f"--bytes time, this tree / {args.base}: geometric mean of the paired ratios {ratio:.3f}")
        print(f"this tree: {failures} byte budget(s) refused or exceeded")
    return 1 if failures else 0


if __name__ == "__main__":
    sys.exit(main())
