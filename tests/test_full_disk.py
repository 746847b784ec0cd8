"""A full disk is exit 4, in one line naming the output the user asked for, and nothing is left behind (issue 25).

The writers are made to fail as a full file system fails them: some bytes written, then
``OSError(ENOSPC)``. ``/dev/full`` gives the real thing for standard output.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
from pathlib import Path

import pytest

from bstcodec import io as bio
from bstcodec.apps import cli
from bstcodec.errors import EXIT_IO

NO_SPACE = os.strerror(errno.ENOSPC)


def _full_disk_write(real):
    """A ``Path.write_bytes`` that writes half of the data and then fails as a full disk does."""

    def write_bytes(self, data):
        real(self, bytes(data)[: len(data) // 2])
        raise OSError(errno.ENOSPC, NO_SPACE)

    return write_bytes


def _full_disk_c3d(motion, path):
    """A C3D writer (``bstcodec.io.WRITERS``) that fails after its first block, as on a full disk."""
    with open(path, "wb") as fh:
        fh.write(b"\0" * 512)
        raise OSError(errno.ENOSPC, NO_SPACE)


def _error_line(capsys) -> str:
    err = capsys.readouterr().err
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1, err
    return lines[0]


def _left(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir())


@pytest.fixture
def encoded(tmp_path, small_sample) -> Path:
    bst = tmp_path / "in" / "s.bst"
    bst.parent.mkdir()
    assert cli.main(["encode", str(small_sample), str(bst), "--rmse", "2mm", "-q"]) == 0
    return bst


def test_encode_onto_a_full_disk(tmp_path, small_sample, monkeypatch, capsys):
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setattr(Path, "write_bytes", _full_disk_write(Path.write_bytes))
    assert cli.main(["encode", str(small_sample), str(out / "s.bst"), "--rmse", "2mm"]) == EXIT_IO
    line = _error_line(capsys)
    assert f"{out / 's.bst'}: cannot write ({NO_SPACE})" in line and "internal error" not in line
    assert ".bstc-" not in line
    assert _left(out) == []


def test_decode_onto_a_full_disk(encoded, tmp_path, monkeypatch, capsys):
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setitem(bio.WRITERS, ".c3d", _full_disk_c3d)
    assert cli.main(["decode", str(encoded), str(out / "o.c3d")]) == EXIT_IO
    line = _error_line(capsys)
    assert f"{out / 'o.c3d'}: cannot write ({NO_SPACE})" in line
    assert ".bstc-" not in line, "the message names the staging file, not the output"
    assert _left(out) == []


@pytest.mark.parametrize("command", ["encode", "decode"])
def test_batch_onto_a_full_disk(command, encoded, tmp_path, small_sample, monkeypatch, capsys):
    """Each file of the batch fails with exit 4 and its output's name; the batch goes on; no stray files."""
    sources = tmp_path / "sources"
    sources.mkdir()
    if command == "encode":
        for name in ("a", "b"):
            (sources / f"{name}.c3d").write_bytes(small_sample.read_bytes())
        monkeypatch.setattr(Path, "write_bytes", _full_disk_write(Path.write_bytes))
        suffix, budget = ".bst", ["--rmse", "2mm"]
    else:
        for name in ("a", "b"):
            (sources / f"{name}.bst").write_bytes(encoded.read_bytes())
        monkeypatch.setitem(bio.WRITERS, ".c3d", _full_disk_c3d)
        suffix, budget = ".c3d", []
    out = tmp_path / "out"
    assert cli.main([command, str(sources), "--out", str(out), "--jobs", "1", *budget]) == EXIT_IO
    err = capsys.readouterr().err
    for name in ("a", "b"):
        assert f"{out / (name + suffix)}: cannot write ({NO_SPACE})" in err, err
    assert "internal error" not in err and ".bstc-" not in err
    assert _left(out) == []


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full here")
def test_decode_to_a_full_standard_output(encoded):
    """``bstc decode x.bst - > /dev/full``: the real ENOSPC, exit 4, one line naming standard output."""
    with open("/dev/full", "wb") as full:
        proc = subprocess.run(
            [sys.executable, "-m", "bstcodec", "decode", str(encoded), "-"],
            stdout=full,
            stderr=subprocess.PIPE,
            timeout=300,
        )
    err = proc.stderr.decode().strip()
    assert proc.returncode == EXIT_IO, err
    assert err == f"bstc: error: standard output: cannot write ({NO_SPACE})"
