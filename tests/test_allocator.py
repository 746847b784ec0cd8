"""bstcodec.apps.allocator: glibc's thresholds raised by the command line, nothing elsewhere."""

from __future__ import annotations

import platform
import subprocess
import sys

import pytest

GLIBC = platform.libc_ver()[0] == "glibc"


@pytest.mark.skipif(not GLIBC, reason="glibc's mallopt only")
def test_glibc_accepts_the_thresholds():
    code = "from bstcodec.apps import allocator; print(allocator.keep_freed_memory())"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "True"


def test_importing_the_library_leaves_the_allocator_alone():
    code = "import bstcodec, bstcodec.apps.allocator as a; print(a.keep_freed_memory.cache_info().currsize)"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "0"  # only bstc, its batch workers and the benchmark call it
