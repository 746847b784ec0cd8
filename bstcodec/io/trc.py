"""TRC marker files (Motion Analysis format, as read and written by OpenSim).

Layout written (fields separated by tabs; as OpenSim's ``TRCFileAdapter`` does,
every field of the XYZ and data rows is *followed* by a tab, so that empty
trailing fields still count)::

    PathFileType  4  (X/Y/Z)  <file name>
    DataRate  CameraRate  NumFrames  NumMarkers  Units  OrigDataRate  OrigDataStartFrame  OrigNumFrames
    <rate>    <rate>      <F>        <P>         <u>    <rate>        <first_frame + 1>   <F>
    Frame#  Time  <label 1>  .  .  <label 2>  .  .  ...
                  X1  Y1  Z1  X2  Y2  Z2  ...
    <blank line>
    <first_frame + 1>  <time>  x1  y1  z1  x2  ...

* Coordinates are in ``Motion.units`` (the ``Units`` field), written with 17
  significant digits: a recording in mm reads back bit for bit, one in other
  units within one unit in the last place.
* ``Frame#`` counts from 1 as in C3D and TRC files (``Motion.first_frame`` + 1
  for the first row); ``Time`` is ``(Frame# - 1) / DataRate`` in seconds.
* A missing sample is three empty fields, the OpenSim convention: OpenSim reads
  a marker as NaN when any of its fields is empty. A sample with only some
  coordinates missing is therefore written as missing (and reported).
* OpenSim drops empty names from the label row and trims names, so empty
  labels are written as ``Marker<n>`` (n = the marker's column, as in ``X<n>``)
  and tabs, line breaks and surrounding spaces are removed from labels; both
  are reported as a :class:`~bstcodec.errors.DataLossWarning`. Duplicate labels
  are written as they are.

The reader accepts the same layout with any line endings, rows that stop
early (the remaining markers are missing) and ``Frame#`` numbers from any
start; it reads a sample with an empty field as missing, as OpenSim does.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..errors import InputError
from ..motion import XYZ, Motion
from . import tables

#: First token of a TRC file.
MAGIC = "PathFileType"
#: Rest of the first line: path file type 4, coordinates X/Y/Z.
PATH_FILE_TYPE = "4\t(X/Y/Z)"
#: Keys of the second line, in OpenSim's order.
METADATA_KEYS = (
    "DataRate",
    "CameraRate",
    "NumFrames",
    "NumMarkers",
    "Units",
    "OrigDataRate",
    "OrigDataStartFrame",
    "OrigNumFrames",
)
#: Keys the reader needs.
REQUIRED_KEYS = ("DataRate", "NumFrames", "NumMarkers", "Units")
#: Labels of the first two columns.
FRAME_COLUMN, TIME_COLUMN = "Frame#", "Time"
#: Columns before the coordinates.
LEADING_COLUMNS = 2
#: Header lines before the data: magic, keys, values, labels, X/Y/Z.
HEADER_LINES = 5
#: Field separator.
TAB = "\t"
#: Written in place of an empty label, followed by the marker's 1-based column.
PLACEHOLDER_PREFIX = "Marker"
#: How many rewritten labels a warning quotes.
MAX_QUOTED_LABELS = 5
#: Characters a TRC label cannot contain.
_FORBIDDEN = re.compile(r"[\t\r\n]+")
#: Line endings read (not str.splitlines, which also breaks at form feeds and other separators).
_LINE_BREAK = re.compile(r"\r\n|\r|\n")


# --------------------------------------------------------------------------- writing


def trc_labels(labels: list[str]) -> tuple[list[str], list[str]]:
    """Labels as a TRC file can hold them, and the description of what changed (``[]`` if nothing)."""
    written = [_FORBIDDEN.sub(" ", label).strip() for label in labels]
    written = [label or f"{PLACEHOLDER_PREFIX}{i + 1}" for i, label in enumerate(written)]
    changed = [new for old, new in zip(labels, written, strict=True) if old != new]
    if not changed:
        return written, []
    quoted = ", ".join(repr(label) for label in changed[:MAX_QUOTED_LABELS])
    more = ", ..." if len(changed) > MAX_QUOTED_LABELS else ""
    why = "empty, or with tabs, line breaks or surrounding spaces"
    return written, [f"{len(changed)} labels as they are ({why}; written as {quoted}{more})"]


def _header(motion: Motion, units: str, labels: list[str], name: str) -> str:
    rate = repr(motion.rate)
    values = (
        rate,
        rate,
        motion.n_frames,
        motion.n_markers,
        units,
        rate,
        motion.first_frame + tables.FRAME_NUMBER_BASE,
        motion.n_frames,
    )
    label_row = "".join(label + TAB * XYZ for label in labels)
    xyz_row = "".join(f"{axis}{i + 1}{TAB}" for i in range(motion.n_markers) for axis in "XYZ")
    lines = [
        f"{MAGIC}{TAB}{PATH_FILE_TYPE}{TAB}{name}",
        TAB.join(METADATA_KEYS),
        TAB.join(str(value) for value in values),
        f"{FRAME_COLUMN}{TAB}{TIME_COLUMN}{TAB}{label_row}",
        f"{TAB * LEADING_COLUMNS}{xyz_row}",
        "",
    ]
    return "\n".join(lines) + "\n"


def write_trc(motion: Motion, path: str | os.PathLike) -> None:
    """Write ``motion`` as a TRC file in its own units (see the module docstring for the layout).

    Emits one :class:`~bstcodec.errors.DataLossWarning` for what the file cannot
    hold: extras (analogs, C3D parameters), empty or unprintable labels, partly
    missing samples.
    """
    units = motion.units.strip()
    factor = tables.unit_factor(units, Path(path))
    labels, labels_lost = trc_labels(motion.labels)
    tables.report_lost(".trc", tables.extras_lost(motion) + labels_lost + tables.partial_samples_lost(motion.points))
    frames, times = tables.frame_columns(motion)
    coords = tables.blank_missing(motion.points, factor)
    body = tables.format_rows(frames, times, coords, delimiter=TAB, newline=TAB + "\n")
    tables.write_text(path, _header(motion, units, labels, Path(path).name) + body)


# --------------------------------------------------------------------------- reading


def _tokens(line: str) -> list[str]:
    """Non-empty, stripped tab-separated tokens of a header line."""
    return [token.strip() for token in line.split(TAB) if token.strip()]


def _metadata(lines: list[str], path: Path) -> dict[str, str]:
    if len(lines) < HEADER_LINES:
        raise InputError(f"{path}: not a TRC file (fewer than {HEADER_LINES} header lines)")
    if not lines[0].split() or lines[0].split()[0] != MAGIC:
        raise InputError(f"{path}: not a TRC file (the first line does not start with {MAGIC})")
    keys, values = _tokens(lines[1]), _tokens(lines[2])
    if len(keys) != len(values):
        raise InputError(f"{path}: {len(keys)} header keys but {len(values)} values")
    metadata = dict(zip(keys, values, strict=True))
    missing = [key for key in REQUIRED_KEYS if key not in metadata]
    if missing:
        raise InputError(f"{path}: the TRC header lacks {', '.join(missing)}")
    return metadata


def _number(metadata: dict[str, str], key: str, kind: type, path: Path):
    try:
        return kind(metadata[key])
    except ValueError as exc:
        raise InputError(f"{path}: header {key} is not a number ({metadata[key]!r})") from exc


def _labels(lines: list[str], n_markers: int, path: Path) -> list[str]:
    tokens = _tokens(lines[3])
    lead = [token.lower() for token in tokens[:LEADING_COLUMNS]]
    if lead != [FRAME_COLUMN.lower(), TIME_COLUMN.lower()]:
        raise InputError(f"{path}: the label row must start with {FRAME_COLUMN} and {TIME_COLUMN}")
    labels = tokens[LEADING_COLUMNS:]
    if len(labels) != n_markers:
        raise InputError(f"{path}: {len(labels)} marker labels but NumMarkers is {n_markers}")
    if len(_tokens(lines[4])) != XYZ * n_markers:
        raise InputError(f"{path}: the X/Y/Z row does not have {XYZ} columns for each of the {n_markers} markers")
    return labels


def _table(lines: list[str], n_markers: int, path: Path, ended: bool) -> np.ndarray:
    """(F, 2 + 3P) float64 table of the data rows; empty fields are NaN (``ended``: see ``pad_rows``)."""
    data = lines[HEADER_LINES:]
    rows = [line.rstrip().split(TAB) for line in data if line.strip()]
    cells = tables.pad_rows(rows, LEADING_COLUMNS + XYZ * n_markers, path, ended=ended)
    return tables.parse_numbers(cells, path)


def read_trc(path: str | os.PathLike) -> Motion:
    """Read a TRC file; coordinates are converted to mm from its ``Units``.

    Raises
    ------
    InputError
        For a file that is not a well-formed TRC file.
    """
    path = Path(path)
    text = tables.read_text(path)
    lines = _LINE_BREAK.split(text)
    metadata = _metadata(lines, path)
    n_markers = _number(metadata, "NumMarkers", int, path)
    n_frames = _number(metadata, "NumFrames", int, path)
    labels = _labels(lines, n_markers, path)
    table = _table(lines, n_markers, path, tables.ends_with_line_break(text))
    if table.shape[0] != n_frames:
        raise InputError(f"{path}: {table.shape[0]} data rows but NumFrames is {n_frames}")
    if n_frames == 0 or n_markers == 0:
        raise InputError(f"{path}: the file has no {'frames' if n_frames == 0 else 'markers'}")
    units = metadata["Units"]
    points = table[:, LEADING_COLUMNS:].reshape(n_frames, n_markers, XYZ) * tables.unit_factor(units, path)
    points[np.isnan(points).any(axis=2)] = np.nan
    return tables.make_motion(
        path,
        points=points,
        labels=labels,
        rate=_number(metadata, "DataRate", float, path),
        first_frame=tables.first_frame_of(table[:, 0], path),
        units=units,
    )
