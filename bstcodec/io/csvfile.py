"""Comma-separated values: one row per frame, three columns per marker.

Layout written::

    # rate=<Hz> units=<unit> frames=<F>
    frame,time,<label 1>_x,<label 1>_y,<label 1>_z,<label 2>_x,...
    <first_frame + 1>,<time>,x1,y1,z1,x2,...

* The first line is a comment holding the frame rate (exact, Python ``repr``),
  the length unit of the coordinates (``Motion.units``) and the number of data
  rows (so that a file cut at a line end is refused, not read as a shorter
  recording). Spreadsheets show it as one cell;
  ``pandas.read_csv(path, comment="#")`` and ``numpy.genfromtxt`` skip it.
* ``frame`` counts from 1 (``Motion.first_frame`` + 1 on the first row);
  ``time`` is ``(frame - 1) / rate`` in seconds.
* Coordinates have 17 significant digits (a recording in mm reads back bit for
  bit). A missing sample is three empty cells; a sample with only some
  coordinates missing is written as missing (and reported).
* Labels are recovered by position, column ``2 + 3 i`` minus its ``_x``
  suffix, so empty and repeated labels survive; labels holding commas, quotes
  or line breaks are quoted as CSV does. Nothing but extras is lost.

The reader also accepts a file without the comment line, or without some of
its entries: the rate is then the one given to ``read(..., rate=)``, else it
is worked out from the ``time`` column, the unit is mm, and the rows are not
counted. A file that does not end with a line break may have been cut short:
its last row is refused when short of fields, and read with a
:class:`~bstcodec.errors.TruncatedInputWarning` otherwise (TRC likewise).
"""

from __future__ import annotations

import csv
import io
import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputError, UsageError
from ..motion import XYZ, Motion
from . import tables

#: Start of a comment line.
COMMENT = "#"
#: ``key=value`` pairs of the comment line.
_METADATA = re.compile(r"(\w+)=(\S+)")
#: Names of the first two columns.
FRAME_COLUMN, TIME_COLUMN = "frame", "time"
#: Columns before the coordinates.
LEADING_COLUMNS = 2
#: Suffixes of a marker's three columns.
AXIS_SUFFIXES = ("_x", "_y", "_z")
#: Unit of a file without a ``units`` entry.
DEFAULT_UNITS = "mm"
#: Row terminator (the csv module's default is ``\r\n``).
NEWLINE = "\n"


# --------------------------------------------------------------------------- writing


def _header(motion: Motion, units: str) -> str:
    buffer = io.StringIO()
    buffer.write(f"{COMMENT} rate={motion.rate!r} units={units} frames={motion.n_frames}{NEWLINE}")
    columns = [FRAME_COLUMN, TIME_COLUMN] + [label + suffix for label in motion.labels for suffix in AXIS_SUFFIXES]
    csv.writer(buffer, lineterminator=NEWLINE).writerow(columns)
    return buffer.getvalue()


def write_csv(motion: Motion, path: str | os.PathLike) -> None:
    """Write ``motion`` as CSV in its own units (see the module docstring for the layout).

    Emits one :class:`~bstcodec.errors.DataLossWarning` for what the file cannot
    hold: extras (analogs, C3D parameters) and partly missing samples.
    """
    units = motion.units.strip()
    factor = tables.unit_factor(units, Path(path))
    tables.report_lost(".csv", tables.extras_lost(motion) + tables.partial_samples_lost(motion.points))
    frames, times = tables.frame_columns(motion)
    body = tables.format_rows(frames, times, tables.blank_missing(motion.points, factor), delimiter=",")
    tables.write_text(path, _header(motion, units) + body)


# --------------------------------------------------------------------------- reading


def _split_comments(text: str) -> tuple[dict[str, str], str]:
    """``key=value`` pairs of the leading comment lines, and the text after them."""
    lines = text.splitlines(keepends=True)
    count = 0
    while count < len(lines) and lines[count].startswith(COMMENT):
        count += 1
    metadata = dict(_METADATA.findall(" ".join(lines[:count])))
    return metadata, "".join(lines[count:])


def _rows(text: str, path: Path) -> list[list[str]]:
    try:
        rows = list(csv.reader(io.StringIO(text, newline="")))
    except csv.Error as exc:
        raise InputError(f"{path}: not a readable CSV file ({exc})") from exc
    return [row for row in rows if row]


def _labels(header: list[str], path: Path) -> list[str]:
    """Marker labels from the header row (by position, so empty or repeated ones survive)."""
    if [name.strip().lower() for name in header[:LEADING_COLUMNS]] != [FRAME_COLUMN, TIME_COLUMN]:
        raise InputError(f"{path}: the header row must start with {FRAME_COLUMN},{TIME_COLUMN}")
    names = header[LEADING_COLUMNS:]
    n_markers = len(names) // XYZ
    suffixes = [name[-len(AXIS_SUFFIXES[0]) :].lower() for name in names]
    stems = [name[: -len(AXIS_SUFFIXES[0])] for name in names]
    consistent = stems[0::XYZ] == stems[1::XYZ] == stems[2::XYZ]
    if not names or len(names) % XYZ or suffixes != list(AXIS_SUFFIXES) * n_markers or not consistent:
        raise InputError(f"{path}: the columns after {TIME_COLUMN} must be <label>_x,<label>_y,<label>_z per marker")
    return stems[0::XYZ]


def _rate(metadata: dict[str, str], given: float | None, times: np.ndarray, path: Path) -> float:
    """Rate from the comment line, else ``given``, else the ``time`` column."""
    if "rate" in metadata:
        try:
            return float(metadata["rate"])
        except ValueError as exc:
            raise InputError(f"{path}: rate {metadata['rate']!r} is not a number") from exc
    if given is not None:
        return float(given)
    span = times[-1] - times[0] if times.size > 1 else 0.0
    if not np.isfinite(span) or span <= 0:
        raise UsageError(f"{path}: no rate line and no usable time column; give it with read(..., rate=HZ)")
    return (times.size - 1) / span


def read_csv(path: str | os.PathLike, *, rate: float | None = None) -> Motion:
    """Read a CSV file in the layout of the module docstring; coordinates are converted to mm.

    Parameters
    ----------
    path
        The file.
    rate
        Frame rate in Hz, used only when the file has no ``rate=`` comment.
    """
    path = Path(path)
    metadata, text = _split_comments(tables.read_text(path))
    rows = _rows(text, path)
    if not rows:
        raise InputError(f"{path}: no header row")
    labels = _labels(rows[0], path)
    width = LEADING_COLUMNS + XYZ * len(labels)
    cells = tables.pad_rows(rows[1:], width, path, ended=tables.ends_with_line_break(text))
    table = tables.parse_numbers(cells, path)
    if table.shape[0] == 0:
        raise InputError(f"{path}: the file has no frames")
    if "frames" in metadata and metadata["frames"] != str(table.shape[0]):
        raise InputError(f"{path}: {table.shape[0]} data rows but the comment line says frames={metadata['frames']}")
    units = metadata.get("units", DEFAULT_UNITS)
    points = table[:, LEADING_COLUMNS:].reshape(table.shape[0], len(labels), XYZ) * tables.unit_factor(units, path)
    points[np.isnan(points).any(axis=2)] = np.nan
    return tables.make_motion(
        path,
        points=points,
        labels=labels,
        rate=_rate(metadata, rate, table[:, 1], path),
        first_frame=tables.first_frame_of(table[:, 0], path),
        units=units,
    )
