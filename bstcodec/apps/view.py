"""``bstc view``: a self-contained HTML player of a recording, optionally against its original.

The page (template ``bstcodec/data/viewer.html``) is one file with no network
access: its JavaScript (about 18 kB, plain ``<canvas>`` 2D drawing with a
perspective projection) and the data are inlined; a Content-Security-Policy
forbids every external resource. It plays the markers in 3D (drag to orbit,
shift-drag to pan, wheel to zoom, play/pause, time slider, the file's frame
rate) and, with an original to compare to, overlays the original (grey rings)
and the decoded markers (dots coloured by their 3D error), with the per-frame
error curve under the player. Missing samples are not drawn.

Embedded data
    Positions are int16, quantised on the bounding box of the valid samples
    (step = largest box side / 65534, e.g. 0.05 mm for a 3 m volume); -32768
    marks a missing sample. Per-sample errors are computed in float64 before
    quantisation and stored as uint16 (step = largest error / 65534). Arrays are
    little-endian and base64-encoded inside a JSON block.

Size limit and decimation
    The page holds at most :data:`MAX_SAMPLES` marker-frames (frames x markers)
    per track. A longer recording is decimated in time: every k-th frame is kept
    with k = ceil(F x P / MAX_SAMPLES), and the page plays them at rate / k so
    playback stays in real time. The error curve then shows, for each kept
    frame, the RMSE (and the max) over its whole window of k frames, so no
    error peak is lost between kept frames. At the limit a comparison page is
    about 7.5 MB (14 bytes per marker-frame, base64).

Sticks
    Labelled markers that move together are joined (a marker labelled ``""``,
    ``*12`` or ``Unlabeled ...`` is not). For every pair of markers the
    distance between them is measured on up to :data:`STICK_FRAMES` evenly
    spaced frames where both are present. A pair is rigid-ish when both were
    seen together in at least :data:`MIN_STICK_COVISIBLE` of those frames and
    the distance varies little: standard deviation at most
    :data:`MAX_STICK_STD_MM` and at most :data:`MAX_STICK_CV` of the mean.
    Each marker is joined to its :data:`STICKS_PER_MARKER` nearest rigid-ish
    partners (nearest by mean distance, so a still subject, where every pair
    is rigid, gets local sticks rather than head-to-toe ones).

The comparison helpers (:func:`compare`, :class:`Comparison`) are shared with
``bstc plot``.
"""

from __future__ import annotations

import base64
import html
import json
import math
import sys
import warnings
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from ..errors import EXIT_OK, DataLossWarning, InputError, OutputError, UsageError
from ..motion import XYZ, Motion, valid_mask

#: Most marker-frames (frames x markers) the page holds per track; longer recordings are decimated in time.
MAX_SAMPLES = 400_000
#: Each marker is joined by a stick to at most this many rigid-ish partners.
STICKS_PER_MARKER = 2
#: A stick joins a rigid-ish pair: the distance varies by at most this share of its mean (std / mean) ...
MAX_STICK_CV = 0.05
#: ... and by at most this many millimetres (standard deviation).
MAX_STICK_STD_MM = 6.0
#: Smallest share of the sampled frames in which both markers of a stick must be present.
MIN_STICK_COVISIBLE = 0.3
#: Frames (evenly spaced) on which the pair distances are measured.
STICK_FRAMES = 400
#: Labels of unidentified markers (compared in lower case): these get no sticks.
UNLABELLED_PREFIXES = ("*", "unlabeled", "unlabelled", "unnamed")
#: Above this many markers no sticks are derived (the pair count grows as P^2).
MAX_STICK_MARKERS = 1000
#: int16 code of a missing sample; valid samples use -HALF..HALF.
INT16_MISSING = -32768
INT16_HALF = 32767
#: uint16 code of a sample with no error (missing in either recording); errors use 0..ERR_LEVELS.
ERR_MISSING = 65535
ERR_LEVELS = 65534
#: The colour scale of the errors ends at this percentile of the per-sample errors.
COLOUR_PERCENTILE = 99.0
#: Percentile of the coordinates along the up axis taken as the floor.
FLOOR_PERCENTILE = 1.0
#: The camera follows the subject when the recording spans this many times the size of one frame.
FOLLOW_RATIO = 1.5
#: Floor grid lines are about this fraction of the size of one frame apart.
GRID_FRACTION = 0.25
#: Drawn marker radius, as a fraction of the size of one frame (at least MIN_RADIUS_MM).
RADIUS_FRACTION = 0.008
MIN_RADIUS_MM = 1.0
#: Markers listed in the page's "worst markers" panel.
WORST_LISTED = 8
#: Placeholders in the template.
TEMPLATE = "viewer.html"
DATA_SLOT = "{{DATA}}"
TITLE_SLOT = "{{TITLE}}"
GENERATOR_SLOT = "{{GENERATOR}}"
HTML_SUFFIX = ".html"
STDIO = "-"
#: Characters escaped in the JSON block so it cannot close its <script> element.
JSON_ESCAPES = {"<": "\\u003c", ">": "\\u003e", "&": "\\u0026"}


