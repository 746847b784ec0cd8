"""Batch reporting: what became of each file, and how a batch shows it.

:class:`FileResult` (picklable, returned by every worker), the stderr lines of a result,
the progress bar on a terminal, and the summary and per-file tables of ``bstc encode/decode --out``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TextIO

from ..errors import EXIT_OK
from . import PROG

STATUS_DONE = "done"
STATUS_SKIPPED = "skipped"
STATUS_FAILED = "failed"
#: Width of the progress bar in characters.
PROGRESS_WIDTH = 30


# --------------------------------------------------------------------------- results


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
