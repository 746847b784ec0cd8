"""``bstc study``: the experiments of the paper on your own recordings, with figures.

For each recording (paper §3, with the codec's 3D RMSE over the valid samples):

1. Basis pairs (paper Figs. 1-3): the RMSE of PCA-PCA, PCA-DCT, DCT-PCA and
   DCT-DCT (shape-temporal) for every Ks, Kt in 1..20 (``grid.csv``, ``grid.png``).
2. α sweep (paper Fig. 5): for N in {2^2, 2^5, 2^10, 2^15, 2^20} (those <= F·3P),
   the RMSE over the Ks range of §3.3 against α = Ks / (Ks + Kt), for PCA-PCA and
   PCA-DCT, with α_opt (``sweep.csv``, ``sweep.png``).
3. 20-80 vs optimal (paper Fig. 4): RMSE of PCA-DCT relative to PCA-PCA.
4. Beyond the paper: the bytes each configuration costs with its bases
   (``bytes.csv``, ``bytes.png``), and the real ``.bst`` size of PCA-DCT at α_opt.
5. ``summary.json`` / ``summary.md``, per recording and aggregated.

The figures need matplotlib (the ``plot`` extra of pyproject.toml); without it the
tables (CSV, JSON, Markdown) are written alone and a warning says how to get the figures.

This module runs them and writes the files; the experiments are in :mod:`.study_experiments`, the
tables in :mod:`.study_report`, the figures in :mod:`.study_figures`.
"""

from __future__ import annotations

import json
import os
import time
import warnings
from pathlib import Path

from ..errors import DataLossWarning, InputError, OutputError, UsageError
from ..motion import Motion
from .study_experiments import RecordingStudy, study_recording
from .study_figures import alpha_figure, bytes_figure, fig4_figure, grid_figure, sweep_figure
from .study_report import _num, _round, aggregate, bytes_csv, grid_csv, recording_summary, summary_md, sweep_csv

GRID_FILE, GRID_FIGURE = "grid.csv", "grid.png"
SWEEP_FILE, SWEEP_FIGURE = "sweep.csv", "sweep.png"
BYTES_FILE, BYTES_FIGURE = "bytes.csv", "bytes.png"
SUMMARY_JSON, SUMMARY_MD = "summary.json", "summary.md"
ALPHA_FIGURE, FIG4_FIGURE = "alpha_opt.png", "fig4.png"
RECORDING_FILES = (GRID_FILE, GRID_FIGURE, SWEEP_FILE, SWEEP_FIGURE, BYTES_FILE, BYTES_FIGURE, SUMMARY_JSON)
REPORT_FILES = (SUMMARY_JSON, SUMMARY_MD, ALPHA_FIGURE, FIG4_FIGURE)
#: The figures among those files: drawn only when matplotlib is installed (the tables are written without it).
FIGURE_FILES = frozenset((GRID_FIGURE, SWEEP_FIGURE, BYTES_FIGURE, ALPHA_FIGURE, FIG4_FIGURE))
#: The pip extra that installs matplotlib (pyproject.toml's ``plot``), named in the hint when it is missing.
FIGURES_EXTRA = "bstcodec[plot]"
NO_FIGURES_HINT = f"no figures: they need matplotlib (pip install '{FIGURES_EXTRA}'); the tables are written"


# --------------------------------------------------------------------------- command


def _names(inputs: list[str]) -> list[str]:
    """Report sub-folder of each input: its stem, made unique."""
    names: list[str] = []
    for path in inputs:
        stem = Path(path).stem or "recording"
        name, k = stem, 2
        while name in names:
            name, k = f"{stem}-{k}", k + 1
        names.append(name)
    return names


def figures_available() -> bool:
    """Whether matplotlib can be imported (the figures need it; the tables do not)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _planned(out: Path, names: list[str], figures: bool = True) -> list[Path]:
    planned = [out / f for f in REPORT_FILES] + [out / n / f for n in names for f in RECORDING_FILES]
    return planned if figures else [p for p in planned if p.name not in FIGURE_FILES]


def _check_outputs(out: Path, names: list[str], force: bool, figures: bool = True) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    if not force:
        existing = [p for p in _planned(out, names, figures) if p.exists()]
        if existing:
            more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
            raise OutputError(f"{existing[0]}: already exists{more} (use -f/--force to overwrite)")


def _write_text(path: Path, text: str, force: bool) -> None:
    from ..io import safe_files

    with safe_files.atomic_output(str(path), force, suffix=path.suffix) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _write_figure(path: Path, fig, force: bool) -> None:
    from ..io import safe_files

    with safe_files.atomic_output(str(path), force, suffix=path.suffix) as tmp:
        fig.savefig(tmp)


def _read(path: str) -> Motion:
    from ..io import read

    if not Path(path).is_file():
        raise InputError(f"{path}: no such file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataLossWarning)  # the study stores nothing: analog data is irrelevant
        return read(path)


def _write_recording(folder: Path, study: RecordingStudy, summary: dict, force: bool, figures: bool = True) -> float:
    """Write a recording's files (its figures only when ``figures``); return the seconds spent on figures."""
    folder.mkdir(parents=True, exist_ok=True)
    _write_text(folder / GRID_FILE, grid_csv(study), force)
    _write_text(folder / SWEEP_FILE, sweep_csv(study), force)
    _write_text(folder / BYTES_FILE, bytes_csv(study), force)
    start = time.perf_counter()
    if figures:
        for name, make in ((GRID_FIGURE, grid_figure), (SWEEP_FIGURE, sweep_figure), (BYTES_FIGURE, bytes_figure)):
            _write_figure(folder / name, make(study), force)
    seconds = time.perf_counter() - start
    summary["timings_s"]["figures"] = _round(seconds)
    summary["timings_s"]["total"] = _round(sum(v for k, v in summary["timings_s"].items() if k != "total"))
    _write_text(folder / SUMMARY_JSON, json.dumps(summary, indent=2, ensure_ascii=False) + "\n", force)
    return seconds


