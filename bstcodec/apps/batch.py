"""Batch mode: encode or decode many files into one directory, in parallel processes.

``bstc encode INPUT... --out DIR [--rmse 2mm] [--jobs N]`` and
``bstc decode INPUT... --out DIR [--to .c3d] [--jobs N]``.

Inputs
    Files, directories and glob patterns (quote them: ``"data/*.c3d"``; ``**``
    with ``--recursive``). A directory contributes its files with a known input
    extension (encode: the recording formats of :mod:`bstcodec.io`; decode:
    ``.bst``), hidden files excluded, sub-directories only with ``--recursive``.
    A glob expands to the files and directories it matches, filtered the same
    way. A file named explicitly is taken whatever its extension. The same file
    reached twice is processed once.
Outputs
    ``DIR/<stem><to>``; files found in sub-directories with ``--recursive`` keep
    their relative folder under ``DIR``. Two inputs that would write the same
    output (compared case-insensitively where ``DIR`` is on a case-insensitive
    file system) are refused before any work, exit status 1. Every output is
    written atomically (temporary file and rename), so an interrupted batch
    leaves only complete files.
Resume
    An existing output is skipped (status ``skipped``) unless ``--force``. For
    encode it must be a sound ``.bst`` file (every CRC and chunk parsed) whose
    ``stat`` chunk records a source of the same size and the same RMSE or size
    budget (other options are not recorded, so not compared); otherwise the
    file is a failure (exit status 4) and is left untouched.
Failures
    A file that cannot be done is reported in one line on stderr,
    ``bstc: <file>: error: <message>``, and the batch goes on. A warning (for
    example channels a format cannot hold) is one line ``bstc: <file>: warning:
    <message>``.
Exit status
    0 when every file was done or skipped, else the highest exit status among
    the failures: 1 usage (bad option for the files), 2 bad input, 3 budget
    cannot be met, 4 output cannot be written, 70 internal error. Usage errors
    of the batch itself (bad ``--to``, colliding outputs, no input) stop it
    before any work with status 1.
Library use
    :func:`encode_file` and :func:`decode_file` do one file with the same resume
    rules, never raise for a bad file and return a picklable :class:`FileResult`:
    map them over :func:`plan` with any engine (``docs/cluster.md``).
"""

from __future__ import annotations

import collections
import concurrent.futures
import functools
import glob
import math
import multiprocessing
import os
import signal
import sys
import tempfile
import time
import warnings
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from .. import threads
from ..codec import DEFAULT_RMSE_MM, check_options
from ..errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OK, BstError, FormatError, OutputError, UsageError
from ..format import bitstream
from ..io import BST_EXTENSIONS, HDF5_EXTENSIONS, RECORDING_EXTENSIONS, WRITERS, safe_files, split_dataset_path
from ..units import parse_length, parse_size
from . import PROG, allocator
from .jobs import decode_path, encode_options, encode_path, parse_frames

STATUS_DONE = "done"
STATUS_SKIPPED = "skipped"
STATUS_FAILED = "failed"
#: Characters that make an input argument a glob pattern.
GLOB_CHARACTERS = frozenset("*?[")
#: Start method of the worker processes: the same on every platform, and safe
#: in a parent that already runs threads (BLAS), unlike ``fork``.
START_METHOD = "spawn"
#: Width of the progress bar in characters.
PROGRESS_WIDTH = 30
#: Relative tolerance when comparing a requested RMSE budget with the float32 one recorded in a file.
BUDGET_RTOL = 1e-6

#: A worker: ``worker(source, output) -> FileResult``.
Worker = Callable[[str, str], "FileResult"]
#: Extensions a directory or glob contributes to ``encode``: every recording format of :mod:`bstcodec.io`.
RECORDING_SUFFIXES = RECORDING_EXTENSIONS
#: Extensions a directory or glob contributes to ``decode``.
BST_SUFFIXES = frozenset(BST_EXTENSIONS)
#: Extensions ``decode --to`` can write.
OUTPUT_SUFFIXES = frozenset({*WRITERS, *HDF5_EXTENSIONS})


