"""What the compiled loops (coding/ and model/kernels.py) cost a fresh process: compiled, then loaded from cache.

Copies the package to a temporary folder and points numba's cache at an empty
temporary folder (``NUMBA_CACHE_DIR``, so that the user's cache is neither used nor
filled) and runs, twice, a new Python process in that folder (so that it imports
the copy) that imports bstcodec and encodes
and decodes a small synthetic recording (500 frames x 10 markers, 1 mm):

    python tools/kernel_cache.py

The first run compiles every kernel the codec uses and writes the cache; the
second loads them. Both print the import time, the first encode and decode
(where the kernels are compiled or loaded) and a second encode, in seconds.

    python tools/kernel_cache.py --per-kernel [FILE.c3d]

instead times, in two fresh processes using the user's cache as ``bstc`` does (warmed first),
what ``bstc encode --rmse 2mm`` and ``bstc decode`` of FILE (default: the bundled demo
recording) spend importing numba and loading each kernel from the cache (its first call).
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: The timed script, run in a new process with the copied package first on its path.
PROBE = """
import time
start = time.perf_counter()
import numpy as np
import bstcodec
imported = time.perf_counter() - start
points = np.cumsum(np.random.default_rng(0).normal(0, 1, (500, 10, 3)), axis=0)
motion = bstcodec.Motion(points=points, labels=[f"m{i}" for i in range(10)], rate=100.0)
start = time.perf_counter()
data = bstcodec.encode(motion, rmse=1.0)
first_encode = time.perf_counter() - start
start = time.perf_counter()
bstcodec.decode(data)
first_decode = time.perf_counter() - start
start = time.perf_counter()
bstcodec.encode(motion, rmse=1.0)
second_encode = time.perf_counter() - start
print(f"import {imported:.2f} s, first encode {first_encode:.2f} s, first decode {first_decode:.2f} s, "
      f"second encode {second_encode:.3f} s ({bstcodec.__file__})")
"""


#: Runs one command of ``bstc`` (argv) with each kernel's first call timed; prints the times.
PER_KERNEL = """
import sys, time
start = time.perf_counter()
from bstcodec.coding import kernels
imported = time.perf_counter() - start
dispatcher = type(kernels.decode_read)
first_call = dispatcher._compile_for_args
loads = []
def timed(self, *args, **kwargs):
    start = time.perf_counter()
    try:
        return first_call(self, *args, **kwargs)
    finally:
        loads.append((time.perf_counter() - start, self.py_func.__name__))
dispatcher._compile_for_args = timed
from bstcodec.apps import cli
assert cli.main(sys.argv[1:]) == 0
total = sum(t for t, _ in loads)
print(f"bstc {sys.argv[1]}: import numba and the kernels {imported:.3f} s, {len(loads)} kernel loads {total:.3f} s")
for t, name in sorted(loads, reverse=True):
    print(f"  {t:.3f} s  {name}")
"""


def per_kernel(source: Path) -> None:
    """:data:`PER_KERNEL` for an encode and a decode of ``source``, after a warming run of each."""
    with tempfile.TemporaryDirectory() as tmp:
        bst, c3d = str(Path(tmp) / "r.bst"), str(Path(tmp) / "r.c3d")
        for argv in (["encode", str(source), bst, "--rmse", "2mm", "-f"], ["decode", bst, c3d, "-f"]):
            subprocess.run([sys.executable, "-m", "bstcodec", *argv], check=True, capture_output=True)  # (warm)
            out = subprocess.run([sys.executable, "-c", PER_KERNEL, *argv], capture_output=True, text=True, check=True)
            print(out.stdout.strip())


def main() -> int:
    """Run the probe with an empty cache, then with the cache it wrote (or :func:`per_kernel`)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--per-kernel", action="store_true", help="time each kernel's load from the user's cache")
    parser.add_argument("source", nargs="?", type=Path, help="--per-kernel: the recording (default: the demo's)")
    args = parser.parse_args()
    if args.per_kernel:
        from bstcodec.io.samples import DEMO_SAMPLE

        per_kernel(args.source or DEMO_SAMPLE)
        return 0
    with tempfile.TemporaryDirectory() as tmp:
        shutil.copytree(ROOT / "bstcodec", Path(tmp) / "bstcodec", ignore=shutil.ignore_patterns("__pycache__"))
        env = {**os.environ, "NUMBA_CACHE_DIR": str(Path(tmp) / "numba-cache")}
        for label in ("compiled (empty cache)", "loaded from cache"):  # run in the copy's folder: it is imported
            out = subprocess.run(
                [sys.executable, "-c", PROBE], capture_output=True, text=True, cwd=tmp, env=env, check=True
            )
            print(f"{label}: {out.stdout.strip()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