# --------------------------------------------------------------------------- reading and comparing


def load(path: str) -> Motion:
    """Read a recording for display (``.bst`` or ``.c3d``).

    Nothing is written to ``.bst`` here, so the reader's
    :class:`~bstcodec.errors.DataLossWarning` (analog channels not stored) is
    irrelevant and silenced.
    """
    from ..io import read

    if path == STDIO:
        raise UsageError("view and plot read files, not standard input: give a path")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataLossWarning)
        try:
            return read(path)
        except FileNotFoundError as exc:
            raise InputError(f"{path}: no such file") from exc
        except OSError as exc:
            raise InputError(f"{path}: cannot read ({exc.strerror or exc})") from exc


@dataclass
class Comparison:
    """A decoded recording against its original, frame for frame.

    Attributes
    ----------
    decoded, original
        The two recordings, with the same frames and markers (the original is
        cut to the decoded frame range when the decoded file is a part of it).
    error
        (F, P) 3D distance in mm; NaN where either sample is missing.
    lost
        (F, P) bool: present in the original, missing in the decoded.
    """

    decoded: Motion
    original: Motion
    error: np.ndarray
    lost: np.ndarray

    @property
    def rmse(self) -> float:
        """3D RMSE in mm over the samples present in both (NaN if none)."""
        return _rms(self.error, axis=None)

    @property
    def max_error(self) -> float:
        """Largest 3D error in mm (NaN if no sample is present in both)."""
        return _nanmax(self.error, axis=None)

    def frame_rmse(self) -> np.ndarray:
        """(F,) RMSE over the markers of each frame (NaN for a frame with no pair)."""
        return _rms(self.error, axis=1)

    def frame_max(self) -> np.ndarray:
        """(F,) largest error of each frame."""
        return _nanmax(self.error, axis=1)

    def marker_rmse(self) -> np.ndarray:
        """(P,) RMSE of each marker over the recording."""
        return _rms(self.error, axis=0)

    def marker_max(self) -> np.ndarray:
        """(P,) largest error of each marker."""
        return _nanmax(self.error, axis=0)

    def worst_markers(self, count: int) -> np.ndarray:
        """Indices of the ``count`` markers with the largest RMSE (markers with no error last)."""
        rmse = np.nan_to_num(self.marker_rmse(), nan=-1.0)
        return np.argsort(-rmse, kind="stable")[:count]


def _rms(error: np.ndarray, axis: int | None) -> float | np.ndarray:
    """Root mean square over ``axis`` ignoring NaN; NaN where nothing is present (no warning)."""
    present = ~np.isnan(error)
    total = np.where(present, error * error, 0.0).sum(axis=axis)
    count = present.sum(axis=axis)
    mean = np.divide(total, count, out=np.full(np.shape(total), np.nan), where=count > 0)
    return float(np.sqrt(mean)) if axis is None else np.sqrt(mean)


def _nanmax(error: np.ndarray, axis: int | None) -> float | np.ndarray:
    """Maximum over ``axis`` ignoring NaN; NaN where nothing is present (no warning)."""
    present = ~np.isnan(error)
    top = np.where(present, error, -np.inf).max(axis=axis, initial=-np.inf)
    top = np.where(np.isneginf(top), np.nan, top)
    return float(top) if axis is None else top