# --------------------------------------------------------------------------- one file


@dataclass
class FileResult:
    """What became of one file of a batch.

    Attributes
    ----------
    path
        The input, as given.
    output
        The output path.
    status
        ``"done"``, ``"skipped"`` (the output already existed) or ``"failed"``.
    bytes_in, bytes_out
        Sizes of the input and output files (0 when unknown or not written).
    rmse
        3D RMSE in mm recorded by the encoder in the ``.bst`` file (``None`` if unknown).
    message
        Why the file failed (without the input path), else ``""``.
    exit_code
        Exit status of the failure (:mod:`bstcodec.errors`), 0 when not failed.
    warnings
        Warning messages raised while doing the file (without the input path).
    seconds
        Wall time spent on the file.
    """

    path: str
    output: str
    status: str
    bytes_in: int = 0
    bytes_out: int = 0
    rmse: float | None = None
    message: str = ""
    exit_code: int = EXIT_OK
    warnings: list[str] = field(default_factory=list)
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        """True when the file was done or skipped."""
        return self.status != STATUS_FAILED


def encode_file(
    src: str | os.PathLike, dst: str | os.PathLike, *, force: bool = False, rate: float | None = None, **options
) -> FileResult:
    """Encode one recording into one ``.bst`` file; never raises for a bad file.

    Parameters
    ----------
    src
        Input recording (``.c3d``, ``.trc``, ``.csv``, ``.npy``, ``.npz``, ``.h5``, ...).
    dst
        Output ``.bst`` path; its directory must exist.
    force
        Redo the file even if ``dst`` exists.
    rate
        Frame rate (Hz) for inputs that store none.
    **options
        Keyword arguments of :func:`bstcodec.encode` (``rmse="2mm"``, ``bytes``, ``model``, ...).

    Returns
    -------
    FileResult
        ``skipped`` if ``dst`` already holds a sound ``.bst`` made from this source with this
        budget (see the module docstring), ``done`` once written, else ``failed`` with the reason.
    """

    def work(source: str, output: str) -> FileResult:
        if not force and Path(output).is_file():
            return _resume_encoded(source, output, options)
        data = encode_path(source, output, force=force, rate=rate, **options)
        return FileResult(source, output, STATUS_DONE, _size(source), len(data), _recorded_rmse(data))

    return _guarded(work, os.fspath(src), os.fspath(dst))


def decode_file(
    src: str | os.PathLike, dst: str | os.PathLike, *, force: bool = False, frames: slice | None = None
) -> FileResult:
    """Decode one ``.bst`` file into one recording; never raises for a bad file.

    Parameters
    ----------
    src
        Input ``.bst`` file.
    dst
        Output recording; the extension chooses the format. Its directory must exist.
    force
        Redo the file even if ``dst`` exists.
    frames
        Decode only this frame range.

    Returns
    -------
    FileResult
        ``skipped`` if ``dst`` exists, ``done`` once written, else ``failed`` with the reason.
        ``rmse`` is the error recorded by the encoder, when the file has it.
    """

    def work(source: str, output: str) -> FileResult:
        if not force and Path(output).is_file():
            return FileResult(source, output, STATUS_SKIPPED, _size(source), _size(output), _file_rmse(source))
        data = decode_path(source, output, force=force, frames=frames)
        return FileResult(source, output, STATUS_DONE, len(data), _size(output), _recorded_rmse(data))

    return _guarded(work, os.fspath(src), os.fspath(dst))


def _guarded(work: Callable[[str, str], FileResult], src: str, dst: str) -> FileResult:
    """Run ``work(src, dst)``: failures become a failed result, warnings are collected in it."""
    start = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        try:
            result = work(src, dst)
        except BstError as exc:
            result = _failed(src, dst, str(exc), exc.exit_code)
        except Exception as exc:  # noqa: BLE001 - one bad file must not stop a batch
            result = _failed(src, dst, f"internal error: {type(exc).__name__}: {exc}", EXIT_INTERNAL)
    result.warnings = _unique(_strip_path(str(w.message), src) for w in caught)
    result.seconds = time.perf_counter() - start
    return result


