"""``bstc plot``: PNG figures of the error of a decoded recording against its original.

``bstc plot rec.bst --compare rec.c3d -o figs/`` writes (matplotlib, Agg, no
display needed):

``error_over_time.png``
    Per-frame 3D RMSE and max error over the markers, with the number of
    markers present in the original under it (gaps show as dips).
``error_per_marker.png``
    RMSE and max error of each marker, worst first (at most :data:`MAX_BARS`).
``worst_markers.png``
    x, y, z of the original (solid) and decoded (dashed) trajectories of the
    ``--worst`` markers with the largest RMSE, and their 3D error over time.
``rate_distortion.png`` and ``rate_distortion.csv``
    The original encoded at each RMSE budget of ``--budgets`` (default
    0.5, 1, 2, 4 mm): file size against achieved RMSE, with the input file
    marked. Each budget is one full encode, the slow part; ``--budgets none``
    skips it.

Errors are measured on the samples present in both recordings (see
:func:`bstcodec.apps.view.compare`).
"""

from __future__ import annotations

import sys
import time
import warnings
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import EXIT_OK, BudgetError, DataLossWarning, UsageError
from ..motion import valid_mask
from ..units import parse_length
from .view import Comparison, compare, load, masked_points

#: Output files, by role.
ERROR_OVER_TIME = "error_over_time.png"
ERROR_PER_MARKER = "error_per_marker.png"
WORST_MARKERS = "worst_markers.png"
RATE_DISTORTION = "rate_distortion.png"
RATE_DISTORTION_CSV = "rate_distortion.csv"
#: ``--budgets`` value that skips the rate-distortion curve.
NO_BUDGETS = ("none", "")
#: At most this many markers in the per-marker chart (the worst ones).
MAX_BARS = 40
#: At most this many worst markers drawn as trajectories.
MAX_WORST = 10
#: Figure geometry (inches, dots per inch).
DPI = 100
WIDTH_IN = 10.0
HEIGHT_IN = 5.5
BAR_HEIGHT_IN = 0.22
BAR_MARGIN_IN = 1.4
ROW_HEIGHT_IN = 2.0
#: Colours: original, decoded, max error, budget points.
ORIGINAL_COLOUR = "0.25"
DECODED_COLOUR = "tab:orange"
RMSE_COLOUR = "tab:blue"
MAX_COLOUR = "tab:red"
BYTES_PER_KB = 1000.0
#: Room left beyond the largest size and RMSE of the rate-distortion chart (for the point labels).
RD_MARGIN = 1.15
COORDINATES = ("x", "y", "z")


def _figure_class():
    """matplotlib's Figure (drawn with the Agg canvas, no pyplot, no display)."""
    try:
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise UsageError("bstc plot needs matplotlib: pip install 'bstcodec[plot]'") from exc
    return Figure


def parse_budgets(text: str | None) -> tuple[float, ...]:
    """RMSE budgets in mm from ``"0.5,1,2mm"``; ``()`` for ``"none"`` or an empty string."""
    if text is None or text.strip().lower() in NO_BUDGETS:
        return ()
    budgets = tuple(sorted({parse_length(part) for part in text.split(",") if part.strip()}))
    if not budgets:
        raise UsageError(f"--budgets expects comma-separated RMSE values such as 0.5,1,2,4, got {text!r}")
    return budgets


def _seconds(comparison: Comparison) -> np.ndarray:
    return np.arange(comparison.decoded.n_frames) / comparison.decoded.rate


def _label(comparison: Comparison, p: int) -> str:
    return comparison.decoded.labels[p] or f"#{p}"


def _title(comparison: Comparison, name: str) -> str:
    return f"{name}: 3D RMSE {comparison.rmse:.3f} mm, max {comparison.max_error:.2f} mm"


# --------------------------------------------------------------------------- figures


def fig_error_over_time(comparison: Comparison, name: str = ""):
    """Per-frame RMSE (axes 0, line 0) and max (line 1); markers present per frame (axes 1, line 0)."""
    fig = _figure_class()(figsize=(WIDTH_IN, HEIGHT_IN), dpi=DPI, layout="constrained")
    top, bottom = fig.subplots(2, 1, sharex=True, height_ratios=(3, 1))
    t = _seconds(comparison)
    top.plot(t, comparison.frame_rmse(), color=RMSE_COLOUR, lw=1.0, label="RMSE over markers")
    top.plot(t, comparison.frame_max(), color=MAX_COLOUR, lw=0.6, alpha=0.6, label="max over markers")
    top.axhline(comparison.rmse, color="0.3", ls="--", lw=0.8, label=f"overall RMSE {comparison.rmse:.3f} mm")
    top.set_ylabel("3D error (mm)")
    top.set_ylim(bottom=0)
    top.legend(loc="upper right", fontsize="small")
    top.set_title(_title(comparison, name))
    bottom.plot(t, valid_mask(comparison.original.points).sum(axis=1), color="0.35", lw=0.8, drawstyle="steps-mid")
    bottom.set_ylim(0, comparison.decoded.n_markers * 1.05 + 0.5)
    bottom.set_ylabel("markers\npresent")
    bottom.set_xlabel("time (s)")
    return fig