def _align(decoded: Motion, original: Motion) -> Motion:
    """The original cut to the frames of ``decoded`` (which may be a ``--frames`` part of it)."""
    if decoded.n_markers != original.n_markers:
        raise InputError(
            f"the recordings do not match: {decoded.n_markers} markers against {original.n_markers} in the original"
        )
    if decoded.n_frames == original.n_frames:
        return original
    start = decoded.first_frame - original.first_frame
    if start < 0 or start + decoded.n_frames > original.n_frames:
        raise InputError(
            f"the recordings do not match: {decoded.n_frames} frames from frame {decoded.first_frame} against "
            f"{original.n_frames} from frame {original.first_frame} in the original"
        )
    cut = original.points[start : start + decoded.n_frames]
    return Motion(points=cut, labels=original.labels, rate=original.rate, first_frame=decoded.first_frame)


def compare(decoded: Motion, original: Motion) -> Comparison:
    """Match ``decoded`` to ``original`` and measure the 3D error of every sample.

    Raises
    ------
    InputError
        When the recordings do not have the same markers or frames.
    """
    original = _align(decoded, original)
    if decoded.labels != original.labels:
        warnings.warn("the marker labels of the two recordings differ; markers are matched by position", stacklevel=2)
    have_orig, have_dec = valid_mask(original.points), valid_mask(decoded.points)
    both = have_orig & have_dec
    distance = np.linalg.norm(decoded.points - original.points, axis=2)
    error = np.where(both, distance, np.nan)
    return Comparison(decoded=decoded, original=original, error=error, lost=have_orig & ~have_dec)


# --------------------------------------------------------------------------- geometry


def decimation_step(n_frames: int, n_markers: int, limit: int = MAX_SAMPLES) -> int:
    """Keep every k-th frame so that at most ``limit`` marker-frames remain (k >= 1, k <= F)."""
    k = math.ceil(n_frames * n_markers / limit) if limit > 0 else n_frames
    return int(min(max(k, 1), max(n_frames, 1)))


def masked_points(points: np.ndarray) -> np.ndarray:
    """A copy of (F, P, 3) ``points`` with NaN for every missing sample (including exact zeros)."""
    out = np.array(points, dtype=np.float64)
    out[~valid_mask(points)] = np.nan
    return out


def bounding_box(*tracks: np.ndarray) -> tuple[np.ndarray, float]:
    """(lower corner (3,), quantisation step in mm) covering the valid samples of all ``tracks``."""
    flat = [t.reshape(-1, XYZ) for t in tracks]
    low = np.fmin.reduce([np.fmin.reduce(t, axis=0) for t in flat], axis=0)  # fmin/fmax skip NaN
    high = np.fmax.reduce([np.fmax.reduce(t, axis=0) for t in flat], axis=0)
    if np.isnan(low).any():
        return np.zeros(XYZ), 1.0
    extent = float((high - low).max())
    return low, (extent / (2 * INT16_HALF) if extent > 0 else 1.0)


def quantise_positions(points: np.ndarray, low: np.ndarray, step: float) -> np.ndarray:
    """int16 codes of (F, P, 3) ``points`` (NaN = missing) on the box ``low`` + step x (code + HALF)."""
    missing = np.isnan(points[..., 0])
    codes = np.rint((np.nan_to_num(points) - low) / step) - INT16_HALF
    codes = np.clip(codes, -INT16_HALF, INT16_HALF).astype("<i2")
    codes[missing] = INT16_MISSING
    return codes


def quantise_errors(error: np.ndarray) -> tuple[np.ndarray, float]:
    """(uint16 codes, step in mm) of (F, P) errors (NaN = no error)."""
    top = _nanmax(error, axis=None)
    step = top / ERR_LEVELS if math.isfinite(top) and top > 0 else 1.0
    codes = np.rint(np.nan_to_num(error, nan=0.0) / step).clip(0, ERR_LEVELS).astype("<u2")
    codes[np.isnan(error)] = ERR_MISSING
    return codes, step