def _failed(src: str, dst: str, message: str, exit_code: int) -> FileResult:
    return FileResult(src, dst, STATUS_FAILED, _size(src), 0, None, _strip_path(message, src), exit_code)


def _resume_encoded(src: str, dst: str, options: dict) -> FileResult:
    """The result for an existing output: skipped when it is a sound, matching ``.bst`` file."""
    try:
        data = Path(dst).read_bytes()
    except OSError as exc:
        raise OutputError(f"{dst}: exists but cannot be read ({exc.strerror or exc})") from exc
    try:
        stats = bitstream.read(data).coded.stats
    except FormatError as exc:
        raise OutputError(f"{dst}: exists but is not a sound .bst file ({exc}); use -f/--force to redo it") from exc
    reason = _stale_reason(stats, _size(src), options) if stats is not None else None
    if reason is not None:
        raise OutputError(f"{dst}: exists but {reason}; use -f/--force to redo it")
    return FileResult(src, dst, STATUS_SKIPPED, _size(src), len(data), stats.rmse_mm if stats else None)


def _stale_reason(stats: bitstream.Stats, source_size: int, options: dict) -> str | None:
    """Why an existing ``.bst`` file does not answer this request (``None`` if it does).

    Only what the ``stat`` chunk records is compared: the source size and the RMSE or
    size budget (not the model options, ``--lossless`` or the ``--max-error`` bound).
    """
    if stats.source_bytes and source_size and stats.source_bytes != source_size:
        return f"was made from a source of {stats.source_bytes} bytes, not {source_size}"
    want = budget_of(options)
    have = (stats.target_rmse_mm or None, stats.target_bytes or None)
    if _same_budget(have, want):
        return None
    return f"was made with {_budget_text(*have)} (this run asks for {_budget_text(*want)})"


def _same_budget(have: tuple[float | None, int | None], want: tuple[float | None, int | None]) -> bool:
    (have_rmse, have_bytes), (want_rmse, want_bytes) = have, want
    if have_bytes != want_bytes or (have_rmse is None) != (want_rmse is None):
        return False
    return have_rmse is None or math.isclose(have_rmse, want_rmse, rel_tol=BUDGET_RTOL)


def budget_of(options: dict) -> tuple[float | None, int | None]:
    """(RMSE budget in mm, byte budget) that :func:`bstcodec.encode` records for these options.

    ``(None, None)`` for ``lossless`` and for ``max_error`` without ``rmse``; the default
    is :data:`bstcodec.codec.DEFAULT_RMSE_MM`. Raises :class:`UsageError` for unreadable values.
    """
    if options.get("bytes") is not None:
        return None, parse_size(options["bytes"])
    if options.get("rmse") is not None:
        return parse_length(options["rmse"]), None
    if options.get("max_error") is not None:
        parse_length(options["max_error"])
        return None, None
    return (None if options.get("lossless") else DEFAULT_RMSE_MM), None


def _budget_text(rmse: float | None, size: int | None) -> str:
    if size is not None:
        return f"size budget {size} bytes"
    if rmse is not None:
        return f"RMSE budget {rmse:.6g} mm"
    return "no RMSE or size budget"


def _recorded_rmse(data: bytes) -> float | None:
    """3D RMSE (mm) in the ``stat`` chunk of ``.bst`` data, ``None`` without one."""
    stats = bitstream.read(data).coded.stats
    return None if stats is None else float(stats.rmse_mm)


def _file_rmse(path: str) -> float | None:
    """:func:`_recorded_rmse` of a file, ``None`` when it cannot be read."""
    try:
        return _recorded_rmse(Path(path).read_bytes())
    except (OSError, BstError):
        return None


