"""Where the compiled loops' cache goes: the user's cache folder, never the package's folder (issue 25).

numba's default is ``__pycache__`` next to the module: after ``pip install . && bstc demo``, the
cache files there outlive ``pip uninstall`` and the folder left behind shadows a later editable
install as an empty namespace package.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from bstcodec.coding import jit

ROOT = Path(__file__).resolve().parents[1]

#: Runs one small kernel (which compiles it and writes its cache) and prints where the cache is.
PROBE = """
import numpy as np
from bstcodec.coding import jit
from bstcodec.model import kernels
out = np.zeros((2, 1))
kernels.point_distances(np.zeros((2, 1, 3)), np.ones((2, 1, 3)), out)
assert (out == 3.0).all()
print(jit.__file__)
print(jit.CACHE_FOLDER)
"""

#: The files numba's cache writes (index and compiled code).
CACHE_SUFFIXES = (".nbi", ".nbc")


def _cache_files(folder: Path) -> list[Path]:
    return sorted(p for p in folder.rglob("*") if p.suffix in CACHE_SUFFIXES)


def _environment(**settings: str) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in ("NUMBA_CACHE_DIR", "XDG_CACHE_HOME")}
    env.update(settings)
    return env


@pytest.fixture
def package_copy(tmp_path: Path) -> Path:
    """A copy of the package without any cache, in a folder of its own (which the probe imports)."""
    shutil.copytree(ROOT / "bstcodec", tmp_path / "pkg" / "bstcodec", ignore=shutil.ignore_patterns("__pycache__"))
    return tmp_path / "pkg"


def _probe(folder: Path, env: dict[str, str]) -> str:
    """Run :data:`PROBE` in ``folder`` (it imports the copy there, not the installed package); the cache folder."""
    proc = subprocess.run(
        [sys.executable, "-c", PROBE], cwd=folder, env=env, capture_output=True, text=True, timeout=300
    )
    assert proc.returncode == 0, proc.stderr
    imported, printed = proc.stdout.strip().splitlines()[-2:]
    assert Path(imported).is_relative_to(folder), f"the probe imported {imported}, not the copy in {folder}"
    return printed


def test_cache_goes_to_the_user_cache_folder_not_the_package(package_copy, tmp_path):
    """Default: $XDG_CACHE_HOME/bstcodec/numba; nothing in the package's folder."""
    xdg = tmp_path / "xdg"
    printed = _probe(package_copy, _environment(XDG_CACHE_HOME=str(xdg)))
    assert Path(printed) == xdg / "bstcodec" / "numba"
    assert _cache_files(xdg / "bstcodec" / "numba"), "no cache written in the user cache folder"
    assert _cache_files(package_copy) == []


def test_cache_honours_numba_cache_dir(package_copy, tmp_path):
    """The user's NUMBA_CACHE_DIR wins over the default folder."""
    chosen, xdg = tmp_path / "chosen", tmp_path / "xdg"
    printed = _probe(package_copy, _environment(NUMBA_CACHE_DIR=str(chosen), XDG_CACHE_HOME=str(xdg)))
    assert Path(printed) == chosen
    assert _cache_files(chosen)
    assert not xdg.exists()
    assert _cache_files(package_copy) == []


def test_unwritable_cache_folder_compiles_uncached_and_writes_nothing(package_copy, tmp_path):
    """A cache folder that cannot be made (under a regular file; root ignores permissions): the loops
    still run, uncached, and numba does not fall back to the package's folder."""
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    printed = _probe(package_copy, _environment(XDG_CACHE_HOME=str(blocker / "cache")))
    assert printed == "None"
    assert _cache_files(package_copy) == []


def test_cache_folder_choice(monkeypatch, tmp_path):
    """NUMBA_CACHE_DIR, else an absolute XDG_CACHE_HOME, else ~/.cache (a relative XDG_CACHE_HOME is ignored)."""
    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")
    if sys.platform != "win32":
        assert jit.cache_folder() == tmp_path / "home" / ".cache" / "bstcodec" / "numba"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert jit.cache_folder() == tmp_path / "xdg" / "bstcodec" / "numba"
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "numba"))
    assert jit.cache_folder() == tmp_path / "numba"
    assert (tmp_path / "numba").is_dir()


def test_decorating_restores_numba_cache_dir(monkeypatch, tmp_path):
    """The cache folder is numba's only while a loop is decorated: the process's other numba code keeps its own."""
    import numba

    monkeypatch.setattr(jit, "CACHE_FOLDER", tmp_path)  # (this test's loop: not in the user's cache)
    before = numba.config.CACHE_DIR

    @jit.compiled
    def thrice(x):
        return 3 * x

    assert thrice(14) == 42
    after = numba.config.CACHE_DIR
    assert after == before
    assert _cache_files(tmp_path), "the loop was not cached in the chosen folder"
