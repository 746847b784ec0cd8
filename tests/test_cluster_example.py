"""``tools/cluster_example.py``: the batch of ``bstc encode --out`` on a task engine, run locally.

The Dask run is skipped where dask is not installed (it is in the ``cluster`` extra, not
``test``); the ``concurrent.futures`` run and the fallback always run.
"""

from __future__ import annotations

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

from bstcodec.apps import batch
from bstcodec.errors import EXIT_BAD_INPUT

EXAMPLE = Path(__file__).resolve().parents[1] / "tools" / "cluster_example.py"
WORKERS = "2"


def run_example(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, str(EXAMPLE), *args], capture_output=True, text=True, timeout=300)


def load_example():
    """Import ``tools/cluster_example.py`` as the module ``cluster_example``."""
    spec = importlib.util.spec_from_file_location("cluster_example", EXAMPLE)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def reference(recordings, tmp_path_factory) -> dict[str, bytes]:
    """The outputs of the library batch (what ``bstc encode --out`` writes) for comparison."""
    out = tmp_path_factory.mktemp("reference")
    pairs, _ = batch.plan([str(recordings)], out, ".bst", batch.RECORDING_SUFFIXES)
    results = [batch.encode_file(src, dst, rmse="2mm") for src, dst in pairs]
    assert [r.status for r in results].count(batch.STATUS_DONE) == 2
    return {p.name: p.read_bytes() for p in out.iterdir()}


def outputs(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in folder.iterdir()}


def check_run(proc: subprocess.CompletedProcess, engine: str) -> None:
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    assert f"engine {engine}:" in proc.stdout
    errors = [line for line in proc.stderr.splitlines() if ": error: " in line]
    assert len(errors) == 1 and "bad.c3d" in errors[0], proc.stderr
    assert any(line.split()[:2] == ["encoded", "2"] for line in proc.stdout.splitlines()), proc.stdout


def test_futures_engine(recordings, reference, tmp_path):
    proc = run_example(str(recordings), "--out", str(tmp_path), "--engine", "futures", "--workers", WORKERS)
    check_run(proc, "futures")
    assert outputs(tmp_path) == reference


def test_dask_engine_and_resume(recordings, reference, tmp_path):
    pytest.importorskip("dask.bag", reason="dask is not installed (pip install 'bstcodec[cluster]')")
    proc = run_example(str(recordings), "--out", str(tmp_path), "--engine", "dask", "--workers", WORKERS)
    check_run(proc, "dask")
    assert outputs(tmp_path) == reference
    again = run_example(str(recordings), "--out", str(tmp_path), "--engine", "dask", "--workers", WORKERS)
    assert any(line.split()[:2] == ["skipped", "2"] for line in again.stdout.splitlines()), again.stdout


def test_auto_falls_back_without_dask(recordings, reference, tmp_path, monkeypatch, capsys):
    example = load_example()
    real_find_spec = importlib.util.find_spec
    monkeypatch.setattr(
        example.importlib.util, "find_spec", lambda name, *a: None if name == "dask" else real_find_spec(name, *a)
    )
    status = example.main([str(recordings / "*.c3d"), "--out", str(tmp_path), "--workers", "1"])
    captured = capsys.readouterr()
    assert status == EXIT_BAD_INPUT
    assert "dask is not installed" in captured.err and "falling back to concurrent.futures" in captured.err
    assert "engine futures:" in captured.out
    assert outputs(tmp_path) == reference