def _size(path: str) -> int:
    try:
        return split_dataset_path(path)[0].stat().st_size
    except (OSError, BstError):
        return 0


def _strip_path(message: str, path: str) -> str:
    """``message`` without a leading ``"<path>: "`` (the report line names the file already)."""
    prefix = f"{path}: "
    return message[len(prefix) :] if message.startswith(prefix) else message


def _unique(messages: Iterable[str]) -> list[str]:
    return list(dict.fromkeys(messages))


# --------------------------------------------------------------------------- planning


def find_inputs(
    patterns: Sequence[str], suffixes: Iterable[str], *, recursive: bool = False
) -> tuple[list[tuple[str, Path]], list[str]]:
    """Expand input arguments into files.

    Parameters
    ----------
    patterns
        Files, directories and glob patterns.
    suffixes
        Extensions (lower case, with the dot) selected in directories and glob matches.
    recursive
        Look into sub-directories of directories, and let ``**`` in a glob match them.

    Returns
    -------
    files
        ``(file, folder)`` in argument order, each file once; ``folder`` is the file's
        directory relative to the directory argument that found it (``Path()`` otherwise).
    unmatched
        The arguments that name nothing.
    """
    wanted = frozenset(suffixes)
    found: dict[str, tuple[str, Path]] = {}
    unmatched = []
    for pattern in patterns:
        files = list(_expand(pattern, wanted, recursive))
        if not files and not Path(pattern).is_dir():
            unmatched.append(pattern)
        for file, folder in files:
            found.setdefault(os.path.realpath(file), (file, folder))
    return list(found.values()), unmatched


def _expand(pattern: str, suffixes: frozenset[str], recursive: bool) -> Iterator[tuple[str, Path]]:
    path = Path(pattern)
    if path.is_dir():
        yield from _scan(path, suffixes, recursive)
    elif path.is_file() or _is_dataset_path(pattern):
        yield pattern, Path()
    elif GLOB_CHARACTERS & set(pattern):
        for match in sorted(glob.glob(pattern, recursive=recursive)):
            if Path(match).is_dir():
                yield from _scan(Path(match), suffixes, recursive)
            elif Path(match).suffix.lower() in suffixes and not Path(match).name.startswith("."):
                yield match, Path()


def _is_dataset_path(pattern: str) -> bool:
    """``file.h5:/dataset`` of an existing file."""
    try:
        file, dataset = split_dataset_path(pattern)
    except UsageError:
        return False
    return dataset is not None and file.is_file()


def _scan(directory: Path, suffixes: frozenset[str], recursive: bool) -> Iterator[tuple[str, Path]]:
    """Files of ``directory`` with one of ``suffixes``, sorted; hidden files and folders excluded."""
    for entry in sorted(directory.iterdir(), key=lambda p: p.name):
        if entry.name.startswith("."):
            continue
        if entry.is_dir() and recursive:
            for file, folder in _scan(entry, suffixes, recursive):
                yield file, Path(entry.name) / folder
        elif entry.is_file() and entry.suffix.lower() in suffixes:
            yield str(entry), Path()


def plan(
    patterns: Sequence[str], outdir: str | os.PathLike, to: str, suffixes: Iterable[str], *, recursive: bool = False
) -> tuple[list[tuple[str, str]], list[str]]:
    """Pair every input file with its output ``outdir/<folder>/<stem><to>``.

    Parameters
    ----------
    patterns, suffixes, recursive
        As for :func:`find_inputs`.
    outdir
        Output directory (created, with the sub-folders the outputs need).
    to
        Output extension, e.g. ``".bst"``.

    Returns
    -------
    pairs
        ``(source, output)`` in input order.
    unmatched
        The arguments that name nothing.

    Raises
    ------
    UsageError
        When two inputs would write the same output.
    OutputError
        When ``outdir`` cannot be created or written.
    """
    out = safe_files.make_directory(Path(outdir))
    files, unmatched = find_inputs(patterns, suffixes, recursive=recursive)
    pairs = [(src, str(out / folder / (split_dataset_path(src)[0].stem + to))) for src, folder in files]
    _refuse_collisions(pairs, _case_insensitive(out))
    for folder in sorted({folder for _, folder in files if folder != Path()}):
        safe_files.make_directory(out / folder)
    return pairs, unmatched


