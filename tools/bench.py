"""Side-by-side benchmark of bstcodec against general-purpose lossy compressors.

For each recording and each target 3D RMSE, in one process:

- bstcodec default (``bstcodec.encode(motion, rmse=R)``) and the paper model
  (``model="paper"``): size = the whole ``.bst`` file;
- SZ3 (pysz), ZFP (zfpy), uniform quantiser + 2nd-order temporal delta + xz / zstd:
  the error knob of every layout/algorithm variant is bisected until the measured
  3D RMSE meets the target (see ``tools/peers.py``), the smallest variant is kept;
- lossless references: zstd -19 and xz -9e on the float32 points, the C3D file.

Every reconstruction's error is measured here: 3D RMSE (mm) over the valid samples
(``bstcodec.rmse_3d``). Ratios are against the float32 points (F * P * 3 * 4 bytes).

    python tools/bench.py                          # /work/shared/data/mocap, 0.5/1/2 mm
    python tools/bench.py a.c3d dir/ --targets 1,2 --out bench-out
    python tools/bench.py --curves                 # also sweep 0.25..4 mm for the plot
    python tools/bench.py --quick                  # smoke run: bundled sample, one target
    python tools/bench.py --speed                  # timing on a ~5000-frame recording
    python tools/bench.py --speed --profile        # ... and where the time goes (cProfile)
    python tools/bench.py --speed --system-allocator  # ... with glibc's default thresholds

Outputs in ``--out``: ``bench.md``, ``bench.json``, ``rate_distortion.png``
(``speed.md`` and ``speed.json`` with ``--speed``).
"""

from __future__ import annotations

import argparse
import datetime
import importlib.metadata
import json
import lzma
import math
import os
import platform
import resource
import statistics
import sys
import time
import warnings
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import scipy.fft
import zstandard

sys.path.insert(0, str(Path(__file__).resolve().parent))

import peers  # noqa: E402

import bstcodec  # noqa: E402
import bstcodec.apps.allocator  # noqa: E402
import bstcodec.extras  # noqa: E402
import bstcodec.threads  # noqa: E402
from bstcodec.io.samples import SMALL_SAMPLE

REPO = Path(__file__).resolve().parents[1]
#: The team's shared recordings (top level only; ``formats/`` holds format oddities).
DEFAULT_DATA = REPO.parent / "shared" / "data" / "mocap"
DEFAULT_OUT = Path("bench-out")
DEFAULT_TARGETS_MM = (0.5, 1.0, 2.0)
#: Extra targets swept for the rate-distortion plot with ``--curves``.
CURVE_TARGETS_MM = (0.25, 0.5, 1.0, 2.0, 4.0)
#: The single target of ``--quick`` (unless ``--targets`` is given).
QUICK_TARGET_MM = 2.0
C3D_PATTERN = "*.c3d"
#: Bytes per float32 coordinate.
FLOAT32_BYTES = 4

#: Bisection: stop when (failing knob) / (passing knob) <= 1 + this.
KNOB_REL_TOL = 0.02
#: Bisection: factor by which the knob grows or shrinks while bracketing the target.
BRACKET_FACTOR = 2.0
#: Bisection: at most this many bracketing steps (2**40: far beyond any sane knob).
MAX_BRACKET_STEPS = 40

#: bstcodec methods and their ``model`` argument (None: the encoder's default).
BST_METHODS: dict[str, str | None] = {"bst": None, "bst-paper": "paper"}
#: Lossy peers: method -> variants built from the filled float32 points.
PEER_FAMILIES: dict[str, Callable[[np.ndarray], list[peers.Variant]]] = {
    "sz3": peers.sz3_variants,
    "zfp": peers.zfp_variants,
    "qd2-xz": lambda x: [peers.quant_delta_variant(x, peers.XZ)],
    "qd2-zstd": lambda x: [peers.quant_delta_variant(x, peers.ZSTD)],
}
LOSSY_METHODS = (*BST_METHODS, *PEER_FAMILIES)
TITLES = {
    "bst": "bstcodec",
    "bst-paper": "bstcodec paper",
    "sz3": "SZ3",
    "zfp": "ZFP",
    "qd2-xz": "quant+Δ²+xz",
    "qd2-zstd": "quant+Δ²+zstd",
}

#: Plot: panels per row, inches per panel, resolution.
PLOT_COLUMNS = 4
PANEL_SIZE_IN = (4.0, 3.2)
PLOT_DPI = 120
GRID_ALPHA = 0.3
LEGEND_FONT_SIZE = 7

#: --speed: the recording is built from these (equal marker count, same labels).
SPEED_SOURCES = ("kinematics_tennis_serve.c3d", "kinematics_tennis_serve_nan.c3d")
SPEED_FRAMES = 5000
SPEED_TARGET_MM = 2.0
#: --speed --profile: functions listed per profile.
PROFILE_LINES = 30
#: --speed: repetitions (median) of bstcodec encode/decode and of SZ3 compress/decompress.
SPEED_REPS = 3
SPEED_SZ3_REPS = 25
SPEED_SZ3_ALGORITHM = "interp-lorenzo"
#: The ratios summarised over the shared recordings by --speed.
SPEED_RATIOS = ("encode_over_sz3", "decode_over_sz3")

#: Significant digits kept for floats in the tables.
TABLE_DIGITS = 4