def _frame_extents(points: np.ndarray) -> np.ndarray:
    """(F', 3) per-axis extent of the markers of each frame with at least two present."""
    present = ~np.isnan(points[..., 0])
    high = np.where(present[..., None], points, -np.inf).max(axis=1)
    low = np.where(present[..., None], points, np.inf).min(axis=1)
    return (high - low)[present.sum(axis=1) >= 2]


def guess_up_axis(points: np.ndarray) -> int:
    """The axis (0, 1, 2) along which a frame's markers spread most (the height of a standing subject).

    A guess: the page lets the user change it (``--up`` on the command line).
    """
    extents = _frame_extents(points)
    if len(extents) == 0:
        return XYZ - 1
    return int(np.argmax(np.median(extents, axis=0)))


def is_labelled(label: str) -> bool:
    """Whether ``label`` names an identified marker (not empty, not ``*12`` or ``Unlabeled 1003``)."""
    text = label.strip().lower()
    return bool(text) and not text.startswith(UNLABELLED_PREFIXES)


def rigid_sticks(points: np.ndarray, labels: list[str] | None = None) -> list[tuple[int, int]]:
    """Pairs of labelled markers that move together (see the module docstring for the rule).

    Parameters
    ----------
    points
        (F, P, 3) positions with NaN for missing samples.
    labels
        P labels; markers that are not :func:`is_labelled` get no sticks. All
        markers take part when ``None``.
    """
    n_frames, n_markers, _ = points.shape
    if n_markers < 2 or n_markers > MAX_STICK_MARKERS:
        return []
    rows = np.unique(np.linspace(0, n_frames - 1, min(n_frames, STICK_FRAMES)).astype(int))
    sample = points[rows]
    if labels is not None:
        sample = np.where(np.array([is_labelled(x) for x in labels])[None, :, None], sample, np.nan)
    edges: set[tuple[int, int]] = set()
    for i in range(n_markers):
        reach = _rigid_partner_distance(sample, i)
        for j in np.argsort(reach)[:STICKS_PER_MARKER]:
            if np.isfinite(reach[j]):
                edges.add((min(i, int(j)), max(i, int(j))))
    return sorted(edges)


def _rigid_partner_distance(sample: np.ndarray, i: int) -> np.ndarray:
    """(P,) mean distance from marker ``i`` to each rigid-ish partner; inf for the others (and ``i``)."""
    distance = np.linalg.norm(sample - sample[:, i : i + 1], axis=2)
    present = ~np.isnan(distance)
    count = present.sum(axis=0)
    d = np.where(present, distance, 0.0)
    safe = np.maximum(count, 1)
    mean = d.sum(axis=0) / safe
    std = np.sqrt(np.maximum((d * d).sum(axis=0) / safe - mean * mean, 0.0))
    rigid = (count >= MIN_STICK_COVISIBLE * len(sample)) & (std <= MAX_STICK_STD_MM) & (std <= MAX_STICK_CV * mean)
    rigid[i] = False
    return np.where(rigid & (mean > 0), mean, np.inf)


def _window(values: np.ndarray, step: int, reduce: str) -> np.ndarray:
    """Reduce (F, P) ``values`` over windows of ``step`` frames: 'rms' or 'max' per window (NaN ignored)."""
    n_frames = values.shape[0]
    padded = np.full((math.ceil(n_frames / step) * step, values.shape[1]), np.nan)
    padded[:n_frames] = values
    blocks = padded.reshape(-1, step * values.shape[1])
    return _rms(blocks, axis=1) if reduce == "rms" else _nanmax(blocks, axis=1)


def _nice_ceiling(value: float) -> float:
    """The smallest of 1, 2, 5 x 10^n not below ``value`` (1 for a non-positive value)."""
    if not math.isfinite(value) or value <= 0:
        return 1.0
    exponent = 10.0 ** math.floor(math.log10(value))
    for mantissa in (1.0, 2.0, 5.0, 10.0):
        if value <= mantissa * exponent * (1 + 1e-9):
            return float(f"{mantissa * exponent:.6g}")
    return 10.0 * exponent


# --------------------------------------------------------------------------- the page


def _b64(array: np.ndarray) -> str:
    """Base64 of the bytes of ``array`` (already in the little-endian type the page expects)."""
    return base64.b64encode(np.ascontiguousarray(array).tobytes()).decode("ascii")


