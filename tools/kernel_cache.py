"""What the compiled loops (bstcodec/kernels.py) cost a fresh process: compiled, then loaded from cache.

Copies the package to a temporary folder and points numba's cache at an empty
temporary folder (``NUMBA_CACHE_DIR``, so that the user's cache is neither used nor
filled) and runs, twice, a new Python process in that folder (so that it imports
the copy) that imports bstcodec and encodes
and decodes a small synthetic recording (500 frames x 10 markers, 1 mm):

    python tools/kernel_cache.py

The first run compiles every kernel the codec uses and writes the cache; the
second loads them. Both print the import time, the first encode and decode
(where the kernels are compiled or loaded) and a second encode, in seconds.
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


def main() -> int:
    """Run the probe with an empty cache, then with the cache it wrote."""
    argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter).parse_args()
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
