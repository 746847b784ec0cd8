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
    encode it must be a sound ``.bst`` file (its CRC and every chunk parsed) whose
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

This module does the files (one file's work and resume, the worker processes, the commands);
:mod:`.batch_plan` finds the inputs and pairs them with outputs, :mod:`.batch_report` holds
:class:`FileResult` and what a batch prints. The library API is importable from here (``__all__``).
"""

from __future__ import annotations

import collections
import concurrent.futures
import functools
import math
import multiprocessing
import os
import signal
import sys
import time
import warnings
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path

from .. import threads
from ..codec import DEFAULT_RMSE_MM, check_options
from ..errors import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OK, BstError, FormatError, OutputError, UsageError
from ..format import bitstream, stored, values
from ..io import BST_EXTENSIONS, HDF5_EXTENSIONS, RECORDING_EXTENSIONS, WRITERS, split_dataset_path
from ..units import parse_length, parse_size
from . import PROG, allocator
from .batch_plan import plan
from .batch_report import (
    STATUS_DONE,
    STATUS_FAILED,
    STATUS_SKIPPED,
    FileResult,
    Progress,
    file_table,
    report_lines,
    summary_table,
)
from .jobs import decode_path, encode_options, encode_path, parse_frames

#: The library API of batch mode (some of it defined in :mod:`.batch_plan` and :mod:`.batch_report`).
__all__ = [
    "BST_SUFFIXES",
    "OUTPUT_SUFFIXES",
    "RECORDING_SUFFIXES",
    "STATUS_DONE",
    "STATUS_FAILED",
    "STATUS_SKIPPED",
    "FileResult",
    "budget_of",
    "decode_file",
    "encode_file",
    "exit_status",
    "file_table",
    "plan",
    "report_lines",
    "run_files",
    "summary_table",
]

#: Start method of the worker processes: the same on every platform, and safe
#: in a parent that already runs threads (BLAS), unlike ``fork``.
START_METHOD = "spawn"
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
        stats = _file_stats(data)
    except FormatError as exc:
        raise OutputError(f"{dst}: exists but is not a sound .bst file ({exc}); use -f/--force to redo it") from exc
    reason = _stale_reason(stats, _size(src), options) if stats is not None else None
    if reason is not None:
        raise OutputError(f"{dst}: exists but {reason}; use -f/--force to redo it")
    return FileResult(src, dst, STATUS_SKIPPED, _size(src), len(data), stats.rmse_mm if stats else None)


def _stale_reason(stats: values.Stats, source_size: int, options: dict) -> str | None:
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
    """3D RMSE (mm) in the ``stat`` chunk of ``.bst`` data (0 for a stored file), ``None`` without one."""
    stats = _file_stats(data)
    return None if stats is None else float(stats.rmse_mm)


def _file_stats(data: bytes) -> values.Stats | None:
    """The ``stat`` chunk of a sound ``.bst`` file, None without one; a stored file's (lossless, its
    source's size) from its FILE chunk."""
    if stored.is_stored(data):
        return values.Stats(model="stored", source_bytes=len(stored.open_file(data)[1]))
    return bitstream.read(data).coded.stats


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