def log(message: str) -> None:
    """Progress on stderr."""
    print(message, file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- recordings


@dataclass
class Recording:
    """A recording prepared for the bench.

    Attributes
    ----------
    name, path
        File stem and path.
    motion
        As read by ``bstcodec.read`` (mm, NaN missing).
    mask
        (F, P) valid samples; errors are measured there only.
    filled
        float32 (F, P, 3) with the missing samples filled: what the peers get.
    c3d_bytes
        Size of the source file (0 for a synthetic recording).
    """

    name: str
    path: str
    motion: bstcodec.Motion
    mask: np.ndarray = field(repr=False)
    filled: np.ndarray = field(repr=False)
    c3d_bytes: int = 0

    @property
    def float32_bytes(self) -> int:
        """Size of the points as float32: F * P * 3 * 4."""
        return int(self.motion.points.size * FLOAT32_BYTES)

    def error(self, points: np.ndarray) -> float:
        """3D RMSE (mm) of ``points`` against the recording, on its valid samples."""
        return bstcodec.rmse_3d(self.motion.points, points, self.mask)


def read_motion(path: Path) -> bstcodec.Motion:
    """``bstcodec.read``, points only: the peers compress points, so the compared files do too.

    Analog channels and C3D parameters are benched separately (:func:`extras_sizes`).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.DataLossWarning)
        motion = bstcodec.read(path)
    motion.extras = None
    return motion


def extras_sizes(path: Path) -> dict | None:
    """Bytes of the analog channels: bstcodec's lossless ANLG chunk against xz and zstd of their float32."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.DataLossWarning)
        motion = bstcodec.read(path)
    ex = motion.extras
    if ex is None or ex.analogs is None or not ex.analogs.size:
        return None
    chunk = bstcodec.extras.analogs_payload(ex)
    raw = ex.analogs.astype(np.float32).tobytes()
    return {
        "channels": int(ex.analogs.shape[0]),
        "samples": int(ex.analogs.shape[1]),
        "float32": len(raw),
        "bstcodec": len(chunk),
        "xz": len(lzma.compress(raw, preset=9 | lzma.PRESET_EXTREME)),
        "zstd": len(zstandard.ZstdCompressor(level=19).compress(raw)),
    }


def lossless_bst(path: Path) -> int | None:
    """Bytes of ``bstcodec.encode(..., lossless=True, analogs="drop")`` of a file (None if not int/float32).

    The C3D parameters stay in: they say how the points were stored (POINT:SCALE).
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", bstcodec.DataLossWarning)
        motion = bstcodec.read(path)
    try:
        data = bstcodec.encode(motion, lossless=True, analogs="drop")
    except bstcodec.InputError:
        return None
    decoded = bstcodec.decode(data)
    mask = bstcodec.valid_mask(motion.points)
    if not np.array_equal(decoded.points[mask], motion.points[mask]):
        raise AssertionError("bstcodec --lossless is not exact")
    return len(data)


def prepare(motion: bstcodec.Motion, name: str, path: str = "", c3d_bytes: int = 0) -> Recording:
    """Wrap ``motion`` with its mask and the filled float32 array for the peers."""
    mask = bstcodec.valid_mask(motion.points)
    filled = peers.fill_missing(motion.points, mask)
    return Recording(name, path, motion, mask, filled, c3d_bytes)


def load(path: Path) -> Recording:
    """Read and prepare one C3D file."""
    return prepare(read_motion(path), path.stem, str(path), path.stat().st_size)


def find_recordings(paths: Sequence[Path]) -> list[Path]:
    """C3D files named, and the top-level ``*.c3d`` of the folders named."""
    found: list[Path] = []
    for path in paths:
        found.extend(sorted(path.glob(C3D_PATTERN)) if path.is_dir() else [path])
    return found


# --------------------------------------------------------------------------- bisection


class BisectionError(RuntimeError):
    """The knob could not be brought under the target."""


@dataclass(frozen=True)
class Search:
    """Outcome of :func:`bisect_knob`.

    Attributes
    ----------
    knob
        Largest knob found whose error meets the target.
    knob_fail
        Smallest knob found whose error misses it (``inf`` if none did).
    evaluations
        Number of error evaluations.
    """

    knob: float
    knob_fail: float
    evaluations: int


def bisect_knob(error: Callable[[float], float], target: float, start: float) -> Search:
    """Find the largest knob with ``error(knob) <= target``, to a relative :data:`KNOB_REL_TOL`.

    The error is assumed to grow with the knob (not necessarily strictly or
    smoothly): the knob is scaled by :data:`BRACKET_FACTOR` from ``start`` until the
    target is bracketed, then bisected geometrically. The result always meets the
    target; a knob :data:`KNOB_REL_TOL` above it was seen to miss it.

    Raises
    ------
    BisectionError
        If no knob down to ``start / BRACKET_FACTOR**MAX_BRACKET_STEPS`` meets the target.
    """
    evaluations = 0

    def meets(knob: float) -> bool:
        nonlocal evaluations
        evaluations += 1
        return error(knob) <= target

    knob = start
    passing = meets(knob)
    factor = BRACKET_FACTOR if passing else 1.0 / BRACKET_FACTOR
    for _ in range(MAX_BRACKET_STEPS):
        nxt = knob * factor
        if meets(nxt) != passing:
            break
        knob = nxt
    else:
        if not passing:
            raise BisectionError(f"the error stays above {target} mm down to a knob of {knob:.3g}")
        return Search(knob, math.inf, evaluations)
    low, high = (knob, nxt) if passing else (nxt, knob)
    while high / low > 1.0 + KNOB_REL_TOL:
        mid = math.sqrt(low * high)
        if meets(mid):
            low = mid
        else:
            high = mid
    return Search(low, high, evaluations)


# --------------------------------------------------------------------------- methods


@dataclass
class Result:
    """One method at one target on one recording (``nbytes`` is None when it failed)."""

    method: str
    target_mm: float
    nbytes: int | None = None
    rmse_mm: float | None = None
    seconds: float = 0.0
    variant: str | None = None
    knob: float | None = None
    knob_fail: float | None = None
    evaluations: int | None = None
    variants: dict[str, int] = field(default_factory=dict)
    error: str | None = None

    @property
    def ok(self) -> bool:
        """True when the method produced a result."""
        return self.nbytes is not None


def run_bst(rec: Recording, target: float, method: str) -> Result:
    """Encode with bstcodec (``method`` selects the model), decode, measure."""
    start = time.perf_counter()
    try:
        data = bstcodec.encode(rec.motion, rmse=target, model=BST_METHODS[method])
        decoded = bstcodec.decode(data)
    except bstcodec.BstError as exc:
        return Result(method, target, seconds=time.perf_counter() - start, error=f"{type(exc).__name__}: {exc}")
    return Result(method, target, len(data), rec.error(decoded.points), time.perf_counter() - start)


def run_variant(rec: Recording, target: float, method: str, variant: peers.Variant) -> Result:
    """Bisect one peer variant's knob to ``target``, then encode/decode at that knob and measure."""
    start = time.perf_counter()

    def error(knob: float) -> float:
        points = variant.preview(knob) if variant.preview else variant.roundtrip(knob).points
        return rec.error(points)

    search = bisect_knob(error, target, variant.start * target)
    coded = variant.roundtrip(search.knob)
    return Result(
        method,
        target,
        coded.nbytes,
        rec.error(coded.points),
        time.perf_counter() - start,
        variant=variant.name,
        knob=search.knob,
        knob_fail=search.knob_fail if math.isfinite(search.knob_fail) else None,
        evaluations=search.evaluations,
    )


def run_peer(rec: Recording, target: float, method: str, variants: list[peers.Variant]) -> Result:
    """Every variant of a peer at ``target``; the smallest is the peer's result."""
    results, failures = [], []
    for variant in variants:
        try:
            results.append(run_variant(rec, target, method, variant))
        except BisectionError as exc:
            failures.append(f"{variant.name}: {exc}")
    if not results:
        return Result(method, target, error="; ".join(failures))
    best = min(results, key=lambda r: r.nbytes)
    best.seconds = sum(r.seconds for r in results)
    best.variants = {r.variant: r.nbytes for r in results}
    return best


def bench_recording(rec: Recording, targets: Sequence[float]) -> list[Result]:
    """All lossy methods at all targets on one recording."""
    families = {method: build(rec.filled) for method, build in PEER_FAMILIES.items()}
    results = []
    for target in targets:
        for method in BST_METHODS:
            results.append(run_bst(rec, target, method))
        for method, variants in families.items():
            results.append(run_peer(rec, target, method, variants))
        log(f"  {rec.name} @ {target:g} mm: " + ", ".join(_progress(r) for r in results[-len(LOSSY_METHODS) :]))
    return results


def _progress(r: Result) -> str:
    return f"{r.method} {r.nbytes} B ({r.seconds:.1f} s)" if r.ok else f"{r.method} FAILED"


# --------------------------------------------------------------------------- report


def ratio(rec: Recording, nbytes: int | None) -> float | None:
    """float32 points size / ``nbytes``."""
    return rec.float32_bytes / nbytes if nbytes else None


def find(results: list[Result], method: str, target: float) -> Result | None:
    """The result of ``method`` at ``target``, if any."""
    return next((r for r in results if r.method == method and r.target_mm == target), None)


def best_peer(results: list[Result], target: float) -> Result | None:
    """The smallest successful lossy peer at ``target``."""
    found = [r for m in PEER_FAMILIES if (r := find(results, m, target)) and r.ok]
    return min(found, key=lambda r: r.nbytes) if found else None


def summarise(bench: list[tuple[Recording, list[Result]]], targets: Sequence[float]) -> dict:
    """Geometric mean of best-peer bytes / bstcodec bytes, and where a peer is smaller."""
    logs, smaller, missing = [], [], []
    for rec, results in bench:
        for target in targets:
            bst, peer = find(results, "bst", target), best_peer(results, target)
            if not (bst and bst.ok and peer):
                missing.append([rec.name, target])
                continue
            logs.append(math.log(peer.nbytes / bst.nbytes))
            smaller.extend(
                {
                    "recording": rec.name,
                    "target_mm": target,
                    "method": r.method,
                    "bytes": r.nbytes,
                    "bst_bytes": bst.nbytes,
                }
                for m in PEER_FAMILIES
                if (r := find(results, m, target)) and r.ok and r.nbytes < bst.nbytes
            )
    geomean = math.exp(statistics.fmean(logs)) if logs else None
    return {"geomean_best_peer_over_bst": geomean, "pairs": len(logs), "peer_smaller": smaller, "not_compared": missing}


def _g(x: float | None) -> str:
    return "—" if x is None else f"{x:.{TABLE_DIGITS}g}"


def _cell(rec: Recording, r: Result | None) -> str:
    if r is None or not r.ok:
        return "failed" if r else "—"
    return f"{r.nbytes} ({rec.float32_bytes / r.nbytes:.1f}x)"


def _table(header: Sequence[str], rows: list[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(row) + " |" for row in rows]


def _shape(rec: Recording) -> str:
    return f"{rec.motion.n_frames} x {rec.motion.n_markers}"


def lossy_rows(bench: list[tuple[Recording, list[Result]]], targets: Sequence[float]) -> list[list[str]]:
    """Rows of the bytes (ratio) table."""
    rows = []
    for rec, results in bench:
        for t in targets:
            bst, peer = find(results, "bst", t), best_peer(results, t)
            rel = _g(peer.nbytes / bst.nbytes) if bst and bst.ok and peer else "—"
            cells = [_cell(rec, find(results, m, t)) for m in LOSSY_METHODS]
            rows.append([rec.name, _shape(rec), f"{t:g}", *cells, rel])
    return rows


def rmse_rows(bench: list[tuple[Recording, list[Result]]], targets: Sequence[float]) -> list[list[str]]:
    """Rows of the achieved-RMSE table."""
    rows = []
    for rec, results in bench:
        for t in targets:
            cells = [_g(r.rmse_mm) if (r := find(results, m, t)) else "—" for m in LOSSY_METHODS]
            rows.append([rec.name, f"{t:g}", *cells])
    return rows


def settings_rows(bench: list[tuple[Recording, list[Result]]], targets: Sequence[float]) -> list[list[str]]:
    """Rows of the table of winning peer variants and knobs."""
    rows = []
    for rec, results in bench:
        for t in targets:
            cells = []
            for m in PEER_FAMILIES:
                r = find(results, m, t)
                cells.append(f"{r.variant} @ {_g(r.knob)}" if r and r.ok else "—")
            rows.append([rec.name, f"{t:g}", *cells])
    return rows


def render_markdown(
    bench: list[tuple[Recording, list[Result]]], targets: Sequence[float], summary: dict, meta: dict
) -> str:
    """The ``bench.md`` report."""
    lines = [
        "# bstcodec side-by-side benchmark",
        "",
        f"`{meta['command']}` — {meta['date']}, bstcodec {meta['bstcodec']}, "
        f"{meta['machine']['cpu']} ({meta['machine']['cores']} cores), numpy {meta['machine']['numpy']}.",
        "",
        "Bytes of the whole compressed output (ratio = float32 points, F·P·3·4 bytes, / size). "
        "3D RMSE measured by the bench on the valid samples; peers get the points with gaps "
        "filled by linear interpolation and are not charged for the mask. Peer knobs bisected "
        f"to within {KNOB_REL_TOL:.0%} (a knob {KNOB_REL_TOL:.0%} larger misses the target).",
        "",
        "## Size at a target 3D RMSE: bytes (ratio)",
        "",
        *_table(
            ["recording", "F x P", "target mm", *(TITLES[m] for m in LOSSY_METHODS), "best peer / bstcodec"],
            lossy_rows(bench, targets),
        ),
        "",
        "## Summary",
        "",
    ]
    lines += summary_lines(summary)
    lines += [
        "",
        "## Achieved 3D RMSE (mm)",
        "",
        *_table(["recording", "target mm", *(TITLES[m] for m in LOSSY_METHODS)], rmse_rows(bench, targets)),
        "",
        "## Lossless references: bytes (ratio)",
        "",
        *_table(
            ["recording", "F x P", "valid", "float32 points", "zstd -19", "xz -9e", "bstcodec --lossless", "C3D file"],
            [
                [
                    rec.name,
                    _shape(rec),
                    f"{rec.mask.mean():.1%}",
                    str(rec.float32_bytes),
                    *(_lossless_cell(rec, lossless.get(k)) for k in ("zstd-19", "xz-9e", "bstcodec --lossless")),
                    f"{rec.c3d_bytes} ({rec.float32_bytes / rec.c3d_bytes:.2f}x)" if rec.c3d_bytes else "-",
                ]
                for (rec, _), lossless in zip(bench, meta["lossless"], strict=True)
            ],
        ),
        "",
        "bstcodec --lossless reproduces the stored values bit for bit (integers times POINT:SCALE, or "
        "float32) on the valid samples; it is checked by decoding. Ratios against float32 points.",
        "",
        "## Analog channels, lossless: bytes (ratio to float32 analogs)",
        "",
        *_table(
            ["recording", "channels x samples", "float32", "zstd -19", "xz -9e", "bstcodec ANLG"],
            [
                [
                    rec.name,
                    f"{a['channels']} x {a['samples']}",
                    str(a["float32"]),
                    *(f"{a[k]} ({a['float32'] / a[k]:.2f}x)" for k in ("zstd", "xz", "bstcodec")),
                ]
                for (rec, _), a in zip(bench, meta.get("analogs", []), strict=False)
                if a
            ],
        ),
        "",
        "## Peer settings found (variant @ knob: SZ3 abs bound, ZFP tolerance, quantiser step; mm)",
        "",
        *_table(["recording", "target mm", *(TITLES[m] for m in PEER_FAMILIES)], settings_rows(bench, targets)),
        "",
    ]
    return "\n".join(lines)


def _lossless_cell(rec: Recording, n: int | None) -> str:
    return "-" if n is None else f"{n} ({rec.float32_bytes / n:.2f}x)"


def summary_lines(summary: dict) -> list[str]:
    """The summary paragraph of ``bench.md``."""
    lines = [
        f"Geometric mean over {summary['pairs']} (recording, target) pairs of best peer bytes / bstcodec "
        f"default bytes: **{_g(summary['geomean_best_peer_over_bst'])}** (> 1: bstcodec is smaller).",
        "",
    ]
    if summary["peer_smaller"]:
        lines.append("Pairs where a peer is smaller than bstcodec default:")
        lines += [
            f"- {s['recording']} @ {s['target_mm']:g} mm: {TITLES[s['method']]} {s['bytes']} B < {s['bst_bytes']} B"
            for s in summary["peer_smaller"]
        ]
    else:
        lines.append("No peer is smaller than bstcodec default on any (recording, target).")
    if summary["not_compared"]:
        lines.append("")
        pairs = ", ".join(f"{name} @ {t:g} mm" for name, t in summary["not_compared"])
        lines.append(f"Not compared (a method failed): {pairs}")
    return lines


def plot_curves(bench: list[tuple[Recording, list[Result]]], targets: Sequence[float], path: Path) -> None:
    """Size vs achieved RMSE, log-log, one panel per recording, a line per lossy method.

    The x ticks are the swept ``targets``.
    """
    from matplotlib.figure import Figure
    from matplotlib.ticker import NullFormatter

    n = len(bench)
    cols = min(n, PLOT_COLUMNS)
    rows = math.ceil(n / cols)
    fig = Figure(figsize=(PANEL_SIZE_IN[0] * cols, PANEL_SIZE_IN[1] * rows), layout="constrained")
    axes = fig.subplots(rows, cols, squeeze=False)
    for ax, (rec, results) in zip(axes.flat, bench, strict=False):
        for method in LOSSY_METHODS:
            points = sorted((r.rmse_mm, r.nbytes) for r in results if r.method == method and r.ok and r.rmse_mm > 0)
            if points:
                x, y = zip(*points, strict=True)
                ax.plot(x, y, marker="o", label=TITLES[method])
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xticks(list(targets), [f"{t:g}" for t in targets])
        ax.xaxis.set_minor_formatter(NullFormatter())
        ax.set_title(f"{rec.name} ({_shape(rec)})", fontsize="small")
        ax.set_xlabel("3D RMSE (mm)")
        ax.set_ylabel("bytes")
        ax.grid(True, which="both", alpha=GRID_ALPHA)
    axes.flat[0].legend(fontsize=LEGEND_FONT_SIZE)
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    fig.savefig(path, dpi=PLOT_DPI)


# --------------------------------------------------------------------------- machine and speed


def machine() -> dict:
    """CPU model, cores, load and library versions."""
    cpu = platform.processor() or "unknown"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.is_file():
        lines = cpuinfo.read_text().splitlines()
        names = [line.split(":", 1)[1].strip() for line in lines if line.startswith("model name")]
        cpu = names[0] if names else cpu
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "usable_cores": len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count(),
        "load_average": [round(x, 2) for x in os.getloadavg()] if hasattr(os, "getloadavg") else None,
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": np.__version__,
        "pysz": importlib.metadata.version("pysz"),
        "zfpy": importlib.metadata.version("zfpy"),
    }


def speed_recording(folder: Path) -> bstcodec.Motion:
    """About :data:`SPEED_FRAMES` real frames: the two tennis serves, alternately time-reversed.

    ``kinematics_tennis_serve_nan`` is the same 1092 x 39 recording as
    ``kinematics_tennis_serve`` with gaps, so playing every second copy backwards
    keeps the positions continuous at the joins (serve ends where the reversed copy
    starts, and so on); the result has real gaps too. Trimmed to SPEED_FRAMES.
    """
    first, second = (read_motion(folder / name) for name in SPEED_SOURCES)
    if first.labels != second.labels:
        raise ValueError(f"{SPEED_SOURCES} do not have the same markers")
    pieces, frames = [], 0
    while frames < SPEED_FRAMES:
        piece = first.points if len(pieces) % 2 == 0 else second.points[::-1]
        pieces.append(piece)
        frames += piece.shape[0]
    points = np.concatenate(pieces)[:SPEED_FRAMES]
    return bstcodec.Motion(points=points, labels=first.labels, rate=first.rate, units=first.units)


def median_times(calls: dict[str, tuple[Callable[[], object], int]]) -> dict[str, float]:
    """Median wall time (s) of each of ``calls`` (name: (function, repetitions)), run in turn.

    One round calls each function once, so that a machine's slow and fast spells (a
    shared VM's can double a memory-bound call) fall alike on the codecs a ratio
    compares. A function whose repetitions are done still runs, untimed, until the
    last round: the others' last repetitions then follow the same calls as their
    first.
    """
    times: dict[str, list[float]] = {name: [] for name in calls}
    for i in range(max(reps for _, reps in calls.values())):
        for name, (fn, reps) in calls.items():
            start = time.perf_counter()
            fn()
            if i < reps:
                times[name].append(time.perf_counter() - start)
    return {name: statistics.median(t) for name, t in times.items()}


def page_faults(fn: Callable[[], object], reps: int) -> float:
    """Minor page faults per call of ``fn`` (fresh pages the kernel maps for new arrays)."""
    before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    for _ in range(reps):
        fn()
    return (resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before) / reps


def run_speed(folder: Path, reps: int, sz3_reps: int, system_allocator: bool = False) -> dict:
    """Time bstcodec encode/decode and SZ3 compress/decompress on the speed recording.

    Unless ``system_allocator``, freed memory is kept for reuse (as ``bstc`` does,
    :mod:`bstcodec.apps.allocator`); the setting is the process's, so SZ3 runs with it too.
    """
    kept = False if system_allocator else bstcodec.apps.allocator.keep_freed_memory()
    motion = speed_recording(folder)
    rec = prepare(motion, "speed")
    log(f"speed: {motion.n_frames} x {motion.n_markers}, {rec.mask.mean():.2%} valid; bstcodec x {reps} ...")
    # The pieces repeat one another: a default encode would store them as copies (COPY), which
    # recordings rarely allow. The model is timed without copy search, plus the search alone.
    data = bstcodec.encode(motion, rmse=SPEED_TARGET_MM, find_copies=False)
    decoded = bstcodec.decode(data)
    sz3, sz3_calls = sz3_calls_of(rec, sz3_reps)
    steps = synthesis_calls(data, reps)
    times = median_times(
        {
            "model": (lambda: bstcodec.encode(motion, rmse=SPEED_TARGET_MM, find_copies=False), reps),
            "search": (lambda: bstcodec.model.copies.find(motion.points), reps),
            "decode": (lambda: bstcodec.decode(data), reps),
            "model_1": (one_thread(lambda: bstcodec.encode(motion, rmse=SPEED_TARGET_MM, find_copies=False)), reps),
            "search_1": (one_thread(lambda: bstcodec.model.copies.find(motion.points)), reps),
            "decode_1": (one_thread(lambda: bstcodec.decode(data)), reps),
            **sz3_calls,
            **steps,
        }
    )
    model_s, search_s, decode_s = times["model"], times["search"], times["decode"]
    encode_1_s, decode_1_s = times["model_1"] + times["search_1"], times["decode_1"]
    sz3_encode_s, sz3_decode_s = times["sz3_encode"], times["sz3_decode"]
    encode_s = model_s + search_s
    faults = {
        "encode": page_faults(lambda: bstcodec.encode(motion, rmse=SPEED_TARGET_MM, find_copies=False), 1),
        "decode": page_faults(lambda: bstcodec.decode(data), reps),
    }
    coded = bstcodec.format.bitstream.read(data).coded
    segments = coded.segments

    def prep() -> np.ndarray:
        return peers.LAYOUT_1D.forward(peers.fill_missing(motion.points, rec.mask))

    prep_s = median_times({"prep": (prep, sz3_reps)})["prep"]
    return {
        "recording": f"{' + '.join(SPEED_SOURCES)} (every 2nd copy reversed), first {SPEED_FRAMES} frames",
        "frames": motion.n_frames,
        "markers": motion.n_markers,
        "valid_fraction": float(rec.mask.mean()),
        "target_mm": SPEED_TARGET_MM,
        "reps": reps,
        "sz3_reps": sz3_reps,
        "bst_bytes": len(data),
        "bst_coefficients": int(sum(s.q.size for s in segments)),
        "bst_ks": int(coded.ks),
        "bst_nonzero": int(sum(np.count_nonzero(s.q) for s in segments)),
        "bst_rmse_mm": rec.error(decoded.points),
        "bst_encode_s": encode_s,
        "bst_model_encode_s": model_s,
        "bst_copy_search_s": search_s,
        "bst_bytes_with_copies": len(bstcodec.encode(motion, rmse=SPEED_TARGET_MM)),
        "bst_decode_s": decode_s,
        "sz3_layout": f"{peers.LAYOUT_1D.name}/{SPEED_SZ3_ALGORITHM}",
        "sz3_abs_bound_mm": sz3.knob,
        "sz3_bytes": sz3.nbytes,
        "sz3_rmse_mm": sz3.rmse_mm,
        "sz3_encode_s": sz3_encode_s,
        "sz3_decode_s": sz3_decode_s,
        "sz3_fill_and_layout_s": prep_s,
        "encode_over_sz3": encode_s / sz3_encode_s,
        "decode_over_sz3": decode_s / sz3_decode_s,
        "threads": bstcodec.threads.thread_count(),
        "bst_encode_one_thread_s": encode_1_s,
        "bst_decode_one_thread_s": decode_1_s,
        "synthesis_calls_s": {name: times[name] for name in steps},
        "freed_memory_kept": kept,
        "page_faults_per_call": faults,
        "recordings": [speed_of_recording(path, reps, sz3_reps) for path in find_recordings([folder])],
        "machine": machine(),
    }


def synthesis_calls(data: bytes, reps: int) -> dict[str, tuple[Callable[[], object], int]]:
    """The synthesis' two library calls alone, for :func:`median_times`, on one thread and on arrays
    of the shapes of the segments of ``data``: ``idct``, scipy's inverse DCT of each segment's Ks x L
    coefficients, and ``product``, numpy's F x (Ks + 1) by (Ks + 1) x D product (the mean rides on
    the last row). What they take is a floor for a decoder of this file that synthesises with them.
    """
    coded = bstcodec.format.bitstream.read(data).coded
    ks, frames = coded.ks, int(coded.segment_lengths.sum())
    blocks = []
    for segment in coded.segments:
        block = np.zeros((ks, segment.length))
        block[:, : segment.q.shape[0]] = segment.q.T
        blocks.append(block)
    weights, basis = np.ones((frames, ks + 1)), np.ones((ks + 1, coded.dim))

    def product() -> np.ndarray:
        with bstcodec.threads.single_threaded():
            return np.matmul(weights, basis)

    return {
        "idct": (lambda: [scipy.fft.idct(block, type=2, norm="ortho", axis=1) for block in blocks], reps),
        "product": (product, reps),
    }


def sz3_calls_of(rec: Recording, reps: int) -> tuple[Result, dict[str, tuple[Callable[[], object], int]]]:
    """SZ3 at the bound meeting SPEED_TARGET_MM on ``rec``, and its compress and decompress calls
    for :func:`median_times` (on the prepared 1-D float32 layout: gap filling and layout excluded)."""
    variant = peers.sz3_variant(rec.filled, peers.LAYOUT_1D, SPEED_SZ3_ALGORITHM)
    sz3 = run_variant(rec, SPEED_TARGET_MM, "sz3", variant)
    algorithm = peers.SZ3_ALGORITHMS[SPEED_SZ3_ALGORITHM]
    layout = peers.LAYOUT_1D.forward(rec.filled)
    stream = peers.sz3_compress(layout, sz3.knob, algorithm)
    return sz3, {
        "sz3_encode": (lambda: peers.sz3_compress(layout, sz3.knob, algorithm), reps),
        "sz3_decode": (lambda: peers.sz3_decompress(stream, layout.shape), reps),
    }


def speed_of_recording(path: Path, reps: int, sz3_reps: int) -> dict:
    """bstcodec (default encode at SPEED_TARGET_MM, copy search included) and SZ3 times on one shared recording."""
    rec = load(path)
    log(f"speed: {path.name} ...")
    data = bstcodec.encode(rec.motion, rmse=SPEED_TARGET_MM)
    sz3, sz3_calls = sz3_calls_of(rec, sz3_reps)
    times = median_times(
        {
            "encode": (lambda: bstcodec.encode(rec.motion, rmse=SPEED_TARGET_MM), reps),
            "decode": (lambda: bstcodec.decode(data), reps),
            **sz3_calls,
        }
    )
    return {
        "name": rec.name,
        "frames": rec.motion.n_frames,
        "markers": rec.motion.n_markers,
        "bst_bytes": len(data),
        "bst_encode_s": times["encode"],
        "bst_decode_s": times["decode"],
        "sz3_bytes": sz3.nbytes,
        "sz3_encode_s": times["sz3_encode"],
        "sz3_decode_s": times["sz3_decode"],
        "encode_over_sz3": times["encode"] / times["sz3_encode"],
        "decode_over_sz3": times["decode"] / times["sz3_decode"],
    }


def profile_speed(folder: Path) -> str:
    """cProfile of one bstcodec encode and one decode of the speed recording (top functions)."""
    import cProfile
    import io
    import pstats

    motion = speed_recording(folder)
    data = bstcodec.encode(motion, rmse=SPEED_TARGET_MM, find_copies=False)  # warm caches and imports
    out = io.StringIO()
    calls = {
        "encode": lambda: bstcodec.encode(motion, rmse=SPEED_TARGET_MM, find_copies=False),
        "copies.find": lambda: bstcodec.model.copies.find(motion.points),
        "decode": lambda: bstcodec.decode(data),
    }
    for name, fn in calls.items():
        profiler = cProfile.Profile()
        profiler.runcall(fn)
        out.write(f"# bstcodec.{name}, by cumulative time\n")
        pstats.Stats(profiler, stream=out).sort_stats("cumulative").print_stats(PROFILE_LINES)
    return out.getvalue()


def one_thread(fn: Callable[[], object]) -> Callable[[], object]:
    """``fn`` run with the codec on one thread (``bstcodec.threads.set_threads(1)``)."""

    def call() -> object:
        bstcodec.threads.set_threads(1)
        try:
            return fn()
        finally:
            bstcodec.threads.set_threads(None)

    return call


#: How the speed report names the allocator setting (:mod:`bstcodec.apps.allocator`).
ALLOCATOR_NOTE = {True: "kept for reuse (as `bstc` does)", False: "returned to the system (glibc's default)"}


def render_speed(s: dict) -> str:
    """Markdown for the ``--speed`` result."""
    m = s["machine"]
    rows = [
        [
            "bstcodec (rmse=2, search included)",
            f"{s['bst_encode_s'] * 1e3:.1f}",
            f"{s['bst_decode_s'] * 1e3:.2f}",
            str(s["bst_bytes"]),
            _g(s["bst_rmse_mm"]),
        ],
        [
            f"SZ3 {s['sz3_layout']} abs {_g(s['sz3_abs_bound_mm'])} mm",
            f"{s['sz3_encode_s'] * 1e3:.2f}",
            f"{s['sz3_decode_s'] * 1e3:.2f}",
            str(s["sz3_bytes"]),
            _g(s["sz3_rmse_mm"]),
        ],
        ["ratio bstcodec / SZ3", f"{s['encode_over_sz3']:.1f}x", f"{s['decode_over_sz3']:.1f}x", "", ""],
        [
            "bstcodec on one thread (`BSTC_THREADS=1`)",
            f"{s['bst_encode_one_thread_s'] * 1e3:.1f}",
            f"{s['bst_decode_one_thread_s'] * 1e3:.2f}",
            "",
            "",
        ],
        [
            "ratio, one thread / SZ3",
            f"{s['bst_encode_one_thread_s'] / s['sz3_encode_s']:.1f}x",
            f"{s['bst_decode_one_thread_s'] / s['sz3_decode_s']:.1f}x",
            "",
            "",
        ],
    ]
    return "\n".join(
        [
            "# Speed",
            "",
            f"Recording: {s['recording']}: {s['frames']} x {s['markers']}, {s['valid_fraction']:.2%} valid.",
            f"Median of {s['reps']} runs (bstcodec) and {s['sz3_reps']} runs (SZ3), same process, "
            "the calls in turn (each in every round, untimed past its count), file reading excluded;",
            f"SZ3 times are the compress/decompress calls on the prepared 1-D float32 array "
            f"(gap filling + layout: {s['sz3_fill_and_layout_s'] * 1e3:.2f} ms more).",
            f"bstcodec uses up to {s['threads']} threads (`bstcodec.threads`; the shared recordings below too), "
            "SZ3 one.",
            "",
            *_table(["", "encode ms", "decode ms", "bytes", "3D RMSE mm"], rows),
            "",
            f"The `.bst` file codes {s['bst_coefficients']:,} coefficients, {s['bst_nonzero']:,} of them non-zero.",
            "",
            *_synthesis_floor(s),
            "The recording's pieces repeat one another, which a default encode stores as copies (`COPY`, "
            f"{s['bst_bytes_with_copies']} bytes); real recordings rarely allow that, so the encode is timed "
            f"without copy search ({s['bst_model_encode_s'] * 1e3:.1f} ms) plus the copy search alone "
            f"({s['bst_copy_search_s'] * 1e3:.1f} ms), and the decode on the file without copies.",
            "",
            *_recording_speeds(s["recordings"]),
            f"Allocator: freed memory {ALLOCATOR_NOTE[s['freed_memory_kept']]}; "
            f"page faults per bstcodec encode {s['page_faults_per_call']['encode']:,.0f}, "
            f"per decode {s['page_faults_per_call']['decode']:,.0f}.",
            "",
            f"Machine: {m['cpu']}, {m['cores']} cores ({m['usable_cores']} usable), load {m['load_average']}, "
            f"{m['platform']}, Python {m['python']}, numpy {m['numpy']}, pysz {m['pysz']}.",
            "",
        ]
    )


def _synthesis_floor(s: dict) -> list[str]:
    """Markdown lines: the synthesis' library calls alone, against SZ3's decode."""
    call, sz3 = s["synthesis_calls_s"], s["sz3_decode_s"]
    ks, frames, dim = s["bst_ks"], s["frames"], 3 * s["markers"]
    return [
        f"The decode's synthesis makes two library calls; alone, on one thread, in the same rotation, they take "
        f"{call['idct'] * 1e3:.2f} ms (scipy's inverse DCT of {ks} x {frames} coefficients) and "
        f"{call['product'] * 1e3:.2f} ms (numpy's {frames} x {ks + 1} by {ks + 1} x {dim} product): "
        f"together {(call['idct'] + call['product']) / sz3:.1f}x SZ3's whole decode.",
        "",
    ]


def _recording_speeds(recordings: list[dict]) -> list[str]:
    """Markdown lines: the speed table of the shared recordings, with geometric means of the ratios."""
    if not recordings:
        return []
    rows = [
        [
            f"{r['name']} ({r['frames']} x {r['markers']})",
            f"{r['bst_encode_s'] * 1e3:.1f}",
            f"{r['sz3_encode_s'] * 1e3:.2f}",
            f"{r['encode_over_sz3']:.0f}x",
            f"{r['bst_decode_s'] * 1e3:.2f}",
            f"{r['sz3_decode_s'] * 1e3:.2f}",
            f"{r['decode_over_sz3']:.1f}x",
            f"{r['bst_bytes']} / {r['sz3_bytes']}",
        ]
        for r in recordings
    ]
    means = {key: math.exp(statistics.fmean(math.log(r[key]) for r in recordings)) for key in SPEED_RATIOS}
    rows.append(
        ["geometric mean", "", "", f"{means['encode_over_sz3']:.0f}x", "", "", f"{means['decode_over_sz3']:.1f}x", ""]
    )
    header = ["shared recording", "encode ms", "SZ3", "ratio", "decode ms", "SZ3", "ratio", "bytes bst / SZ3"]
    return [
        f"The shared recordings, one by one (default encode at {_g(SPEED_TARGET_MM)} mm, copy search included; "
        f"SZ3 at the bound meeting the same RMSE; median of the same numbers of runs):",
        "",
        *_table(header, rows),
        "",
    ]


# --------------------------------------------------------------------------- main


def parse_targets(text: str) -> tuple[float, ...]:
    """``"0.5,1,2"`` -> (0.5, 1.0, 2.0); every target must be positive."""
    targets = tuple(float(t) for t in text.split(",") if t.strip())
    if not targets or min(targets) <= 0:
        raise argparse.ArgumentTypeError(f"targets must be positive numbers, got {text!r}")
    return targets


def positive_int(text: str) -> int:
    """An integer >= 1 (repetition counts)."""
    value = int(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a positive integer, got {text!r}")
    return value


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    """Command-line options (see the module docstring)."""
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("paths", nargs="*", type=Path, help=f"C3D files or folders (default {DEFAULT_DATA})")
    parser.add_argument("--targets", type=parse_targets, default=None, help="target 3D RMSEs in mm (default 0.5,1,2)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="output folder (default bench-out/)")
    parser.add_argument("--curves", action="store_true", help=f"also sweep {CURVE_TARGETS_MM} mm for the plot")
    parser.add_argument("--quick", action="store_true", help="smoke run: one recording, one target")
    parser.add_argument("--lossless", action="store_true", help="with --quick: still run the lossless comparisons")
    parser.add_argument("--speed", action="store_true", help="timing mode on a ~5000-frame recording")
    parser.add_argument("--profile", action="store_true", help="--speed: also write speed-profile.txt (cProfile)")
    parser.add_argument("--reps", type=positive_int, default=SPEED_REPS, help="--speed: bstcodec repetitions")
    parser.add_argument(
        "--system-allocator", action="store_true", help="--speed: leave glibc's thresholds (bstc raises them)"
    )
    parser.add_argument("--sz3-reps", type=positive_int, default=SPEED_SZ3_REPS, help="--speed: SZ3 repetitions")
    return parser.parse_args(argv)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark; returns the exit status."""
    args = parse_args(argv)
    args.out.mkdir(parents=True, exist_ok=True)
    if args.speed:
        folder = next((p for p in args.paths if p.is_dir()), DEFAULT_DATA)
        result = run_speed(folder, args.reps, args.sz3_reps, args.system_allocator)
        (args.out / "speed.json").write_text(json.dumps(result, indent=2) + "\n")
        text = render_speed(result)
        (args.out / "speed.md").write_text(text)
        print(text)
        if args.profile:
            report = profile_speed(folder)
            (args.out / "speed-profile.txt").write_text(report)
            print(report)
        return 0

    targets = args.targets or (DEFAULT_TARGETS_MM if not args.quick else (QUICK_TARGET_MM,))
    paths = find_recordings(args.paths or ([SMALL_SAMPLE] if args.quick else [DEFAULT_DATA]))
    if args.quick:
        paths, targets = paths[:1], targets[:1]
    if not paths:
        log("no recordings found")
        return 1
    swept = sorted(set(targets) | set(CURVE_TARGETS_MM)) if args.curves else list(targets)

    bench, lossless, analogs = [], [], []
    quick_lossless = args.quick and not args.lossless
    for path in paths:
        log(f"{path.name} ...")
        rec = load(path)
        sizes = peers.lossless_sizes(rec.motion.points.astype(np.float32))
        if not quick_lossless:
            sizes["bstcodec --lossless"] = lossless_bst(Path(rec.path)) if rec.path else None
        lossless.append(sizes)
        analogs.append(extras_sizes(Path(rec.path)) if rec.path and not quick_lossless else None)
        bench.append((rec, bench_recording(rec, swept)))

    summary = summarise(bench, targets)
    meta = {
        "command": "python tools/bench.py " + " ".join(sys.argv[1:] if argv is None else argv),
        "date": datetime.datetime.now().isoformat(timespec="seconds"),
        "bstcodec": bstcodec.__version__,
        "machine": machine(),
        "lossless": lossless,
        "analogs": analogs,
    }
    write_outputs(args.out, bench, targets, summary, meta)
    print((args.out / "bench.md").read_text())
    return 0


def write_outputs(
    out: Path, bench: list[tuple[Recording, list[Result]]], targets: Sequence[float], summary: dict, meta: dict
) -> None:
    """``bench.md``, ``bench.json`` and ``rate_distortion.png`` in ``out``."""
    (out / "bench.md").write_text(render_markdown(bench, targets, summary, meta))
    records = [
        {
            "name": rec.name,
            "path": rec.path,
            "frames": rec.motion.n_frames,
            "markers": rec.motion.n_markers,
            "valid_fraction": float(rec.mask.mean()),
            "float32_bytes": rec.float32_bytes,
            "c3d_bytes": rec.c3d_bytes,
            "lossless": lossless,
            "results": [{**asdict(r), "ratio": ratio(rec, r.nbytes)} for r in results],
        }
        for (rec, results), lossless in zip(bench, meta["lossless"], strict=True)
    ]
    doc = {
        **{k: v for k, v in meta.items() if k != "lossless"},
        "targets_mm": list(targets),
        "knob_rel_tol": KNOB_REL_TOL,
        "summary": summary,
        "recordings": records,
    }
    (out / "bench.json").write_text(json.dumps(doc, indent=2) + "\n")
    swept = sorted({r.target_mm for _, results in bench for r in results})
    plot_curves(bench, swept, out / "rate_distortion.png")


if __name__ == "__main__":
    sys.exit(main())
