"""Batch planning: the files that input arguments name, each paired with its output.

Files, directories and glob patterns become ``(source, output)`` pairs under one output directory
(the rules are in :mod:`bstcodec.apps.batch`'s docstring, Inputs and Outputs); colliding outputs
are refused before any work.
"""

from __future__ import annotations

import glob
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from ..errors import OutputError, UsageError
from ..io import safe_files, split_dataset_path

#: Characters that make an input argument a glob pattern.
GLOB_CHARACTERS = frozenset("*?[")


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