def _finite_list(values: np.ndarray, digits: int = 4) -> list[float | None]:
    """JSON-safe list: NaN becomes null."""
    return [round(float(v), digits) if math.isfinite(v) else None for v in values]


def _scene(base: np.ndarray) -> dict:
    """Camera and floor hints of the (F, P, 3) reference positions (NaN = missing)."""
    valid = base[~np.isnan(base[..., 0])]
    if len(valid) == 0:
        return {"up": XYZ - 1, "center": [0.0] * XYZ, "floor": [0.0] * XYZ, "extent": 1.0, "frame_extent": 1.0}
    low, high = valid.min(axis=0), valid.max(axis=0)
    extents = _frame_extents(base)
    frame_extent = float(np.median(extents.max(axis=1))) if len(extents) else float((high - low).max())
    extent = max(float((high - low).max()), 1.0)
    frame_extent = max(frame_extent, 1.0)
    return {
        "up": guess_up_axis(base),
        "center": ((low + high) / 2).tolist(),
        "floor": np.percentile(valid, FLOOR_PERCENTILE, axis=0).tolist(),
        "extent": extent,
        "frame_extent": frame_extent,
    }


def payload(
    motion: Motion,
    comparison: Comparison | None = None,
    *,
    title: str = "",
    files: tuple[str, ...] | list[str] = (),
    up: int | None = None,
    limit: int = MAX_SAMPLES,
) -> dict:
    """The JSON object the page reads.

    Parameters
    ----------
    motion
        The recording to play.
    comparison
        The comparison of the recording to its original, or ``None``; when
        given, its ``decoded`` recording is the one played.
    title, files
        Page title and lines describing the files.
    up
        Up axis 0, 1, 2, or ``None`` to guess it.
    limit
        Most marker-frames per track (see :data:`MAX_SAMPLES`).
    """
    if comparison is not None:
        motion = comparison.decoded
    n_frames, n_markers = motion.n_frames, motion.n_markers
    if n_frames == 0 or n_markers == 0:
        raise InputError(f"nothing to show: {n_frames} frames, {n_markers} markers")
    step = decimation_step(n_frames, n_markers, limit)
    shown = masked_points(motion.points)
    base = masked_points(comparison.original.points) if comparison is not None else shown
    low, qstep = bounding_box(shown[::step], base[::step])
    scene = _scene(base[::step])
    if up is not None:
        scene["up"] = int(up)
    data = {
        "title": title,
        "files": list(files),
        "labels": motion.labels,
        "rate": motion.rate,
        "first_frame": motion.first_frame,
        "source_frames": n_frames,
        "frames": len(range(0, n_frames, step)),
        "markers": n_markers,
        "step": step,
        "limit": limit,
        "missing": float(np.isnan(base[..., 0]).mean()),
        "origin": low.tolist(),
        "scale": qstep,
        "pos": _b64(quantise_positions(shown[::step], low, qstep)),
        "sticks": rigid_sticks(base, motion.labels),
        "follow": scene["extent"] > FOLLOW_RATIO * scene["frame_extent"],
        "grid": _nice_ceiling(GRID_FRACTION * scene["frame_extent"]),
        "radius": max(RADIUS_FRACTION * scene["frame_extent"], MIN_RADIUS_MM),
        **scene,
    }
    if comparison is None:
        data.update(_presence_payload(shown, step))
    else:
        data.update(_comparison_payload(comparison, step))
        data["ref"] = _b64(quantise_positions(base[::step], low, qstep))
    return data


def _presence_payload(shown: np.ndarray, step: int) -> dict:
    """Page data without an original: the curve is the number of markers present in each kept frame."""
    present = (~np.isnan(shown[::step, :, 0])).sum(axis=1).astype("<f4")
    return {"ref": None, "err": None, "curves": [_b64(present)]}


