"""What a short command imports (issue 25): a decode loads neither scipy.fft's package nor scipy.linalg
when it needs neither, and what it loads instead gives the same values."""

from __future__ import annotations

import subprocess
import sys

import numpy as np

import bstcodec

#: Decodes a file given in argv[1] to argv[2] through the command line; prints the scipy modules loaded.
DECODE = """
import sys
from bstcodec.apps import cli
assert cli.main(['decode', sys.argv[1], sys.argv[2]]) == 0
print(sorted(m for m in sys.modules if m.split('.')[0] == 'scipy'))
"""

#: The DCT through the directly loaded pocketfft, then through scipy.fft imported after it.
POCKETFFT = """
import numpy as np
from bstcodec.model import bases
x = np.random.default_rng(3).normal(size=(37, 11))
direct = [bases._transform(x, inverse, 0) for inverse in (False, True)]
import scipy.fft
public = [scipy.fft.dct(x, type=2, norm='ortho', axis=0), scipy.fft.idct(x, type=2, norm='ortho', axis=0)]
assert all(np.array_equal(a, b) for a, b in zip(direct, public)), 'not bit for bit'
import scipy.linalg  # (hidden from numba's probe only while it was imported)
print('ok')
"""


def test_decode_of_an_identity_basis_file_loads_no_scipy_package(tmp_path):
    rng = np.random.default_rng(0)
    motion = bstcodec.Motion(np.cumsum(rng.normal(0, 2, (400, 3, 3)), axis=0), ["a", "b", "c"], 100.0)
    bst, out = tmp_path / "m.bst", tmp_path / "m.npz"
    bst.write_bytes(bstcodec.encode(motion, rmse="1mm"))
    assert bstcodec.decode(bst.read_bytes()).points.shape == (400, 3, 3)
    proc = subprocess.run([sys.executable, "-c", DECODE, str(bst), str(out)], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr.decode()
    loaded = proc.stdout.decode().strip().splitlines()[-1]
    assert loaded == "['scipy.fft._pocketfft.pypocketfft']", loaded
    np.testing.assert_array_equal(bstcodec.read(out).points, bstcodec.decode(bst.read_bytes()).points)


def test_pocketfft_loaded_alone_is_scipy_fft_bit_for_bit():
    proc = subprocess.run([sys.executable, "-c", POCKETFFT], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout.decode().split() == ["ok"]


def test_scipy_is_hidden_from_the_importing_thread_only():
    """While numba is imported, this thread's scipy imports fail; another thread's work as ever."""
    import importlib
    import threading

    from bstcodec.coding import jit

    sys.modules.pop("scipy.constants", None)
    finder = jit._ScipyHidden()
    sys.meta_path.insert(0, finder)
    try:
        try:
            importlib.import_module("scipy.constants")
        except ImportError as exc:
            assert "hidden" in str(exc)
        else:
            raise AssertionError("scipy.constants imported in the hiding thread")
        imported = []
        other = threading.Thread(target=lambda: imported.append(importlib.import_module("scipy.constants")))
        other.start()
        other.join()
        assert imported and imported[0].__name__ == "scipy.constants"
    finally:
        sys.meta_path.remove(finder)
    assert importlib.import_module("scipy.constants").__name__ == "scipy.constants"
