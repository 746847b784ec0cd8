"""Interleaved, in-process speed comparison of this tree's codec with another revision's.

    python tools/ab_speed.py --base 94fea37                    # encode, the shared recordings
    python tools/ab_speed.py --base 94fea37 --what decode --rounds 15
    python tools/ab_speed.py --base HEAD~3 path/to/folder      # other recordings
    python tools/ab_speed.py --base HEAD~1 --what decode --extras  # with the analogs, parameters...
    python tools/ab_speed.py --base HEAD~1 --what decode --cold    # caches evicted before each call

The base revision's ``bstcodec/`` (``git archive``) is imported as the package
``bstcodec_base`` beside this checkout's ``bstcodec`` (the package imports itself
relatively), and each recording -- the 5000-frame speed recording of
``tools/bench.py --speed`` (encoded without copy search, as that tool times it) and
then every C3D file of the folder -- is encoded at 2 mm or decoded by both trees
in turn, ``--rounds`` times, so that a slow spell of the machine falls on both.
Points only, unless ``--extras`` keeps what a C3D holds besides (analogs, parameters,
residuals, camera masks) in every encode and decode. Prints, per recording, each
tree's median time, the median of the paired ratios (this tree / base) and whether
both trees wrote the same bytes; then the geometric mean of the paired ratios.
``--cold`` reads EVICT_BYTES of other memory before each timed call, so that each
starts with the caches of a call that follows other work (as in ``tools/bench.py
--speed``'s rotation) rather than the warm caches of the same call just before.
Machines are noisy: this is a tool, not a test of speed.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import io
import math
import statistics
import subprocess
import sys
import tarfile
import tempfile
import time
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_FOLDER = ROOT.parent / "shared" / "data" / "mocap"
#: The RMSE budget of every encode (mm), as ``bstc encode --rmse 2mm``.
RMSE_MM = 2.0
#: The name the base revision's package is imported under.
BASE_PACKAGE = "bstcodec_base"
#: --cold: memory read before each timed call (more than this machine's caches).
EVICT_BYTES = 64 << 20


def import_base(revision: str, folder: Path):
    """``git archive`` the revision's package into ``folder`` and import it as BASE_PACKAGE."""
    archive = subprocess.run(
        ["git", "-C", str(ROOT), "archive", revision, "bstcodec"], capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=io.BytesIO(archive)) as tar:
        try:
            tar.extractall(folder, filter="data")
        except TypeError:  # pragma: no cover - Python before 3.10.12 / 3.11.4 (a git archive of this repository)
            tar.extractall(folder)
    (folder / "bstcodec").rename(folder / BASE_PACKAGE)
    sys.path.insert(0, str(folder))
    return importlib.import_module(BASE_PACKAGE)


def load_bench():
    """``tools/bench.py`` (not a package), for its speed recording."""
    spec = importlib.util.spec_from_file_location("bench", ROOT / "tools" / "bench.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench"] = module
    spec.loader.exec_module(module)
    return module


def recordings(folder: Path, speed: bool, extras: bool = False) -> list[tuple[str, Callable, bool]]:
    """(name, load, copy search) of the speed recording (when asked and its sources are in
    ``folder``) and the folder's C3D files (points only, unless ``extras``). ``load(tree)`` gives
    the Motion as ``tree`` reads it: with extras, each tree needs its own (its Extras type)."""
    import bstcodec

    out = []
    bench = load_bench()
    if speed and all((folder / name).is_file() for name in bench.SPEED_SOURCES):
        motion = bench.speed_recording(folder)
        out.append(("speed recording (5000 frames, no copy search)", lambda tree, m=motion: m, False))
    for path in sorted(folder.glob("*.c3d")):
        if extras:
            out.append((path.stem, lambda tree, p=path: _read(tree, p), True))
        else:
            motion = _read(bstcodec, path)
            motion.extras = None
            out.append((path.stem, lambda tree, m=motion: m, True))
    return out


def _read(tree, path: Path):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return tree.read(path)


def _reads(tree, data: bytes) -> bool:
    """True when ``tree`` decodes ``data`` (a base before a format bump refuses the new version)."""
    try:
        tree.decode(data)
    except Exception:  # noqa: BLE001 - the base's own error class
        return False
    return True


def compare(
    base, load: Callable, find_copies: bool, what: str, rounds: int, cold: bool = False
) -> tuple[float, float, float, bool]:
    """(base median s, this tree's median s, median paired ratio, same bytes) of one recording."""
    import bstcodec

    trees = (base, bstcodec)
    motions = [load(tree) for tree in trees]
    data = [tree.encode(m, rmse=RMSE_MM, find_copies=find_copies) for tree, m in zip(trees, motions, strict=True)]
    if what == "encode":
        calls = [
            lambda tree=tree, m=m: tree.encode(m, rmse=RMSE_MM, find_copies=find_copies)
            for tree, m in zip(trees, motions, strict=True)
        ]
    else:  # both decode this tree's file, unless the base cannot read it (a format bump): then their own
        inputs = [data[1], data[1]] if _reads(base, data[1]) else data
        calls = [lambda tree=tree, d=d: tree.decode(d) for tree, d in zip(trees, inputs, strict=True)]
    for call in calls:  # compiled loops loaded, caches warm
        call()
    times: list[list[float]] = [[], []]
    other = np.ones(EVICT_BYTES // 8) if cold else None
    for _ in range(rounds):
        for i, call in enumerate(calls):
            if other is not None:
                other.sum()
            start = time.perf_counter()
            call()
            times[i].append(time.perf_counter() - start)
    ratios = [b / a for a, b in zip(*times, strict=True)]
    return statistics.median(times[0]), statistics.median(times[1]), statistics.median(ratios), data[0] == data[1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("folder", nargs="?", type=Path, default=DEFAULT_FOLDER, help="folder of C3D recordings")
    parser.add_argument("--base", required=True, help="git revision to compare with (e.g. a commit before a change)")
    parser.add_argument("--what", choices=("encode", "decode"), default="encode")
    parser.add_argument("--rounds", type=int, default=7, help="timed calls per tree and recording")
    parser.add_argument("--no-speed-recording", action="store_true", help="only the folder's files")
    parser.add_argument("--extras", action="store_true", help="keep the C3D files' analogs, parameters and the rest")
    parser.add_argument("--cold", action="store_true", help="evict the caches before each timed call")
    args = parser.parse_args(argv)
    import bstcodec.apps.allocator

    bstcodec.apps.allocator.keep_freed_memory()
    with tempfile.TemporaryDirectory() as tmp:
        base = import_base(args.base, Path(tmp))
        cold = ", cold" if args.cold else ""
        print(f"{args.what}, this tree / {args.base}, {args.rounds} rounds in turn{cold}, rmse {RMSE_MM:g} mm")
        logs = []
        for name, load, copies in recordings(args.folder, not args.no_speed_recording, args.extras):
            old, new, ratio, same = compare(base, load, copies, args.what, args.rounds, args.cold)
            logs.append(math.log(ratio))
            print(
                f"{name:48s} base {old * 1e3:8.1f} ms  this {new * 1e3:8.1f} ms  paired {ratio:.3f}  "
                f"{'same bytes' if same else 'other bytes'}",
                flush=True,
            )
        if logs:
            print(f"geometric mean of the paired ratios: {math.exp(sum(logs) / len(logs)):.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
