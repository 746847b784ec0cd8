"""Batch mode (bstcodec.apps.batch): ``bstc encode/decode INPUT... --out DIR --jobs N``.

Through a subprocess (worker processes, exit status, stderr lines, summary) and in
process (the library functions, resume rules, planning, tables).
"""

from __future__ import annotations

import io
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import warnings
from pathlib import Path

import pytest

import bstcodec
from bstcodec.apps import batch, batch_plan, batch_report, cli, info
from bstcodec.errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_IO, EXIT_OK, EXIT_USAGE
from bstcodec.io.samples import DEMO_SAMPLE, SMALL_SAMPLE

BSTC = [sys.executable, "-m", "bstcodec"]
GOOD = (SMALL_SAMPLE.name, DEMO_SAMPLE.name)
#: One report line: ``bstc: <file>: warning|error: <message>``.
REPORT_LINE = re.compile(r"^bstc: (?P<file>.+?): (?P<kind>warning|error): (?P<message>.+)$")
#: Unreadable files of ../shared/data/mocap/formats.
SHARED_BAD = ("no_points_rotation.c3d",)


def run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([*BSTC, *args], capture_output=True, text=True, timeout=300)


def report(stderr: str) -> list[re.Match]:
    """The report lines of stderr; fails on any other line (tracebacks, stray output)."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    matches = [REPORT_LINE.match(line) for line in lines]
    assert all(matches), stderr
    return matches


def errors_of(stderr: str) -> dict[str, str]:
    return {Path(m["file"]).name: m["message"] for m in report(stderr) if m["kind"] == "error"}


def summary_row(stdout: str, name: str) -> list[str]:
    """Cells of one row of the summary table (``encoded``, ``skipped``, ``failed``, ``outputs``)."""
    rows = [line.split() for line in stdout.splitlines() if line.split()[:1] == [name]]
    assert len(rows) == 1, stdout
    return rows[0]


@pytest.fixture(scope="module")
def encoded(recordings, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    """``bstc encode DIR --out OUT --rmse 2mm --jobs 2`` once for the module."""
    out = tmp_path_factory.mktemp("encoded")
    return out, run("encode", str(recordings), "--out", str(out), "--rmse", "2mm", "--jobs", "2")


# --------------------------------------------------------------------------- command line


def test_encode_jobs_2_reports_bad_file_and_goes_on(encoded):
    out, proc = encoded
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    assert errors_of(proc.stderr).keys() == {"bad.c3d"}
    assert sorted(p.name for p in out.iterdir()) == sorted(Path(g).stem + ".bst" for g in GOOD)
    for name in GOOD:
        described = info.summary((out / Path(name).with_suffix(".bst")).read_bytes())
        assert described["rmse_mm"] <= 2.0
    assert summary_row(proc.stdout, "encoded")[1] == "2"
    assert summary_row(proc.stdout, "failed")[1] == "1"
    assert summary_row(proc.stdout, "skipped")[1] == "0"
    worst = max(info.summary(p.read_bytes())["rmse_mm"] for p in out.iterdir())
    assert summary_row(proc.stdout, "outputs")[-2:] == [f"{worst:.3f}", "mm"]
    assert "\r" not in proc.stderr, "no progress bar when stderr is not a terminal"


def test_rerun_skips_done_files(encoded, recordings):
    out, _ = encoded
    before = {p.name: p.stat().st_mtime_ns for p in out.iterdir()}
    proc = run("encode", str(recordings), "--out", str(out), "--rmse", "2mm", "--jobs", "2")
    assert proc.returncode == EXIT_BAD_INPUT
    assert errors_of(proc.stderr).keys() == {"bad.c3d"}
    assert summary_row(proc.stdout, "skipped")[1] == "2"
    assert summary_row(proc.stdout, "encoded")[1] == "0"
    assert {p.name: p.stat().st_mtime_ns for p in out.iterdir()} == before


def test_force_in_process_gives_identical_bytes(encoded, recordings, capsys):
    """--force redoes every file; one in-process job writes the same bytes as two workers."""
    out, _ = encoded
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    status = cli.main(["encode", str(recordings), "--out", str(out), "--rmse", "2mm", "--jobs", "1", "--force"])
    captured = capsys.readouterr()
    assert status == EXIT_BAD_INPUT
    assert summary_row(captured.out, "encoded")[1] == "2"
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_quiet_prints_only_failures(encoded, recordings, capsys):
    out, _ = encoded
    status = cli.main(["encode", str(recordings), "--out", str(out), "--rmse", "2mm", "-q"])
    captured = capsys.readouterr()
    assert status == EXIT_BAD_INPUT and captured.out == ""
    assert errors_of(captured.err).keys() == {"bad.c3d"}


def test_decode_batch_back_to_c3d(encoded, tmp_path):
    out, _ = encoded
    (out / "corrupt.bst").write_bytes((out / "optotrak.bst").read_bytes()[:-20])
    try:
        proc = run("decode", str(out), "--out", str(tmp_path), "--jobs", "2")
    finally:
        (out / "corrupt.bst").unlink()
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    assert errors_of(proc.stderr).keys() == {"corrupt.bst"}
    assert summary_row(proc.stdout, "decoded")[1] == "2"
    for name in GOOD:
        original, decoded = bstcodec.read(SMALL_SAMPLE.parent / name), bstcodec.read(tmp_path / name)
        assert decoded.labels == original.labels
        assert bstcodec.error_of(original, decoded)[0] <= 2.0
    again = run("decode", str(out / "*.bst"), "--out", str(tmp_path), "--to", ".c3d")
    assert again.returncode == EXIT_OK and summary_row(again.stdout, "skipped")[1] == "2"


def test_decode_to_other_format_and_frames(encoded, tmp_path, capsys):
    out, _ = encoded
    status = cli.main(["decode", str(out / "optotrak.bst"), "--out", str(tmp_path), "--to", ".npz", "--frames", "2:7"])
    assert status == EXIT_OK, capsys.readouterr().err
    assert bstcodec.read(tmp_path / "optotrak.npz").n_frames == 5


def test_usage_errors_stop_before_any_work(recordings, tmp_path, capsys):
    for argv in (
        ["decode", str(recordings), "--out", str(tmp_path / "a"), "--to", ".xyz"],
        ["encode", str(recordings), "--out", str(tmp_path / "b"), "--to", ".c3d"],
        ["encode", str(recordings), "--out", str(tmp_path / "c"), "--model", "auto", "--ks", "3"],
        ["encode", str(recordings), "--out", str(tmp_path / "d"), "--rmse", "two"],
        ["encode", str(recordings), "--out", str(tmp_path / "e"), "--jobs", "-1"],
        ["encode", str(tmp_path / "empty"), "--out", str(tmp_path / "f")],
        ["encode", "-", "--out", str(tmp_path / "g")],
    ):
        (tmp_path / "empty").mkdir(exist_ok=True)
        assert cli.main(argv) == EXIT_USAGE, argv
        err = capsys.readouterr().err
        assert len(err.strip().splitlines()) == 1 and err.startswith("bstc: error: "), err
    assert not any((tmp_path / name).exists() and any((tmp_path / name).iterdir()) for name in "abcdefg")


def test_missing_input_is_a_failure(tmp_path, capsys):
    status = cli.main(["encode", str(SMALL_SAMPLE), str(tmp_path / "nothing*.c3d"), "--out", str(tmp_path / "o")])
    captured = capsys.readouterr()
    assert status == EXIT_BAD_INPUT
    assert errors_of(captured.err) == {"nothing*.c3d": "no such file, directory or match"}
    assert (tmp_path / "o" / "optotrak.bst").is_file()


def test_colliding_outputs_are_refused(tmp_path, capsys):
    for folder in ("a", "b"):
        (tmp_path / folder).mkdir()
        shutil.copy(SMALL_SAMPLE, tmp_path / folder / "walk.c3d")
    status = cli.main(["encode", str(tmp_path / "a"), str(tmp_path / "b"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert status == EXIT_USAGE and "walk.bst" in err and "separate --out" in err
    assert list((tmp_path / "out").iterdir()) == []


def test_recursive_mirrors_folders(tmp_path, capsys):
    for folder in ("a", "b"):
        (tmp_path / "in" / folder).mkdir(parents=True)
        shutil.copy(SMALL_SAMPLE, tmp_path / "in" / folder / "walk.c3d")
    argv = ["encode", str(tmp_path / "in"), "--out", str(tmp_path / "out"), "--recursive", "--rmse", "4mm"]
    assert cli.main(argv) == EXIT_OK, capsys.readouterr().err
    assert sorted(p.relative_to(tmp_path / "out").as_posix() for p in (tmp_path / "out").rglob("*.bst")) == [
        "a/walk.bst",
        "b/walk.bst",
    ]
    assert "no input files" in _usage_error(["encode", str(tmp_path / "in"), "--out", str(tmp_path / "o2")], capsys)


def _usage_error(argv: list[str], capsys) -> str:
    assert cli.main(argv) == EXIT_USAGE
    return capsys.readouterr().err


def test_progress_bar_on_a_terminal(encoded, recordings, monkeypatch, capsys):
    out, _ = encoded

    class Terminal(io.StringIO):
        def isatty(self) -> bool:
            return True

    terminal = Terminal()
    monkeypatch.setattr(sys, "stderr", terminal)
    cli.main(["encode", str(recordings), "--out", str(out), "--rmse", "2mm"])
    text = terminal.getvalue()
    assert "\r[" + "#" * batch_report.PROGRESS_WIDTH + "] 3/3 files" in text
    assert "bstc: " + str(recordings / "bad.c3d") + ": error: " in text
    assert summary_row(capsys.readouterr().out, "skipped")[1] == "2"


# --------------------------------------------------------------------------- library


def test_encode_file_never_raises(recordings, tmp_path):
    bad = batch.encode_file(recordings / "bad.c3d", tmp_path / "bad.bst", rmse="2mm")
    assert bad.status == batch.STATUS_FAILED and bad.exit_code == EXIT_BAD_INPUT and not bad.ok
    assert not bad.message.startswith(str(recordings)), "the path is not repeated in the message"
    assert not (tmp_path / "bad.bst").exists()
    assert batch.encode_file(tmp_path / "missing.c3d", tmp_path / "m.bst").exit_code == EXIT_BAD_INPUT
    usage = batch.encode_file(SMALL_SAMPLE, tmp_path / "u.bst", rmse="fast")
    assert usage.exit_code == EXIT_USAGE
    good = batch.encode_file(SMALL_SAMPLE, tmp_path / "s.bst", rmse="2mm")
    assert good.status == batch.STATUS_DONE and good.bytes_out == (tmp_path / "s.bst").stat().st_size
    assert good.bytes_in == SMALL_SAMPLE.stat().st_size and 0 < good.rmse <= 2.0
    assert pickle.loads(pickle.dumps(good)) == good


def test_resume_rules(tmp_path):
    dst = tmp_path / "s.bst"
    assert batch.encode_file(SMALL_SAMPLE, dst, rmse="2mm").status == batch.STATUS_DONE
    assert batch.encode_file(SMALL_SAMPLE, dst, rmse="0.2cm").status == batch.STATUS_SKIPPED
    other = batch.encode_file(SMALL_SAMPLE, dst, rmse="1mm")
    assert other.exit_code == EXIT_IO and "RMSE budget 2 mm" in other.message
    assert batch.encode_file(SMALL_SAMPLE, dst, bytes="2k").exit_code == EXIT_IO
    assert batch.encode_file(DEMO_SAMPLE, dst, rmse="2mm").exit_code == EXIT_IO, "another source"
    data = dst.read_bytes()
    dst.write_bytes(data[:-1])
    broken = batch.encode_file(SMALL_SAMPLE, dst, rmse="2mm")
    assert broken.exit_code == EXIT_IO and "not a sound .bst" in broken.message
    assert dst.read_bytes() == data[:-1], "a file the batch did not write is never replaced without --force"
    assert batch.encode_file(SMALL_SAMPLE, dst, rmse="2mm", force=True).status == batch.STATUS_DONE
    assert dst.read_bytes() == data


def test_warnings_are_collected_per_file(tmp_path):
    def work(src: str, dst: str) -> batch.FileResult:
        warnings.warn(f"{src}: 3 analog channels are not stored", bstcodec.DataLossWarning, stacklevel=1)
        return batch.FileResult(src, dst, batch.STATUS_DONE)

    result = batch._guarded(work, "trial.c3d", str(tmp_path / "trial.bst"))
    assert result.warnings == ["3 analog channels are not stored"]
    assert batch.report_lines(result) == ["bstc: trial.c3d: warning: 3 analog channels are not stored"]
    assert batch.report_lines(result, quiet=True) == []


def test_find_inputs(tmp_path):
    (tmp_path / "sub").mkdir()
    for name in ("a.c3d", "b.TRC", "c.bst", ".hidden.c3d", "sub/d.c3d", "notes.md"):
        (tmp_path / name).write_bytes(b"")
    suffixes = batch.RECORDING_SUFFIXES
    files, missing = batch_plan.find_inputs([str(tmp_path), str(tmp_path / "a.c3d"), "nope.c3d"], suffixes)
    assert [Path(f).name for f, _ in files] == ["a.c3d", "b.TRC"] and missing == ["nope.c3d"]
    files, _ = batch_plan.find_inputs([str(tmp_path)], suffixes, recursive=True)
    assert [(Path(f).name, str(folder)) for f, folder in files] == [("a.c3d", "."), ("b.TRC", "."), ("d.c3d", "sub")]
    files, _ = batch_plan.find_inputs([str(tmp_path / "*"), str(tmp_path / "notes.md")], suffixes)
    names = [Path(f).name for f, _ in files]
    assert names == ["a.c3d", "b.TRC", "d.c3d", "notes.md"], "a glob's directories are scanned; named files are kept"
    files, _ = batch_plan.find_inputs([str(tmp_path / "**" / "*.c3d")], suffixes, recursive=True)
    assert sorted(Path(f).name for f, _ in files) == ["a.c3d", "d.c3d"]


def test_summary_table_and_exit_status():
    results = [
        batch.FileResult("a.c3d", "a.bst", batch.STATUS_DONE, 1000, 10, 1.5),
        batch.FileResult("b.c3d", "b.bst", batch.STATUS_SKIPPED, 3000, 30, 1.9),
        batch.FileResult("c.c3d", "c.bst", batch.STATUS_FAILED, 50, 0, None, "bad", EXIT_BAD_INPUT),
        batch.FileResult("d.c3d", "d.bst", batch.STATUS_FAILED, 50, 0, None, "budget", 3),
    ]
    table = batch.summary_table(results)
    assert summary_row(table, "encoded") == ["encoded", "1", "1,000", "10", "100.0x", "1.500", "mm"]
    assert summary_row(table, "outputs") == ["outputs", "2", "4,000", "40", "100.0x", "1.900", "mm"]
    assert summary_row(table, "failed")[:3] == ["failed", "2", "100"]
    assert table.splitlines()[-1] == "worst RMSE 1.900 mm: b.c3d"
    assert batch.exit_status(results) == 3
    assert batch.exit_status(results[:2]) == EXIT_OK
    assert "decoded" in batch.summary_table(results, decoding=True)
    assert len(batch.file_table(results).splitlines()) == 1 + len(results)


# --------------------------------------------------------------------------- shared recordings


def test_shared_recordings_jobs_2(shared_mocap, tmp_path):
    """Real recordings, a glob, and the unreadable SGI and no-points files of formats/."""
    inputs = [str(shared_mocap / "kinematics_racing_[ps]*.c3d"), str(shared_mocap / "optotrak.c3d")]
    inputs += [str(shared_mocap / "formats" / name) for name in SHARED_BAD]
    proc = run("encode", *inputs, "--out", str(tmp_path / "bst"), "--rmse", "2mm", "--jobs", "2")
    assert proc.returncode == EXIT_BAD_INPUT, proc.stderr
    assert errors_of(proc.stderr).keys() == set(SHARED_BAD)
    assert summary_row(proc.stdout, "encoded")[1] == "4"
    back = run("decode", str(tmp_path / "bst"), "--out", str(tmp_path / "c3d"), "--jobs", "2")
    assert back.returncode == EXIT_OK, back.stderr
    assert summary_row(back.stdout, "decoded")[1] == "4"
    assert sorted(p.stem for p in (tmp_path / "c3d").iterdir()) == sorted(p.stem for p in (tmp_path / "bst").iterdir())
    with warnings.catch_warnings():  # the originals' analog channels: reading them warns (not stored in .bst yet)
        warnings.simplefilter("ignore", bstcodec.DataLossWarning)
        for decoded in (tmp_path / "c3d").iterdir():
            original = bstcodec.read(shared_mocap / decoded.name)
            assert bstcodec.error_of(original, bstcodec.read(decoded))[0] <= 2.0


#: Name of the file on which :func:`_dies_on_one_file` kills its worker process.
KILLER = "killer.c3d"


def _dies_on_one_file(src: str, dst: str) -> batch.FileResult:
    """A worker whose process dies (as on a crash in ezc3d or h5py) on ``KILLER`` and succeeds on the rest."""
    if Path(src).name == KILLER:
        os.kill(os.getpid(), signal.SIGKILL)
    return batch.FileResult(src, dst, batch.STATUS_DONE)


def test_a_worker_that_dies_fails_its_file_alone():
    # a dead worker breaks its pool: the files in progress and those not started all failed with it
    names = [f"f{i}.c3d" for i in range(3)] + [KILLER] + [f"g{i}.c3d" for i in range(4)]
    pairs = [(name, name + ".bst") for name in names]
    seen: list[str] = []
    results = batch.run_files(_dies_on_one_file, pairs, jobs=2, on_result=lambda r: seen.append(r.path))
    assert [r.path for r in results] == names
    assert sorted(seen) == sorted(names)
    statuses = {r.path: r.status for r in results}
    assert statuses.pop(KILLER) == batch.STATUS_FAILED
    assert set(statuses.values()) == {batch.STATUS_DONE}
    killed = results[names.index(KILLER)]
    assert "worker process died on this file" in killed.message
    assert killed.exit_code == EXIT_INTERNAL