def _case_insensitive(directory: Path) -> bool:
    """Whether file names in ``directory`` ignore case (macOS, Windows), probed with a temporary file."""
    try:
        fd, name = tempfile.mkstemp(prefix=".bstc-CaseProbe-", dir=directory)
    except OSError as exc:
        raise OutputError(f"{directory}: cannot write in the output directory ({exc.strerror or exc})") from exc
    os.close(fd)
    try:
        return os.path.exists(os.path.join(directory, os.path.basename(name).swapcase()))
    finally:
        os.unlink(name)


def _refuse_collisions(pairs: list[tuple[str, str]], fold_case: bool) -> None:
    by_output: dict[str, list[str]] = {}
    for src, dst in pairs:
        by_output.setdefault(dst.casefold() if fold_case else dst, []).append(src)
    clashes = [sources for sources in by_output.values() if len(sources) > 1]
    if clashes:
        first = clashes[0]
        target = next(dst for src, dst in pairs if src == first[0])
        raise UsageError(
            f"{len(clashes)} output name(s) would be written by several inputs, e.g. {target} by "
            f"{', '.join(first)}; rename them or give them separate --out directories"
        )


# --------------------------------------------------------------------------- running


def run_files(
    worker: Worker,
    pairs: Sequence[tuple[str, str]],
    *,
    jobs: int = 1,
    on_result: Callable[[FileResult], None] | None = None,
    say: Callable[[str], None] | None = None,
) -> list[FileResult]:
    """Run ``worker(source, output)`` on every pair, in ``jobs`` processes (1: in this process).

    Parameters
    ----------
    worker
        A picklable function such as ``functools.partial(encode_file, rmse="2mm")``.
    pairs
        ``(source, output)`` pairs, e.g. from :func:`plan`.
    jobs
        Number of worker processes.
    on_result
        Called in this process with each result as it arrives (in completion order).
    say
        Prints a line for the user (default: to stderr): the notice when Ctrl-C stops the workers.

    Returns
    -------
    list of FileResult
        In the order of ``pairs`` (the outputs themselves do not depend on ``jobs``).
    """
    notify = on_result or (lambda result: None)
    if jobs <= 1 or len(pairs) <= 1:
        results = []
        for src, dst in pairs:
            results.append(worker(src, dst))
            notify(results[-1])
        return results
    return _run_pool(worker, pairs, min(jobs, len(pairs)), notify, say or _say)


def _run_pool(
    worker: Worker,
    pairs: Sequence[tuple[str, str]],
    jobs: int,
    notify: Callable[[FileResult], None],
    say: Callable[[str], None],
) -> list[FileResult]:
    """Worker processes; on Ctrl-C the files not started are dropped and those in progress finish.

    A worker process that dies (a crash in a library below bstcodec on a
    damaged file, the kernel's out-of-memory killer) breaks its pool; only the
    files in progress then are suspect. Each of them is run again alone, so
    that the one that kills its worker is the only one failed for it, and the
    batch goes on with a new pool.
    """
    results: list[FileResult | None] = [None] * len(pairs)
    waiting = collections.deque(range(len(pairs)))
    while waiting:
        for i in _pool_round(worker, pairs, jobs, waiting, results, notify, say):
            results[i] = _run_alone(worker, *pairs[i])
            notify(results[i])
    return results  # type: ignore[return-value]


