"""Shared fixtures: bundled samples, the shared recordings (skipped when absent), profiles."""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, settings

from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE

REPO = Path(__file__).resolve().parents[1]
#: The team's read-only data folder, beside the checkout (absent on most machines).
SHARED_MOCAP = REPO.parent / "shared" / "data" / "mocap"

settings.register_profile("ci", max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.register_profile("long", max_examples=2000, deadline=None, suppress_health_check=[HealthCheck.too_slow])
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


def shared_recordings(subdir: str = "") -> list[Path]:
    """The shared C3D files (top level, or a sub-folder such as ``formats``); [] when absent."""
    folder = SHARED_MOCAP / subdir
    return sorted(folder.glob("*.c3d")) if folder.is_dir() else []


@pytest.fixture
def shared_mocap() -> Path:
    """Path of ``../shared/data/mocap``; skips the test when the folder is absent."""
    if not SHARED_MOCAP.is_dir():
        pytest.skip("../shared/data/mocap is not available on this machine")
    return SHARED_MOCAP


@pytest.fixture
def small_sample() -> Path:
    """A bundled 29-frame x 54-marker Optotrak recording."""
    return SMALL_SAMPLE


@pytest.fixture
def demo_sample() -> Path:
    """The bundled 3361-frame x 12-marker OptiTrack walking recording."""
    return DEMO_SAMPLE


#: Size of the random-bytes file that stands for a damaged recording in batch folders.
BAD_FILE_BYTES = 4096


@pytest.fixture(scope="module")
def recordings(tmp_path_factory) -> Path:
    """A batch folder: the two bundled samples, random bytes named bad.c3d, and a notes.txt to ignore."""
    folder = tmp_path_factory.mktemp("recordings")
    for sample in (SMALL_SAMPLE, DEMO_SAMPLE):
        shutil.copy(sample, folder / sample.name)
    (folder / "bad.c3d").write_bytes(np.random.default_rng(0).bytes(BAD_FILE_BYTES))
    (folder / "notes.txt").write_text("not a recording: ignored in a directory\n")
    return folder
