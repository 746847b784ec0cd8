"""The bstc command line, through a subprocess: outputs, exit codes, one-line errors."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import bstcodec

BSTC = [sys.executable, "-m", "bstcodec"]


def run(*args: str, cwd: Path | None = None, stdin: bytes | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*BSTC, *args], cwd=cwd, input=stdin, capture_output=True, timeout=300)


def one_line_error(proc: subprocess.CompletedProcess) -> str:
    err = proc.stderr.decode()
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    assert "Traceback" not in err
    return lines[0]


def test_demo(tmp_path):
    proc = run("demo", "-o", str(tmp_path / "demo"))
    assert proc.returncode == 0, proc.stderr.decode()
    assert (tmp_path / "demo" / "walking_optitrack.bst").stat().st_size > 0
    assert (tmp_path / "demo" / "walking_optitrack.decoded.c3d").exists()
    assert "3D RMSE" in proc.stdout.decode()


def test_encode_decode_info_verify(tmp_path, small_sample):
    bst, c3d = tmp_path / "s.bst", tmp_path / "s.c3d"
    assert run("encode", str(small_sample), str(bst), "--rmse", "1mm").returncode == 0
    assert run("decode", str(bst), str(c3d)).returncode == 0
    original, decoded = bstcodec.read(small_sample), bstcodec.read(c3d)
    assert bstcodec.error_of(original, decoded)[0] <= 1.0
    assert decoded.labels == original.labels
    proc = run("info", str(bst), "--json")
    info = json.loads(proc.stdout)
    assert info["frames"] == original.n_frames and info["markers"] == original.n_markers
    assert info["rmse_mm"] <= 1.0
    assert run("info", str(bst)).stdout.decode().count("\n") >= 6
    proc = run("verify", str(bst))
    assert proc.returncode == 0 and "OK" in proc.stdout.decode()


def test_info_of_several_files_goes_past_a_bad_one(tmp_path, small_sample):
    """Like ``xz -l``: every file described, a bad one reported on stderr, the exit status its error's."""
    one, two = tmp_path / "one.bst", tmp_path / "two.bst"
    assert run("encode", str(small_sample), str(one), "--rmse", "1mm").returncode == 0
    assert run("encode", str(small_sample), str(two), "--rmse", "2mm").returncode == 0
    (tmp_path / "bad.bst").write_bytes(b"not a bst file")
    proc = run("info", "one.bst", "bad.bst", "two.bst", cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr.decode()
    out = proc.stdout.decode()
    assert "one.bst" in out and "two.bst" in out and "bad.bst" not in out
    assert one_line_error(proc).startswith("bad.bst: FAILED:")
    proc = run("info", "one.bst", "two.bst", "--json", cwd=tmp_path)
    described = json.loads(proc.stdout)
    assert proc.returncode == 0 and [d["file"] for d in described] == ["one.bst", "two.bst"]
    assert described[0]["rmse_mm"] <= 1.0 < described[1]["rmse_mm"] <= 2.0


def test_default_output_name_and_quiet(tmp_path, small_sample):
    src = tmp_path / "walk.c3d"
    src.write_bytes(small_sample.read_bytes())
    proc = run("encode", str(src))
    assert proc.returncode == 0 and proc.stdout == b""
    assert (tmp_path / "walk.bst").exists()


def test_refuses_to_overwrite_without_force(tmp_path, small_sample):
    out = tmp_path / "x.bst"
    out.write_bytes(b"precious")
    proc = run("encode", str(small_sample), str(out))
    assert proc.returncode == 4
    assert "--force" in one_line_error(proc)
    assert out.read_bytes() == b"precious"
    assert run("encode", str(small_sample), str(out), "-f").returncode == 0
    assert out.read_bytes()[:4] == b"\x89BST"


def test_pipes(tmp_path, small_sample):
    proc = run("encode", "-", "-", "--rmse", "2", stdin=small_sample.read_bytes())
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout[:4] == b"\x89BST"
    back = run("decode", "-", "-", stdin=proc.stdout)
    assert back.returncode == 0
    (tmp_path / "p.c3d").write_bytes(back.stdout)
    assert bstcodec.read(tmp_path / "p.c3d").n_frames == bstcodec.read(small_sample).n_frames


@pytest.mark.parametrize(
    "args, status",
    [
        (("encode", "missing.c3d", "o.bst"), 2),
        (("encode", "{sample}", "o.bst", "--rmse", "2 parsecs"), 1),
        (("encode", "{sample}", "o.bst", "--rmse", "1e-15mm"), 3),
        (("encode", "{sample}", "o.bst", "--bytes", "10"), 3),
        (("encode", "{sample}", "o.bst", "--rmse", "1", "--bytes", "1k"), 1),
        (("encode", "{sample}", "o.bst", "--model", "auto", "--ks", "3"), 1),
        (("decode", "{sample}", "o.c3d"), 2),
        (("frobnicate",), 1),
        (("info", "missing.bst"), 2),
    ],
)
def test_errors_are_one_line_with_meaningful_status(tmp_path, small_sample, args, status):
    proc = run(*(a.format(sample=small_sample) for a in args), cwd=tmp_path)
    assert proc.returncode == status, proc.stderr.decode()
    assert one_line_error(proc).startswith("bstc: error:")
    assert not (tmp_path / "o.bst").exists() and not (tmp_path / "o.c3d").exists()


def test_corrupt_file_leaves_no_output(tmp_path, small_sample):
    bst = tmp_path / "s.bst"
    run("encode", str(small_sample), str(bst))
    data = bytearray(bst.read_bytes())
    data[len(data) // 2] ^= 0x10
    bst.write_bytes(bytes(data))
    proc = run("decode", str(bst), str(tmp_path / "out.c3d"))
    assert proc.returncode == 2
    assert "CRC" in one_line_error(proc)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.bst"]
    assert run("verify", str(bst)).returncode == 2


def test_debug_shows_traceback(tmp_path):
    proc = run("--debug", "encode", str(tmp_path / "missing.c3d"))
    assert proc.returncode == 2
    assert "Traceback" in proc.stderr.decode()


def test_help_and_version():
    assert run("--help").returncode == 0
    assert bstcodec.__version__ in run("--version").stdout.decode()


def test_help_imports_neither_scipy_nor_numba():
    """``bstc --help`` starts without the heavy imports (scipy.fft alone takes about a third of a
    second): they happen where a transform or a kernel first runs."""
    script = (
        "import sys\n"
        "from bstcodec.apps import cli\n"
        "try:\n"
        "    cli.main(['--help'])\n"
        "except SystemExit:\n"
        "    pass\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & {'scipy', 'numba', 'h5py', 'ezc3d'}))\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, timeout=300)
    assert proc.returncode == 0, proc.stderr.decode()
    assert proc.stdout.decode().splitlines()[-1] == "[]"


def test_copies_in_info_and_no_copies_option(tmp_path):
    """A recording with a repeated marker: info reports the copy (and no missing samples); --no-copies has none."""
    rng = np.random.default_rng(0)
    pts = np.cumsum(rng.normal(0, 3, (300, 3, 3)), axis=0)
    pts[:, 2] = pts[:, 0] + 100.0
    src = tmp_path / "rec.npz"
    bstcodec.write(bstcodec.Motion(pts, ["a", "b", "c"], 100.0), src)
    for extra, copied in (((), True), (("--no-copies",), False)):
        bst = tmp_path / f"rec{len(extra)}.bst"
        assert run("encode", str(src), str(bst), "--rmse", "1mm", *extra).returncode == 0
        info = json.loads(run("info", str(bst), "--json").stdout)
        assert info["missing_fraction"] == 0.0
        assert (info["copied_samples"] == 300) is copied and ("COPY" in info["chunks"]) is copied
        assert bstcodec.error_of(bstcodec.Motion(pts, ["a", "b", "c"], 100.0), bstcodec.read(bst))[0] <= 1.0


def test_options_may_come_between_the_file_names(tmp_path, small_sample):
    """As with xz or zstd: ``bstc decode a.bst --frames 2:5 a.c3d`` is ``bstc decode a.bst a.c3d --frames 2:5``."""
    between, after = tmp_path / "between.bst", tmp_path / "after.bst"
    assert run("encode", str(small_sample), "--rmse", "2mm", str(between)).returncode == 0
    assert run("encode", str(small_sample), str(after), "--rmse", "2mm").returncode == 0
    assert between.read_bytes() == after.read_bytes()
    assert run("decode", str(between), "--frames", "2:5", str(tmp_path / "a.c3d")).returncode == 0
    assert run("decode", str(between), str(tmp_path / "b.c3d"), "--frames", "2:5").returncode == 0
    part, same = bstcodec.read(tmp_path / "a.c3d"), bstcodec.read(tmp_path / "b.c3d")
    assert part.n_frames == 3 and np.array_equal(part.points, same.points, equal_nan=True)
    proc = run("info", str(between), "--json", str(after))
    assert proc.returncode == 0 and len(json.loads(proc.stdout)) == 2
    assert "expected one argument" in one_line_error(run("decode", str(between), "--frames"))
    # '--' ends the options: names that begin with '-' after it (Python 3.11's intermixed parse loses them)
    assert run("encode", "-f", "--", str(small_sample), str(tmp_path / "-dash.bst")).returncode == 0
    assert run("decode", "-f", "--", "-dash.bst", "-dash.c3d", cwd=tmp_path).returncode == 0
    assert bstcodec.read(tmp_path / "-dash.c3d").n_frames == bstcodec.read(small_sample).n_frames


def test_an_output_never_replaces_its_input(tmp_path, small_sample):
    """As zstd refuses ``-o`` onto its input: even with -f, an output that is the input (or a link to
    it) is a one-line usage error, and the input is left as it was (a .bst re-encoded, a .bst decoded)."""
    assert run("encode", str(small_sample), "s.bst", cwd=tmp_path).returncode == 0
    before = (tmp_path / "s.bst").read_bytes()
    (tmp_path / "link.bst").symlink_to(tmp_path / "s.bst")
    for command, names in (
        ("encode", ("s.bst", "s.bst")),
        ("encode", ("link.bst", "./s.bst")),
        ("decode", ("s.bst", "s.bst")),
    ):
        proc = run(command, *names, "-f", cwd=tmp_path)
        assert proc.returncode == 1 and "would replace the input" in one_line_error(proc), (command, names)
    assert (tmp_path / "s.bst").read_bytes() == before


def test_an_unknown_output_format_is_refused_by_its_own_name(tmp_path, small_sample):
    """The output's extension is checked before decoding, and the error names the user's path (not the
    temporary file the output is staged in)."""
    bst = tmp_path / "s.bst"
    assert run("encode", str(small_sample), str(bst)).returncode == 0
    proc = run("decode", str(bst), "out.xyz", cwd=tmp_path)
    line = one_line_error(proc)
    assert proc.returncode == 1 and line.startswith("bstc: error: out.xyz: unknown output format '.xyz'")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["s.bst"]


def test_a_wrong_option_is_a_usage_error_before_any_file_is_touched(tmp_path, small_sample):
    """Options are checked before the input is read or the output looked at: a wrong one is exit 1 even
    where the output exists (not 4, 'already exists'), and a batch makes no output directory."""
    source = tmp_path / "s.c3d"
    source.write_bytes(small_sample.read_bytes())
    (tmp_path / "s.bst").write_bytes(b"an earlier output")
    for option in (["--rmse", "2furlongs"], ["--bytes", "1.5x"], ["--analog-error", "0.1"], ["--alpha", "2"]):
        proc = run("encode", "s.c3d", *option, cwd=tmp_path)
        assert proc.returncode == 1, (option, proc.stderr)
        one_line_error(proc)
        proc = run("encode", "s.c3d", "--out", "batch", *option, cwd=tmp_path)
        assert proc.returncode == 1, (option, proc.stderr)
    assert not (tmp_path / "batch").exists()
    assert (tmp_path / "s.bst").read_bytes() == b"an earlier output"


def test_a_directory_without_out_is_a_usage_error(tmp_path, small_sample):
    """``bstc encode DIR`` names the directory and the option that takes one (not an 'unknown format')."""
    (tmp_path / "recordings").mkdir()
    for command in ("encode", "decode"):
        proc = run(command, "recordings", cwd=tmp_path)
        assert proc.returncode == 1
        assert one_line_error(proc) == "bstc: error: recordings: is a directory (for each of its files, give --out DIR)"


def _on_a_terminal(*args: str, cwd: Path) -> tuple[int, str]:
    """Run bstc with standard input and output on a pseudo-terminal: (exit status, what it printed)."""
    import os
    import pty

    controller, terminal = pty.openpty()
    try:
        proc = subprocess.run([*BSTC, *args], cwd=cwd, stdin=terminal, stdout=terminal, stderr=terminal, timeout=300)
        os.close(terminal)
        terminal = -1
        printed = b""
        while True:
            try:
                chunk = os.read(controller, 1 << 16)
            except OSError:  # (the terminal is closed: everything has been read)
                break
            if not chunk:
                break
            printed += chunk
    finally:
        if terminal >= 0:
            os.close(terminal)
        os.close(controller)
    return proc.returncode, printed.decode(errors="replace")


@pytest.mark.skipif(sys.platform == "win32", reason="pseudo-terminals are POSIX")
def test_binary_data_never_goes_to_or_comes_from_a_terminal(tmp_path, small_sample):
    """As xz and zstd: '-' on a terminal is a one-line usage error (-f allows the output), not a screen of
    binary data or a command waiting for keystrokes."""
    bst = tmp_path / "s.bst"
    assert run("encode", str(small_sample), str(bst)).returncode == 0
    status, printed = _on_a_terminal("encode", str(small_sample), "-", cwd=tmp_path)
    assert status == 1 and "standard output is a terminal" in printed and len(printed) < 200
    status, printed = _on_a_terminal("decode", str(bst), "-", cwd=tmp_path)
    assert status == 1 and "standard output is a terminal" in printed
    status, printed = _on_a_terminal("encode", "-", "out.bst", cwd=tmp_path)
    assert status == 1 and "standard input is a terminal" in printed and not (tmp_path / "out.bst").exists()
    status, printed = _on_a_terminal("info", "-", cwd=tmp_path)
    assert status == 1 and "standard input is a terminal" in printed
    status, printed = _on_a_terminal("encode", str(small_sample), "-", "-f", cwd=tmp_path)
    assert status == 0 and len(printed) > 200  # forced: the file itself


def test_two_recordings_are_not_an_input_and_its_output(tmp_path, small_sample):
    """``bstc encode -f a.c3d b.c3d`` (two inputs, as zstd would take them) must not write a .bst over
    b.c3d: an encoder output named as a recording is a one-line usage error."""
    for name in ("a.c3d", "b.c3d"):
        (tmp_path / name).write_bytes(small_sample.read_bytes())
    for output in ("b.c3d", "b.trc", "b.h5:/points"):
        proc = run("encode", "-f", "a.c3d", output, cwd=tmp_path)
        assert proc.returncode == 1 and "named as a recording" in one_line_error(proc)
    assert (tmp_path / "b.c3d").read_bytes() == small_sample.read_bytes()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.c3d", "b.c3d"]


def test_an_output_directory_that_is_a_file_is_an_output_error(tmp_path, small_sample):
    """demo -o, plot -o and a batch's --out naming a file: one line, exit 4 (demo's was an internal error)."""
    (tmp_path / "taken").write_bytes(b"a file")
    assert run("encode", str(small_sample), str(tmp_path / "s.bst")).returncode == 0
    for args in (
        ("demo", "-o", "taken"),
        ("encode", str(small_sample), "--out", "taken"),
        ("plot", "s.bst", "--compare", str(small_sample), "-o", "taken"),
    ):
        proc = run(*args, cwd=tmp_path)
        assert proc.returncode == 4, args
        assert one_line_error(proc) == "bstc: error: taken: exists and is not a directory"
    assert (tmp_path / "taken").read_bytes() == b"a file"