def _pool_round(
    worker: Worker,
    pairs: Sequence[tuple[str, str]],
    jobs: int,
    waiting: collections.deque,
    results: list[FileResult | None],
    notify: Callable[[FileResult], None],
    say: Callable[[str], None],
) -> list[int]:
    """Run the ``waiting`` files, at most ``jobs`` at a time, until done or the pool breaks.

    Returns
    -------
    The indices of the files in progress when the pool broke (empty when it did not).
    """
    context = multiprocessing.get_context(START_METHOD)
    pool = concurrent.futures.ProcessPoolExecutor(max_workers=jobs, mp_context=context, initializer=_start_worker)
    running: dict[concurrent.futures.Future, int] = {}
    broken: list[int] = []
    try:
        while (waiting or running) and not broken:
            while waiting and len(running) < jobs:
                i = waiting.popleft()
                running[pool.submit(worker, *pairs[i])] = i
            done, _ = concurrent.futures.wait(running, return_when=concurrent.futures.FIRST_COMPLETED)
            for future in done:
                i = running.pop(future)
                if isinstance(future.exception(), BrokenProcessPool):
                    broken.append(i)
                else:
                    results[i] = _outcome(future, *pairs[i])
                    notify(results[i])
    except BaseException:
        say(f"{PROG}: stopping: letting the files in progress finish")
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    return broken + sorted(running.values())


def _run_alone(worker: Worker, src: str, dst: str) -> FileResult:
    """``worker(src, dst)`` in a pool of its own; a worker that dies fails this file alone."""
    context = multiprocessing.get_context(START_METHOD)
    with concurrent.futures.ProcessPoolExecutor(max_workers=1, mp_context=context, initializer=_start_worker) as pool:
        future = pool.submit(worker, src, dst)
        concurrent.futures.wait([future])
    if isinstance(future.exception(), BrokenProcessPool):
        message = "internal error: the worker process died on this file (a crash below bstcodec, or out of memory)"
        return _failed(src, dst, message, EXIT_INTERNAL)
    return _outcome(future, src, dst)


def _say(line: str) -> None:
    print(line, file=sys.stderr, flush=True)