def fig_error_per_marker(comparison: Comparison, name: str = ""):
    """Bars of RMSE per marker (axes 0, worst first, top to bottom) and dots of max error (line 0)."""
    rmse, worst = comparison.marker_rmse(), comparison.marker_max()
    order = comparison.worst_markers(MAX_BARS)
    order = order[np.isfinite(rmse[order])]
    height = BAR_MARGIN_IN + BAR_HEIGHT_IN * max(len(order), 1)
    fig = _figure_class()(figsize=(WIDTH_IN, height), dpi=DPI, layout="constrained")
    ax = fig.subplots()
    y = np.arange(len(order))
    ax.barh(y, rmse[order], color=RMSE_COLOUR, label="RMSE")
    ax.plot(worst[order], y, "o", color=MAX_COLOUR, ms=4, label="max")
    ax.set_yticks(y, [_label(comparison, p) for p in order], fontsize="small")
    ax.invert_yaxis()
    ax.set_xlabel("3D error (mm)")
    ax.legend(loc="lower right", fontsize="small")
    total = comparison.decoded.n_markers
    shown = f"the {len(order)} worst of {total} markers" if len(order) < total else f"all {total} markers, worst first"
    ax.set_title(f"{_title(comparison, name)}\n{shown}")
    return fig


def fig_worst_markers(comparison: Comparison, count: int, name: str = ""):
    """Rows: the ``count`` worst markers; columns x, y, z (original line 0, decoded line 1) and 3D error."""
    markers = [p for p in comparison.worst_markers(count) if np.isfinite(comparison.marker_rmse()[p])]
    rows = max(len(markers), 1)
    fig = _figure_class()(figsize=(WIDTH_IN * 1.3, ROW_HEIGHT_IN * rows + 0.6), dpi=DPI, layout="constrained")
    axes = np.atleast_2d(fig.subplots(rows, len(COORDINATES) + 1, sharex=True, squeeze=False))
    t = _seconds(comparison)
    original = masked_points(comparison.original.points)
    decoded = masked_points(comparison.decoded.points)
    rmse, peak = comparison.marker_rmse(), comparison.marker_max()
    for row, p in enumerate(markers):
        for k, axis_name in enumerate(COORDINATES):
            ax = axes[row, k]
            ax.plot(t, original[:, p, k], color=ORIGINAL_COLOUR, lw=1.0, label="original")
            ax.plot(t, decoded[:, p, k], color=DECODED_COLOUR, lw=1.0, ls="--", label="decoded")
            ax.set_ylabel(f"{axis_name} (mm)")
        ax = axes[row, -1]
        ax.plot(t, comparison.error[:, p], color=MAX_COLOUR, lw=0.8)
        ax.set_ylabel("3D error (mm)")
        ax.set_ylim(bottom=0)
        axes[row, 0].set_title(
            f"{_label(comparison, p)}: RMSE {rmse[p]:.2f} mm, max {peak[p]:.2f} mm", loc="left", fontsize="medium"
        )
    axes[0, -1].legend(*axes[0, 0].get_legend_handles_labels(), loc="upper right", fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("time (s)")
    fig.suptitle(f"{_title(comparison, name)}: the {len(markers)} markers with the largest RMSE")
    return fig


@dataclass
class RatePoint:
    """One encode of the rate-distortion curve."""

    budget_mm: float
    bytes: int
    rmse_mm: float
    max_error_mm: float
    seconds: float


def rate_distortion(original, budgets: tuple[float, ...], progress=None) -> list[RatePoint]:
    """Encode ``original`` at each RMSE budget; budgets that cannot be met are left out with a warning.

    Parameters
    ----------
    original
        The :class:`~bstcodec.motion.Motion` to encode.
    budgets
        RMSE budgets in mm.
    progress
        Optional callable receiving each :class:`RatePoint` as it is measured.
    """
    from ..codec import decode, encode, error_of

    points = []
    for budget in budgets:
        start = time.perf_counter()
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DataLossWarning)
                data = encode(original, rmse=budget)
        except BudgetError as exc:
            warnings.warn(f"rate-distortion: {budget:g} mm left out ({exc})", stacklevel=2)
            continue
        rmse, worst = error_of(original, decode(data))
        point = RatePoint(budget, len(data), rmse, worst, time.perf_counter() - start)
        points.append(point)
        if progress is not None:
            progress(point)
    return points