def run_study(
    inputs: list[str],
    out: str | os.PathLike,
    *,
    force: bool = False,
    codec: bool = True,
    command: str = "bstc study",
    report=None,
    figures: bool | None = None,
) -> dict:
    """Run the whole study and write the report; return the top-level summary.

    Parameters
    ----------
    inputs
        Recordings (``.c3d`` or ``.bst``).
    out
        Report directory (created if missing).
    force
        Overwrite existing report files.
    codec
        Also measure real ``.bst`` sizes of PCA-DCT at α_opt (slower).
    command
        Command line recorded in ``summary.md``.
    report
        Optional callable receiving each recording's summary as it completes.
    figures
        Draw the figures (PNG); None: when matplotlib is installed, else the tables alone,
        with a warning (:data:`NO_FIGURES_HINT`) saying how to get them.
    """
    if not inputs:
        raise UsageError("give at least one recording")
    if figures is None:
        figures = figures_available()
        if not figures:
            warnings.warn(NO_FIGURES_HINT, UserWarning, stacklevel=2)
    out = Path(out)
    names = _names(inputs)
    _check_outputs(out, names, force, figures)
    summaries = []
    for path, name in zip(inputs, names, strict=True):
        start = time.perf_counter()
        motion = _read(path)
        read_s = time.perf_counter() - start
        try:
            study = study_recording(motion, name, str(path), with_codec=codec)
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from exc
        study.timings = {"read": read_s, **study.timings}
        summary = recording_summary(study)
        _write_recording(out / name, study, summary, force, figures)
        summaries.append(summary)
        if report is not None:
            report(summary)
    agg = aggregate(summaries)
    top = {**agg, "per_recording": summaries}
    _write_text(out / SUMMARY_JSON, json.dumps(top, indent=2, ensure_ascii=False) + "\n", force)
    _write_text(out / SUMMARY_MD, summary_md(summaries, agg, command), force)
    if figures:
        _write_figure(out / ALPHA_FIGURE, alpha_figure(summaries), force)
        _write_figure(out / FIG4_FIGURE, fig4_figure(summaries, agg), force)
    return top


def _line(summary: dict, verbose: bool) -> str:
    pd = summary["alpha_opt"]["pca-dct"]
    pp = summary["alpha_opt"]["pca-pca"]
    text = (
        f"{summary['recording']}: {summary['frames']} frames x {summary['modelled_markers']} markers, "
        f"{summary['timings_s']['total']:.1f} s; α_opt PCA-DCT "
        + " ".join(f"{v:.2f}" for v in pd.values())
        + " | PCA-PCA "
        + " ".join(f"{v:.2f}" for v in pp.values())
    )
    if verbose:
        text += (
            f"  (N = {', '.join(pd)}; Fig. 4 mean: opt {_num(summary['fig4']['mean']['opt'])}, "
            f"20-80 {_num(summary['fig4']['mean']['20-80'])})"
        )
    return text


def run(args) -> int:
    """``bstc study`` entry point (see :func:`run_study`)."""
    import sys

    quiet, verbose = getattr(args, "quiet", False), getattr(args, "verbose", False)

    def report(summary: dict) -> None:
        if not quiet:
            print(_line(summary, verbose))

    command = "bstc study " + " ".join([*args.inputs, "--out", str(args.out)])
    top = run_study(
        list(args.inputs),
        args.out,
        force=args.force,
        codec=not getattr(args, "no_codec", False),
        command=command,
        report=report,
    )
    if not quiet:
        print(
            f"report: {Path(args.out) / SUMMARY_MD} ({top['recordings']} recording(s), "
            f"{top['timings_s']['total']:.1f} s)"
        )
    sys.stdout.flush()
    return 0