def _start_worker() -> None:
    """Worker initializer: Ctrl-C is for the parent, which stops the batch between files; memory is kept;
    one thread per worker (the workers share the cores)."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    allocator.keep_freed_memory()
    threads.set_threads(1)


def _outcome(future: concurrent.futures.Future, src: str, dst: str) -> FileResult:
    """The result of a future; a dead worker process becomes a failed result."""
    try:
        return future.result()
    except Exception as exc:  # noqa: BLE001 - e.g. BrokenProcessPool when a worker is killed
        return _failed(src, dst, f"internal error: worker process failed: {type(exc).__name__}: {exc}", EXIT_INTERNAL)


def exit_status(results: Iterable[FileResult]) -> int:
    """0 when no file failed, else the highest exit status of the failures."""
    return max((r.exit_code for r in results if not r.ok), default=EXIT_OK)


class Progress:
    """A one-line ``[####....] 7/14 files`` bar on a terminal; report lines are printed above it.

    Parameters
    ----------
    total
        Number of files.
    stream
        Where to draw (standard error).
    enabled
        Draw the bar; when false only the report lines are printed.
    """

    def __init__(self, total: int, stream: TextIO, enabled: bool):
        self.total, self.done, self.stream, self.enabled = total, 0, stream, enabled and total > 0
        self._width = 0
        self._draw()

    def advance(self) -> None:
        """Count one more file."""
        self.done += 1
        self._draw()

    def note(self, line: str) -> None:
        """Print one report line without breaking the bar."""
        self._clear()
        print(line, file=self.stream, flush=True)
        self._draw()

    def close(self) -> None:
        """End the bar's line."""
        if self.enabled and self._width:
            self.stream.write("\n")
            self.stream.flush()
            self._width = 0

    def _draw(self) -> None:
        if not self.enabled:
            return
        filled = PROGRESS_WIDTH * self.done // self.total
        text = f"[{'#' * filled}{'.' * (PROGRESS_WIDTH - filled)}] {self.done}/{self.total} files"
        self.stream.write("\r" + text)
        self.stream.flush()
        self._width = len(text)

    def _clear(self) -> None:
        if self.enabled and self._width:
            self.stream.write("\r" + " " * self._width + "\r")
            self._width = 0


def report_lines(result: FileResult, *, quiet: bool = False) -> list[str]:
    """The stderr lines of one result: its warnings (unless ``quiet``) and its failure."""
    lines = [] if quiet else [f"{PROG}: {result.path}: warning: {w}" for w in result.warnings]
    if not result.ok:
        lines.append(f"{PROG}: {result.path}: error: {result.message}")
    return lines


# --------------------------------------------------------------------------- tables


def _bytes_text(n: int) -> str:
    return f"{n:,}"


def _ratio(bytes_in: int, bytes_out: int, decoding: bool) -> str:
    big, small = (bytes_out, bytes_in) if decoding else (bytes_in, bytes_out)
    return f"{big / small:.1f}x" if small and big else "-"


def _rmse_text(rmse: float | None) -> str:
    return "-" if rmse is None else f"{rmse:.3f} mm"


def _worst(results: Sequence[FileResult]) -> FileResult | None:
    rated = [r for r in results if r.ok and r.rmse is not None]
    return max(rated, key=lambda r: r.rmse) if rated else None


def summary_table(results: Sequence[FileResult], *, decoding: bool = False) -> str:
    """Rows done / skipped / failed / outputs (done + skipped) with files, bytes, ratio and worst RMSE.

    The ratio is source size over ``.bst`` size: bytes in / bytes out when encoding, out / in
    when ``decoding``. The RMSE is the one each encoder recorded in its ``.bst`` file.
    """
    header = ("", "files", "bytes in", "bytes out", "ratio", "worst RMSE")
    groups = [
        ("decoded" if decoding else "encoded", [r for r in results if r.status == STATUS_DONE]),
        ("skipped", [r for r in results if r.status == STATUS_SKIPPED]),
        ("failed", [r for r in results if r.status == STATUS_FAILED]),
        ("outputs", [r for r in results if r.ok]),
    ]
    rows = [header] + [_summary_row(name, group, decoding) for name, group in groups]
    lines = _align(rows)
    worst = _worst(results)
    if worst is not None:
        lines.append(f"worst RMSE {_rmse_text(worst.rmse)}: {worst.path}")
    return "\n".join(lines)


def _summary_row(name: str, group: Sequence[FileResult], decoding: bool) -> tuple[str, ...]:
    if not group:
        return (name, "0", "-", "-", "-", "-")
    bytes_in, bytes_out = sum(r.bytes_in for r in group), sum(r.bytes_out for r in group)
    worst = _worst(group)
    return (
        name,
        str(len(group)),
        _bytes_text(bytes_in) if bytes_in else "-",
        _bytes_text(bytes_out) if bytes_out else "-",
        _ratio(bytes_in, bytes_out, decoding),
        _rmse_text(worst.rmse if worst else None),
    )


def file_table(results: Sequence[FileResult], *, decoding: bool = False) -> str:
    """One row per file: name, status, bytes in and out, ratio, RMSE, seconds."""
    rows = [("file", "status", "bytes in", "bytes out", "ratio", "RMSE", "seconds")]
    for r in results:
        rows.append(
            (
                r.path,
                r.status,
                _bytes_text(r.bytes_in),
                _bytes_text(r.bytes_out),
                _ratio(r.bytes_in, r.bytes_out, decoding) if r.ok else "-",
                _rmse_text(r.rmse),
                f"{r.seconds:.2f}",
            )
        )
    return "\n".join(_align(rows))


def _align(rows: Sequence[tuple[str, ...]]) -> list[str]:
    """First column left-aligned, the others right-aligned."""
    widths = [max(len(row[i]) for row in rows) for i in range(len(rows[0]))]
    return [
        "  ".join(
            cell.ljust(w) if i == 0 else cell.rjust(w) for i, (cell, w) in enumerate(zip(row, widths, strict=True))
        ).rstrip()
        for row in rows
    ]


# --------------------------------------------------------------------------- commands


def run_encode(args) -> int:
    """``bstc encode ... --out DIR``: encode every input; return the exit status."""
    options = encode_options(args)
    check_options(**options)
    if not args.to.lower().endswith(".bst"):
        raise UsageError(f"--to {args.to}: encode writes .bst files (the extension must end in .bst)")
    worker = functools.partial(encode_file, force=args.force, rate=args.rate, **options)
    return _run_command(args, worker, RECORDING_SUFFIXES, decoding=False)


def run_decode(args) -> int:
    """``bstc decode ... --out DIR``: decode every input; return the exit status."""
    if Path("x" + args.to).suffix.lower() not in OUTPUT_SUFFIXES:
        raise UsageError(f"--to {args.to}: unknown output format (expected {', '.join(sorted(OUTPUT_SUFFIXES))})")
    worker = functools.partial(decode_file, force=args.force, frames=parse_frames(args.frames))
    return _run_command(args, worker, BST_SUFFIXES, decoding=True)


def _run_resuming(
    worker: Worker,
    pairs: list[tuple[str, str]],
    jobs: int,
    force: bool,
    progress: Progress,
    on_result: Callable[[FileResult], None],
) -> list[FileResult]:
    """:func:`run_files`, with the files whose output exists checked here first (no worker start-up to skip them)."""
    existing = [i for i, (_, dst) in enumerate(pairs) if not force and Path(dst).is_file()]
    results: dict[int, FileResult] = {}
    for i in existing:
        results[i] = worker(*pairs[i])
        on_result(results[i])
    todo = [i for i in range(len(pairs)) if i not in results]
    done = run_files(worker, [pairs[i] for i in todo], jobs=jobs, on_result=on_result, say=progress.note)
    results.update(zip(todo, done, strict=True))
    return [results[i] for i in range(len(pairs))]


def _jobs(value: int) -> int:
    if value < 0:
        raise UsageError(f"--jobs must be a positive number of processes (0: one per CPU), got {value}")
    return value or (os.cpu_count() or 1)


def _run_command(args, worker: Worker, suffixes: frozenset[str], *, decoding: bool) -> int:
    patterns = [args.input, *args.output]
    if "-" in patterns:
        raise UsageError("standard input (-) cannot be used in batch mode")
    if not args.to.startswith("."):
        raise UsageError(f"--to {args.to}: give an extension starting with '.', e.g. .c3d")
    jobs = _jobs(args.jobs)
    pairs, unmatched = plan(patterns, args.out, args.to, suffixes, recursive=args.recursive)
    missing = [_failed(p, "", "no such file, directory or match", EXIT_BAD_INPUT) for p in unmatched]
    if not pairs and not missing:
        raise UsageError(f"no input files found in {' '.join(patterns)} (looked for {', '.join(sorted(suffixes))})")
    progress = Progress(len(pairs), sys.stderr, enabled=sys.stderr.isatty() and not args.quiet)
    for result in missing:
        for line in report_lines(result):
            progress.note(line)

    def on_result(result: FileResult) -> None:
        for line in report_lines(result, quiet=args.quiet):
            progress.note(line)
        progress.advance()

    start = time.perf_counter()
    try:
        results = missing + _run_resuming(worker, pairs, jobs, args.force, progress, on_result)
    finally:
        progress.close()
    if not args.quiet:
        if args.verbose:
            print(file_table(results, decoding=decoding), end="\n\n")
        files = f"{len(results)} file{'s' if len(results) != 1 else ''}"
        print(
            f"{PROG} {'decode' if decoding else 'encode'}: {files} into {args.out} "
            f"({jobs} job{'s' if jobs > 1 else ''}, {time.perf_counter() - start:.1f} s)"
        )
        print(summary_table(results, decoding=decoding))
    return exit_status(results)
