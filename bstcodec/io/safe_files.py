"""Safe file handling for the command line: atomic outputs, ``-`` for pipes."""

from __future__ import annotations

import contextlib
import os
import shutil
import sys
import tempfile
from collections.abc import Iterator
from pathlib import Path

from ..errors import InputError, OutputError, UsageError

STDIO = "-"


def _refuse_terminal_input() -> None:
    """Refuse to read recordings from a terminal, as xz and zstd do: a command would wait for input."""
    if sys.stdin is not None and sys.stdin.isatty():
        raise UsageError("standard input is a terminal: pipe a file in, or name one")


def read_input_bytes(path: str) -> bytes:
    """Bytes of ``path``, or of standard input for ``-``."""
    if path == STDIO:
        _refuse_terminal_input()
        return sys.stdin.buffer.read()
    p = Path(path)
    if not p.is_file():
        raise InputError(f"{path}: no such file")
    try:
        return p.read_bytes()
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from exc


@contextlib.contextmanager
def input_path(path: str, suffix: str) -> Iterator[Path]:
    """A real path for ``path``; standard input is spooled to a temporary file."""
    if path != STDIO:
        yield Path(path)
        return
    _refuse_terminal_input()
    with tempfile.TemporaryDirectory(prefix="bstc-") as tmp:
        spooled = Path(tmp) / f"stdin{suffix}"
        with open(spooled, "wb") as fh:
            shutil.copyfileobj(sys.stdin.buffer, fh)
        yield spooled


def check_output(path: str, force: bool, source: str | None = None) -> None:
    """Refuse to overwrite an existing output unless ``force``, and the input ``source`` even then;
    refuse to write binary data to a terminal unless ``force``, as xz and zstd do."""
    if path == STDIO:
        if not force and sys.stdout is not None and sys.stdout.isatty():
            raise UsageError("standard output is a terminal: redirect it, name a file, or use -f")
        return
    p = Path(path)
    if source is not None and source != STDIO and p.exists() and Path(source).exists() and p.samefile(source):
        raise UsageError(f"{path}: the output would replace the input")
    if p.is_dir():
        raise OutputError(f"{path}: is a directory")
    if p.exists() and not force:
        raise OutputError(f"{path}: already exists (use -f/--force to overwrite)")
    if not p.parent.exists():
        raise OutputError(f"{p.parent}: no such directory")


def make_directory(path: str | Path) -> Path:
    """The output directory ``path``, created with its parents if need be; :class:`OutputError` when it
    is a file or cannot be created."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise OutputError(f"{path}: exists and is not a directory")
    try:
        p.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputError(f"{path}: cannot create the directory ({exc.strerror or exc})") from exc
    return p


@contextlib.contextmanager
def atomic_output(path: str, force: bool, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path that becomes ``path`` only if the block succeeds.

    The temporary file has the final file name, inside a private directory next
    to the output (so writers that record their file name record the right one,
    and the rename is atomic). For ``-`` the finished file is copied to standard
    output. On any failure the temporary directory is removed, so no partial
    output is ever left behind.

    A write that fails (a full disk, a lost mount: an :class:`OSError` in the block, or the
    writer's :class:`OutputError` naming the temporary file) is an :class:`OutputError` that
    names ``path``, the output the user asked for, not the staging file.
    """
    check_output(path, force)
    if path == STDIO:
        directory, name = Path(tempfile.gettempdir()), f"stdout{suffix}"
    else:
        directory, name = Path(path).resolve().parent, Path(path).name
    try:
        tmpdir = Path(tempfile.mkdtemp(prefix=".bstc-", dir=directory))
    except OSError as exc:
        raise _cannot_write(path, exc) from exc
    tmp = tmpdir / name
    try:
        yield tmp
        if path == STDIO:
            with open(tmp, "rb") as fh:
                shutil.copyfileobj(fh, sys.stdout.buffer)
            sys.stdout.buffer.flush()
        else:
            if Path(path).exists() and not force:
                raise OutputError(f"{path}: appeared while writing (use -f/--force to overwrite)")
            os.replace(tmp, path)
    except BrokenPipeError:  # (a reader that stopped early: the command line's quiet exit, not a write error)
        raise
    except OSError as exc:
        raise _cannot_write(path, exc) from exc
    except OutputError as exc:
        if str(tmpdir) not in str(exc):
            raise
        raise OutputError(str(exc).replace(str(tmp), _shown(path)).replace(str(tmpdir), str(directory))) from exc
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)


def _shown(path: str) -> str:
    """An output's name in messages."""
    return "standard output" if path == STDIO else path


def _cannot_write(path: str, exc: OSError) -> OutputError:
    """The one-line error of an output that could not be written (exit status 4)."""
    return OutputError(f"{_shown(path)}: cannot write ({exc.strerror or exc})")


def write_output_bytes(path: str, data: bytes, force: bool) -> None:
    """Write ``data`` atomically to ``path`` (or standard output)."""
    with atomic_output(path, force) as tmp:
        tmp.write_bytes(data)
