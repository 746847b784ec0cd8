"""numba, loaded for the compiled loops (:mod:`.kernels`, :mod:`bstcodec.model.kernels`).

numba is imported with scipy hidden from its probes (its version check and BLAS probe would
import scipy.linalg; no loop here uses BLAS), for the importing thread only. Compiled code is
cached in the user's cache folder (``$NUMBA_CACHE_DIR``, else ``$XDG_CACHE_HOME/bstcodec/numba``,
else ``~/.cache/bstcodec/numba``), never in the package's own folder, and not at all where no
such folder can be written (:func:`cache_folder`, :func:`compiled`).
"""

from __future__ import annotations

import contextlib
import importlib.abc
import os
import sys
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path


class _ScipyHidden(importlib.abc.MetaPathFinder):
    """An import finder that refuses scipy and its modules to one thread (the one importing numba)."""

    def __init__(self) -> None:
        self.thread = threading.get_ident()

    def find_spec(self, name, path=None, target=None):
        if threading.get_ident() == self.thread and name.split(".")[0] == "scipy":
            raise ImportError(f"{name}: hidden from numba's probes by bstcodec.coding.kernels")
        return None


@contextlib.contextmanager
def _scipy_hidden() -> Iterator[None]:
    """Inside the block, this thread's imports of scipy modules not imported yet fail.

    Importing numba imports scipy for a version check, and numba's NumPy support (which it
    imports when its first compiled function is called) imports scipy.linalg to see whether
    BLAS is there: together about a fifth of a second, most of what a short command's decode
    waits for (issue 25). No kernel here calls BLAS (no ``np.dot``, ``@`` or ``np.linalg``):
    numba then uses its own loop for the inner products of ``np.convolve`` and
    ``np.correlate``, the only code that asks; any other numba code of the process can still
    use np.dot and np.linalg, which import scipy.linalg themselves when compiled. Other
    threads import scipy meanwhile as ever (the finder refuses this thread only).
    """
    if "scipy.linalg" in sys.modules:  # (then the probe costs nothing)
        yield
        return
    finder = _ScipyHidden()
    sys.meta_path.insert(0, finder)
    try:
        yield
    finally:
        sys.meta_path.remove(finder)


def _import_numba():
    """numba and its NumPy support, without their scipy imports (:func:`_scipy_hidden`)."""
    with _scipy_hidden():
        import numba
        import numba.np.arraymath  # noqa: F401 - (what numba imports at the first call, probing BLAS)
    return numba


numba = _import_numba()


#: The user's choice of numba's cache folder, which the loops' cache honours.
NUMBA_CACHE_ENV = "NUMBA_CACHE_DIR"
#: The compiled loops' cache inside the user's cache folder ($XDG_CACHE_HOME, else ~/.cache).
CACHE_SUBFOLDER = ("bstcodec", "numba")


def cache_folder() -> Path | None:
    """Where the compiled loops are cached: ``$NUMBA_CACHE_DIR`` if set, else
    ``$XDG_CACHE_HOME/bstcodec/numba`` (``~/.cache/bstcodec/numba`` without it, or on
    Windows ``%LOCALAPPDATA%\\bstcodec\\numba``); None where that folder cannot be
    made or written.

    Never the package's own folder (numba's default, ``__pycache__`` next to this
    module): a cache there outlives ``pip uninstall`` and leaves a folder that shadows
    a later (editable) install as an empty namespace package.
    """
    chosen = os.environ.get(NUMBA_CACHE_ENV)
    if chosen:
        folder = Path(chosen)
    else:
        base = os.environ.get("XDG_CACHE_HOME", "")
        if not os.path.isabs(base):  # (the XDG spec: a relative value is ignored)
            base = os.environ.get("LOCALAPPDATA", "") if sys.platform == "win32" else ""
        try:
            root = Path(base) if os.path.isabs(base) else Path.home() / ".cache"
        except RuntimeError:  # no home folder to be found
            return None
        folder = root.joinpath(*CACHE_SUBFOLDER)
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()  # (numba's own test of a writable folder)
    except OSError:
        return None
    return folder


#: The folder :func:`compiled` caches in (None: the loops compile again in each process).
CACHE_FOLDER = cache_folder()


@contextlib.contextmanager
def _numba_cache_dir(folder: Path) -> Iterator[None]:
    """numba's cache folder set to ``folder`` while a loop is decorated (where numba picks
    the loop's cache file), and restored after: other numba users of the process keep theirs."""
    config = numba.config
    saved = config.CACHE_DIR
    config.CACHE_DIR = str(folder)
    try:
        yield
    finally:
        config.CACHE_DIR = saved


def compiled(fn):
    """``numba.njit`` with the on-disk cache in :data:`CACHE_FOLDER`, or without a cache
    where no folder is writable (each process then compiles the loops again)."""
    if CACHE_FOLDER is None:
        return numba.njit(nogil=True)(fn)
    with _numba_cache_dir(CACHE_FOLDER):
        try:
            return numba.njit(cache=True, nogil=True)(fn)
        except RuntimeError:  # numba: "cannot cache function ...: no locator available"
            return numba.njit(nogil=True)(fn)
