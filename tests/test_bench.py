"""Smoke test of ``tools/bench.py --quick`` on the bundled small sample."""

from __future__ import annotations

import importlib.util
import json
import sys
from pathlib import Path

import pytest

from bstcodec.io.samples import SMALL_SAMPLE

BENCH = Path(__file__).resolve().parents[1] / "tools" / "bench.py"
#: Methods every run must report (bstcodec models and lossy peers).
EXPECTED_METHODS = {"bst", "bst-paper", "sz3", "zfp", "qd2-xz", "qd2-zstd"}


def load_bench():
    """Import ``tools/bench.py`` (not a package) as the module ``bench``."""
    spec = importlib.util.spec_from_file_location("bench", BENCH)
    module = importlib.util.module_from_spec(spec)
    sys.modules["bench"] = module
    spec.loader.exec_module(module)
    return module


def test_quick_bench_meets_every_target(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    bench = load_bench()
    out = tmp_path / "out"
    assert bench.main(["--quick", str(SMALL_SAMPLE), "--out", str(out)]) == 0
    capsys.readouterr()

    for name in ("bench.md", "bench.json", "rate_distortion.png"):
        assert (out / name).stat().st_size > 0, name
    doc = json.loads((out / "bench.json").read_text())
    (record,) = doc["recordings"]
    assert record["float32_bytes"] == record["frames"] * record["markers"] * 3 * 4
    results = record["results"]
    assert {r["method"] for r in results} == EXPECTED_METHODS
    for r in results:
        assert r["error"] is None, r
        assert r["nbytes"] > 0, r
        assert r["rmse_mm"] <= r["target_mm"], r
        if r["knob_fail"] is not None:  # the bisection is tight: a slightly larger knob misses
            assert r["knob_fail"] / r["knob"] <= 1 + doc["knob_rel_tol"] + 1e-9, r
    assert "| optotrak |" in (out / "bench.md").read_text()


def test_readme_results_are_the_bench_reports():
    """The README's result blocks are copies of docs/bench (tools/readme_results.py)."""
    from tools import readme_results

    readme = readme_results.README.read_text(encoding="utf-8")
    assert readme_results.render(readme) == readme
    for name in readme_results.BLOCKS:
        assert f"<!-- bench:{name} -->" in readme


def test_ab_speed_compares_this_tree_with_a_revision(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """``tools/ab_speed.py`` against this checkout's HEAD: one line per recording; the same bytes when the
    package is as committed."""
    import shutil
    import subprocess

    root = BENCH.parents[1]

    def git(*args: str) -> int:
        return subprocess.run(["git", "-C", str(root), *args], capture_output=True).returncode

    if shutil.which("git") is None or git("rev-parse", "HEAD"):
        pytest.skip("not a git checkout")
    spec = importlib.util.spec_from_file_location("ab_speed", root / "tools" / "ab_speed.py")
    ab_speed = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(ab_speed)
    folder = tmp_path / "recordings"
    folder.mkdir()
    shutil.copy(SMALL_SAMPLE, folder / SMALL_SAMPLE.name)
    assert ab_speed.main([str(folder), "--base", "HEAD", "--what", "decode", "--rounds", "1"]) == 0
    out = capsys.readouterr().out
    (line,) = [row for row in out.splitlines() if row.startswith(f"{SMALL_SAMPLE.stem} ")]
    assert " base " in line and " this " in line and " paired " in line
    if not git("diff", "--quiet", "HEAD", "--", "bstcodec"):  # the package as committed: the same encoder
        assert line.endswith("same bytes")
    assert "geometric mean of the paired ratios" in out