def _comparison_payload(comparison: Comparison, step: int) -> dict:
    """Page data of a comparison: per-sample errors of the kept frames, windowed curves, per-marker RMSE."""
    error = comparison.error
    codes, err_step = quantise_errors(error[::step])
    present = error[~np.isnan(error)]
    colour_max = _nice_ceiling(float(np.percentile(present, COLOUR_PERCENTILE))) if present.size else 1.0
    marker_rmse = comparison.marker_rmse()
    return {
        "err": _b64(codes),
        "err_scale": err_step,
        "colour_max": colour_max,
        "curves": [_b64(_window(error, step, "rms").astype("<f4")), _b64(_window(error, step, "max").astype("<f4"))],
        "rmse": _finite_list([comparison.rmse])[0],
        "max_error": _finite_list([comparison.max_error])[0],
        "lost": int(comparison.lost.sum()),
        "marker_rmse": _finite_list(marker_rmse),
        "worst": [int(p) for p in comparison.worst_markers(WORST_LISTED) if math.isfinite(marker_rmse[p])],
    }


def build_html(motion: Motion, comparison: Comparison | None = None, **options) -> str:
    """The player page of ``motion`` (options as for :func:`payload`)."""
    from .. import __version__

    data = payload(motion, comparison, **options)
    text = json.dumps(data, separators=(",", ":"), allow_nan=False)
    for char, escape in JSON_ESCAPES.items():
        text = text.replace(char, escape)
    page = _template()
    page = page.replace(TITLE_SLOT, html.escape(data["title"])).replace(GENERATOR_SLOT, f"bstcodec {__version__}")
    return page.replace(DATA_SLOT, text)


def _template() -> str:
    """The HTML/JS template shipped as package data."""
    try:
        return resources.files("bstcodec").joinpath("data", TEMPLATE).read_text(encoding="utf-8")
    except OSError as exc:  # a broken installation: the package data file is missing
        raise OutputError(f"the player template bstcodec/data/{TEMPLATE} is missing from the installation") from exc


# --------------------------------------------------------------------------- command


def _describe(path: str, role: str) -> str:
    """One line naming a file and its size (if it is a plain file)."""
    p = Path(path)
    return f"{role}: {p.name} ({p.stat().st_size:,} bytes)" if p.is_file() else f"{role}: {p.name}"


def _ratio(shown: str, original: str) -> list[str]:
    """A line with how many times smaller the shown file is than the original (if both are plain files)."""
    a, b = Path(shown), Path(original)
    if not (a.is_file() and b.is_file()) or a.stat().st_size == 0:
        return []
    return [f"{b.stat().st_size / a.stat().st_size:.1f}x smaller than the original"]


def run(args) -> int:
    """``bstc view INPUT [--compare ORIGINAL] [-o OUT.html] [--up x|y|z] [-f]``."""
    from ..io import safe_files

    output = args.output or (STDIO if args.input == STDIO else str(Path(args.input).with_suffix(HTML_SUFFIX)))
    if output != STDIO and Path(output).resolve() in {Path(p).resolve() for p in (args.input, args.compare) if p}:
        raise UsageError(f"{output}: the output would overwrite an input")
    safe_files.check_output(output, args.force)
    motion = load(args.input)
    files = [_describe(args.input, "shown")]
    comparison = None
    if args.compare:
        comparison = compare(motion, load(args.compare))
        files.append(_describe(args.compare, "original"))
        files += _ratio(args.input, args.compare)
    up = None if getattr(args, "up", None) in (None, "auto") else "xyz".index(args.up)
    page = build_html(motion, comparison, title=Path(args.input).name, files=files, up=up)
    with safe_files.atomic_output(output, args.force, suffix=HTML_SUFFIX) as tmp:
        tmp.write_text(page, encoding="utf-8")
    if args.verbose and not args.quiet:
        _summary(output, len(page.encode()), motion, comparison)
    return EXIT_OK


def _summary(output: str, size: int, motion: Motion, comparison: Comparison | None) -> None:
    step = decimation_step(motion.n_frames, motion.n_markers)
    kept = "every frame" if step == 1 else f"every {step}th frame"
    line = f"{output}: {size:,} bytes, {motion.n_frames} frames x {motion.n_markers} markers ({kept})"
    if comparison is not None:
        line += f", RMSE {comparison.rmse:.3f} mm, max {comparison.max_error:.2f} mm"
    print(line, file=sys.stderr)