def fig_rate_distortion(points: list[RatePoint], this: tuple[int, float] | None = None, source_bytes=None, name=""):
    """Size (kB, x) against achieved RMSE (mm, y): line 0 the budgets; line 1 the input file (if given)."""
    fig = _figure_class()(figsize=(WIDTH_IN * 0.75, HEIGHT_IN), dpi=DPI, layout="constrained")
    ax = fig.subplots()
    size = np.array([p.bytes for p in points], dtype=float) / BYTES_PER_KB
    rmse = np.array([p.rmse_mm for p in points])
    ax.plot(size, rmse, "o-", color=RMSE_COLOUR, label="encoded at a budget")
    for p, x, y in zip(points, size, rmse, strict=True):
        ax.annotate(f"{p.budget_mm:g} mm", (x, y), textcoords="offset points", xytext=(6, 4), fontsize="small")
    if this is not None:
        ax.plot([this[0] / BYTES_PER_KB], [this[1]], "*", color=MAX_COLOUR, ms=14, label="this file")
    ax.set_xlabel("file size (kB)")
    ax.set_ylabel("3D RMSE (mm)")
    ax.set_xlim(0, RD_MARGIN * max([*size, this[0] / BYTES_PER_KB if this else 0.0, 1e-3]))
    ax.set_ylim(0, RD_MARGIN * max([*rmse, this[1] if this else 0.0, 1e-3]))
    ax.grid(alpha=0.3)
    ax.legend(loc="upper right", fontsize="small")
    source = f" (C3D: {source_bytes / BYTES_PER_KB:,.0f} kB)" if source_bytes else ""
    ax.set_title(f"{name}: size against RMSE{source}")
    return fig


# --------------------------------------------------------------------------- command


def _outputs(out: str, with_rd: bool, force: bool) -> dict[str, Path]:
    """The output paths (the directory is created); refuses existing files without ``force``."""
    from ..io import safe_files

    folder = safe_files.make_directory(out)
    names = [ERROR_OVER_TIME, ERROR_PER_MARKER, WORST_MARKERS]
    if with_rd:
        names += [RATE_DISTORTION, RATE_DISTORTION_CSV]
    paths = {n: folder / n for n in names}
    for path in paths.values():
        safe_files.check_output(str(path), force)
    return paths


def _save(fig, path: Path, force: bool) -> None:
    from ..io import safe_files

    with safe_files.atomic_output(str(path), force, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")


def _write_csv(points: list[RatePoint], path: Path, force: bool) -> None:
    from ..io import safe_files

    lines = ["budget_mm,bytes,rmse_mm,max_error_mm,seconds"]
    lines += [f"{p.budget_mm:g},{p.bytes},{p.rmse_mm:.6g},{p.max_error_mm:.6g},{p.seconds:.2f}" for p in points]
    safe_files.write_output_bytes(str(path), ("\n".join(lines) + "\n").encode(), force)


def run(args) -> int:
    """``bstc plot INPUT --compare ORIGINAL -o DIR [--budgets 0.5,1,2,4|none] [--worst N] [-f]``."""
    _figure_class()
    budgets = parse_budgets(args.budgets)
    worst = args.worst
    if not 1 <= worst <= MAX_WORST:
        raise UsageError(f"--worst must be between 1 and {MAX_WORST}, got {worst}")
    paths = _outputs(args.out, bool(budgets), args.force)
    decoded, original = load(args.input), load(args.compare)
    comparison = compare(decoded, original)
    name = Path(args.input).name
    verbose = args.verbose and not args.quiet

    def say(text: str) -> None:
        if verbose:
            print(text, file=sys.stderr)

    _save(fig_error_over_time(comparison, name), paths[ERROR_OVER_TIME], args.force)
    _save(fig_error_per_marker(comparison, name), paths[ERROR_PER_MARKER], args.force)
    _save(fig_worst_markers(comparison, worst, name), paths[WORST_MARKERS], args.force)
    say(f"{args.out}: error figures written ({_title(comparison, name)})")
    if budgets:
        points = rate_distortion(comparison.original, budgets, progress=lambda p: say(_describe_point(p)))
        this = _this_file(args.input, comparison)
        source = Path(args.compare).stat().st_size if Path(args.compare).is_file() else None
        _save(fig_rate_distortion(points, this, source, name), paths[RATE_DISTORTION], args.force)
        _write_csv(points, paths[RATE_DISTORTION_CSV], args.force)
    return EXIT_OK


def _describe_point(p: RatePoint) -> str:
    return f"  {p.budget_mm:g} mm: {p.bytes} bytes, RMSE {p.rmse_mm:.3f} mm ({p.seconds:.1f} s)"


def _this_file(path: str, comparison: Comparison) -> tuple[int, float] | None:
    """(size, RMSE) of the input when it is a .bst file, for the rate-distortion chart."""
    p = Path(path)
    if p.suffix.lower() != ".bst" or not p.is_file():
        return None
    return p.stat().st_size, comparison.rmse
