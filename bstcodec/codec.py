"""Public encode/decode: Motion ⇄ ``.bst`` bytes."""

from __future__ import annotations

import dataclasses
import functools
import inspect
import math
import warnings

import numpy as np

from . import extras, source
from .coding import entropy
from .coding.channels import same_bits
from .errors import BudgetError, DataLossWarning, FormatError, InputError, UsageError
from .format import bitstream, container, stored, values
from .format.binary import VARINT_LIMIT
from .format.values import Coded, Header
from .model import bilinear, copies, exact, stream
from .model.bilinear import analyse
from .model.budget import PAPER_ALPHA, ModelChoice, Solver
from .motion import Motion, error_3d, valid_mask, worst_sample
from .threads import one_blas_thread
from .units import mm_per_unit, parse_length, parse_size

#: RMSE budget used when neither ``rmse`` nor ``bytes`` is given (mm).
DEFAULT_RMSE_MM = 1.0
MODELS = ("auto", "paper")


def _version() -> str:
    from . import __version__

    return __version__


def _choice(model_name: str | None, alpha, search, ks, kt, segment) -> ModelChoice:
    paper_options = alpha is not None or search or ks is not None or kt is not None
    if model_name is None:
        model_name = "paper" if paper_options else "auto"
    if model_name not in MODELS:
        raise UsageError(f"unknown model {model_name!r} (use {' or '.join(MODELS)})")
    if model_name == "auto" and paper_options:
        raise UsageError(
            "--alpha, --search, --ks and --kt select the paper model; they cannot be used with --model auto"
        )
    if model_name == "paper" and segment is not None:
        raise UsageError("--segment applies to the auto model only (the paper model uses one global DCT)")
    for name, value in (("ks", ks), ("kt", kt), ("segment", segment)):
        if value is not None and (not isinstance(value, (int, np.integer)) or value < 1):
            raise UsageError(f"{name} must be a positive integer, got {value!r}")
    if alpha is not None and not 0 < float(alpha) < 1:
        raise UsageError(f"alpha must be strictly between 0 and 1, got {alpha}")
    if search and (ks is not None or kt is not None):
        raise UsageError("--search chooses Ks and Kt itself; do not give --ks/--kt with it")
    return ModelChoice(
        kind=model_name,
        alpha=PAPER_ALPHA if alpha is None else float(alpha),
        search=bool(search),
        ks=ks,
        kt=kt,
        segment=segment,
    )


def check_motion(motion: Motion) -> None:
    """Refuse recordings the codec cannot represent, with a clear message."""
    pts = motion.points
    if motion.n_frames == 0:
        raise InputError("the recording has no frames")
    if motion.n_frames > values.MAX_FRAMES:
        raise InputError(f"the recording has {motion.n_frames} frames; at most {values.MAX_FRAMES} are supported")
    if motion.n_markers > values.MAX_MARKERS:
        raise InputError(f"the recording has {motion.n_markers} markers; at most {values.MAX_MARKERS} are supported")
    for a, b in stream.block_bounds(motion.n_frames):
        inf = np.isinf(pts[a:b])
        if inf.any():
            f, p, _ = np.argwhere(inf)[0]
            raise InputError(
                f"infinite coordinate at frame {a + f}, marker {p} ({motion.labels[p]!r}); use NaN for missing"
            )
    for label in motion.labels:
        if len(label.encode("utf-8")) > values.MAX_LABEL_BYTES:
            raise InputError(f"label longer than {values.MAX_LABEL_BYTES} bytes: {label[:40]!r}...")
    if motion.extras is not None and not isinstance(motion.extras, extras.Extras):
        raise InputError(
            f"the recording's extras must be a bstcodec.extras.Extras or None, not {type(motion.extras).__name__}"
        )
    mm_per_unit(motion.units)


#: What :func:`encode` reads of its recording.
MOTION_FIELDS = ("points", "labels", "rate", "first_frame", "units", "extras")


def check_options(**options: object) -> tuple[ModelChoice, float | None, int | None, float | None]:
    """Check keyword arguments of :func:`encode` before any data is read (``bstc encode`` does, before
    it reads or writes a file): the model choice and the budgets (RMSE in mm, bytes, maximum error in
    mm). Options not given take :func:`encode`'s defaults.

    Raises :class:`UsageError` for a wrong or conflicting option, TypeError for a name
    :func:`encode` does not take.
    """
    defaults = _encode_defaults()
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise TypeError(f"encode() takes no option {', '.join(unknown)}")
    o = {**defaults, **options}
    rmse, size, max_error, lossless = o["rmse"], o["bytes"], o["max_error"], o["lossless"]
    analogs, analog_error = o["analogs"], o["analog_error"]
    if rmse is not None and size is not None:
        raise UsageError("give either an RMSE or a byte budget, not both")
    if lossless and (rmse is not None or size is not None or max_error is not None):
        raise UsageError("--lossless takes no --rmse, --bytes or --max-error (the error is zero)")
    if max_error is not None and size is not None:
        raise UsageError("--max-error cannot be combined with --bytes")
    if analogs not in ANALOG_OPTIONS:
        raise UsageError(f"analogs must be one of {', '.join(ANALOG_OPTIONS)}, got {analogs!r}")
    if (analogs == "lossy") != (analog_error is not None):
        raise UsageError("--analogs lossy needs --analog-error (and --analog-error needs --analogs lossy)")
    if analog_error is not None and not (np.isfinite(analog_error) and analog_error > 0):
        raise UsageError(f"the analog error bound must be positive and finite, got {analog_error}")
    choice = _choice(o["model"], o["alpha"], o["search"], o["ks"], o["kt"], o["segment"])
    target_rmse = parse_length(rmse) if rmse is not None else None
    target_bytes = parse_size(size) if size is not None else None
    if target_bytes is not None and target_bytes >= VARINT_LIMIT:  # (the file records its budget, a varint)
        raise UsageError(f"a size budget of {size} is more than a .bst can record (below 2**63 bytes)")
    bound = parse_length(max_error) if max_error is not None else None
    return choice, target_rmse, target_bytes, bound


@functools.cache
def _encode_defaults() -> dict[str, object]:
    """:func:`encode`'s keyword-only options and their defaults (its signature is the one list of them)."""
    parameters = inspect.signature(encode).parameters.values()
    return {p.name: p.default for p in parameters if p.kind is inspect.Parameter.KEYWORD_ONLY}


@one_blas_thread
def encode(
    motion: Motion,
    *,
    rmse: float | str | None = None,
    bytes: int | str | None = None,  # noqa: A002 - the public name asked for
    model: str | None = None,
    alpha: float | None = None,
    search: bool = False,
    ks: int | None = None,
    kt: int | None = None,
    segment: int | None = None,
    lossless: bool = False,
    max_error: float | str | None = None,
    analogs: str = "lossless",
    analog_error: float | None = None,
    source_bytes: int | None = None,
    find_copies: bool = True,
    store_source: bool = True,
) -> bytes:
    """Compress ``motion`` into ``.bst`` bytes.

    Parameters
    ----------
    motion
        The recording.
    rmse
        3D RMSE budget over the valid samples, in mm (``2``, ``"2mm"``, ``"0.2cm"``).
        The result is the smallest file meeting it, verified by decoding.
    bytes
        Size budget for the whole file (``20000``, ``"20k"``): the best
        reconstruction that fits. Exclusive with ``rmse``.
    model
        ``"auto"`` (default: segmented DCT, quantiser-chosen coefficients) or
        ``"paper"`` (one global DCT and a rectangular Ks x Kt block).
    alpha, search, ks, kt
        Paper model: the share α of eq. 11 (default 0.2, the 20-80 rule), the
        optimal-α search of §3.3, or a fixed model size.
    segment
        Auto model: force this DCT segment length in frames.
    lossless
        Reconstruct exactly the values the source stored (integers times
        POINT:SCALE, or float32): the model predicts, integer residuals correct.
    max_error
        Largest 3D error of any valid sample (``"5mm"``), alone or with ``rmse``.
    analogs
        ``"lossless"`` (default), ``"lossy"`` (every sample within
        ``analog_error``, in the channel's units) or ``"drop"``.
    source_bytes
        Size of the source file, recorded for ``info``.
    find_copies
        Look for samples that repeat another marker's at a time lag (plus a
        constant) and store them as copies (``COPY``) instead of coding them
        twice; RMSE and byte budgets only, up to STREAM_FRAMES frames.
    store_source
        Lossless, from a C3D: write the source file itself, LZMA2-coded (a stored file, ``FILE``),
        when that is smaller than the model's file (a recording too short for the model to pay).
    """
    if not all(hasattr(motion, name) for name in MOTION_FIELDS):  # (duck-typed: another build's Motion will do)
        raise UsageError(f"encode expects a bstcodec.Motion, not {type(motion).__name__}")
    choice, target_rmse, target_bytes, bound = check_options(
        rmse=rmse, bytes=bytes, model=model, alpha=alpha, search=search, ks=ks, kt=kt, segment=segment,
        lossless=lossless, max_error=max_error, analogs=analogs, analog_error=analog_error,
    )  # fmt: skip
    check_motion(motion)
    if target_rmse is None and target_bytes is None and bound is None and not lossless:
        target_rmse = DEFAULT_RMSE_MM

    header = Header(
        n_frames=motion.n_frames,
        n_markers=motion.n_markers,
        rate=motion.rate,
        first_frame=motion.first_frame,
        units=motion.units,
        mm_per_unit=mm_per_unit(motion.units),
    )
    extra = extra_chunks(motion, analogs, analog_error, exact_words=lossless)
    stats = _stats(choice, target_rmse, target_bytes, source_bytes)
    long = motion.n_frames > stream.STREAM_FRAMES
    if long:  # block by block, in bounded memory
        if lossless or bound is not None or target_bytes is not None:
            raise UsageError(f"above {stream.STREAM_FRAMES} frames only --rmse budgets are available")
        coded = stream.encode_blocks(motion, target_rmse, header, choice)
        valid = None
    elif lossless or bound is not None:
        valid = valid_mask(motion.points)
        solver = Solver(analyse(motion.points), header, motion.labels, choice)
        coded, extra = _exact_encoding(motion, solver, valid, header, extra, target_rmse, bound)
    else:
        find_copies = find_copies and source.LAYOUT not in {t for t, _ in extra}  # (a copy fills a missing sample)
        coded, extra, valid = _rounded_lossy_encoding(
            motion, header, choice, extra, stats, (target_rmse, target_bytes), find_copies
        )
    data = bitstream.write(coded, extra)
    if long:
        achieved, worst = stream.measure(motion.points, data)
        if achieved > target_rmse:
            raise BudgetError(f"internal check failed: achieved RMSE {achieved:.6g} mm exceeds {target_rmse:g} mm")
    else:
        decoded = _decode_own(data, coded)
        achieved, worst = error_3d(motion.points, decoded.points, valid)
        _check(motion, decoded, valid, achieved, worst, target_rmse, bound, lossless)
        where = worst_sample(motion.points, decoded.points, valid) if worst > 0 else None
        if where is not None:
            stats.worst_marker, stats.worst_frame, stats.worst_spike = where.marker, where.frame, where.spike
    stats.rmse_mm, stats.max_error_mm = achieved, worst
    coded.stats = stats
    out = bitstream.write(coded, extra)
    if target_bytes is not None and len(out) > target_bytes:
        out = data
    if source.LAYOUT in {t for t, _ in extra}:
        problem = source.check(motion, decode(out), lossless)
        if problem is not None:  # (flac --verify's promise: never a file that does not give its source back)
            warnings.warn(f"C3D layout not kept: {problem}", DataLossWarning, stacklevel=2)
            plain = Motion(**{name: getattr(motion, name) for name in MOTION_FIELDS})
            plain.extras = motion.extras.copy()
            plain.extras.layout = None
            return encode(plain, rmse=rmse, bytes=bytes, model=model, alpha=alpha, search=search, ks=ks, kt=kt,
                          segment=segment, lossless=lossless, max_error=max_error, analogs=analogs,
                          analog_error=analog_error, source_bytes=source_bytes, find_copies=find_copies,
                          store_source=store_source)  # fmt: skip
        if lossless and store_source:
            out = source.smaller_stored(out, header, motion.extras.layout)
    return out


#: A lossy C3D layout writes the points on the source's lattice (or in float32): when that rounding
#: pushes the RMSE over the budget, the model is solved again (at most this many times) for the
#: budget scaled by target / achieved and COPY_RESOLVE_MARGIN.
ROUNDING_RESOLVES = 3


def _rounded_lossy_encoding(motion, header, choice, extra, stats, budgets, find_copies):
    """:func:`_lossy_encoding`, its RMSE budget met after the decoder's rounding to the C3D lattice."""
    target_rmse, target_bytes = budgets
    solve_rmse = target_rmse
    for attempt in range(ROUNDING_RESOLVES + 1):
        coded, chunks, valid = _lossy_encoding(
            motion, header, choice, extra, stats, (solve_rmse, target_bytes), find_copies
        )
        if target_rmse is None or source.LAYOUT not in {t for t, _ in chunks}:
            return coded, chunks, valid
        achieved, _ = error_3d(motion.points, _decode_own(bitstream.write(coded, chunks), coded).points, valid)
        if achieved <= target_rmse or attempt == ROUNDING_RESOLVES:
            return coded, chunks, valid
        solve_rmse *= target_rmse / achieved * COPY_RESOLVE_MARGIN
    return coded, chunks, valid


#: With copies, the chosen plan is solved again (at most this many times) with the model's own
#: error scaled by target / achieved and this margin, when the copies' errors push the whole file
#: over the target; if that fails, the recording is coded without copies.
COPY_RESOLVES = 3
COPY_RESOLVE_MARGIN = 0.999


def _lossy_encoding(motion, header, choice, extra, stats, budgets, find_copies):
    """(coded, chunks, valid) under an RMSE or byte budget, repeated samples stored as copies."""
    target_rmse, target_bytes = budgets
    valid = valid_mask(motion.points)
    found = copies.find(motion.points) if find_copies else None
    solver = Solver(analyse(copies.without(motion.points, found)), header, motion.labels, choice)
    chunks = extra if found is None else [(copies.COPY, copies.payload(found)), *extra]
    if target_bytes is not None:
        # (the stat chunk as large as it can be: its worst sample is not known yet)
        largest = dataclasses.replace(stats, worst_marker=motion.n_markers - 1, worst_frame=motion.n_frames - 1)
        stat = len(container.frame(values.STATS, bitstream.stats_payload(largest)))
        reserve = sum(len(container.frame(t, p)) for t, p in chunks)
        try:
            return solver.solve_bytes(target_bytes, overhead=reserve + stat).coded, chunks, valid
        except BudgetError:  # the ancillary stat chunk goes (encode leaves it out when it does not fit)
            return solver.solve_bytes(target_bytes, overhead=reserve).coded, chunks, valid
    result = solver.solve_rmse(target_rmse)
    if found is None:
        return result.coded, chunks, valid
    for attempt in range(COPY_RESOLVES + 1):
        decoded = _decode_own(bitstream.write(result.coded, chunks), result.coded)
        achieved, _ = error_3d(motion.points, decoded.points, valid)
        if achieved <= target_rmse:
            return result.coded, chunks, valid
        if attempt < COPY_RESOLVES:  # tighter than the model's own error now, so that the solution must change
            model_rmse = math.sqrt(result.sq_error / max(solver.analysis.n_valid, 1))
            result = solver.resolve(result, model_rmse * target_rmse / achieved * COPY_RESOLVE_MARGIN)
    return _lossy_encoding(motion, header, choice, extra, stats, budgets, find_copies=False)


#: RMSE of the lossy layer under --lossless, in quanta of the source (the integer
#: step, or the float32 spacing at the median coordinate); the smallest file wins.
LOSSLESS_LATTICE_QUANTA = (1.0, 2.0, 4.0, 8.0)
LOSSLESS_FLOAT32_QUANTA = (64.0, 512.0, 4096.0, 32768.0)
#: RMSE of the lossy layer under --max-error alone, as fractions of the bound.
MAX_ERROR_LAYER_SHARES = (0.12, 0.2, 0.3, 0.45)
#: A lossless layer finer than the coder resolves (coordinates that spread over many decades) is
#: built at this multiple of the finest RMSE it resolves instead; EXAC's escapes take the residuals.
LOSSLESS_FLOOR_MARGIN = 2.0
#: When no layer of the lossless list is reached (one frame of coordinates so large that the mean's
#: float32 step alone misses the finest one), the layer is built at this multiple of the points' RMS
#: distance from the origin, which coding nothing at all would reach: lossless never refuses.
LOSSLESS_FALLBACK_FACTOR = 2.0


def _exact_encoding(motion, solver, valid, header, extra, target_rmse, bound):
    """Lossy layer plus an EXAC chunk; the RMSE of the layer minimising the total is searched."""
    factor = header.mm_per_unit
    if bound is None:
        scale = None
        ex = motion.extras
        if isinstance(ex, extras.Extras):
            value = np.asarray(ex.parameter("POINT", "SCALE", [0.0]), dtype=np.float64)
            scale = float(value[0]) if value.size else None
        kind, q = exact.source_storage(motion.points, valid, factor, scale)
        if kind in exact.LATTICE_KINDS:
            layers = [q * factor * n for n in LOSSLESS_LATTICE_QUANTA]
        else:
            layers = [_float32_spacing(motion.points[valid] / factor) * factor * n for n in LOSSLESS_FLOAT32_QUANTA]
        floor = solver.min_rmse * LOSSLESS_FLOOR_MARGIN
        layers = sorted({max(rmse, floor) for rmse in layers})
    else:
        layers = [target_rmse] if target_rmse is not None else [bound * f for f in MAX_ERROR_LAYER_SHARES]

    def layered(coded: Coded) -> tuple[int, Coded, list]:
        """The file of ``coded`` with its EXAC chunk: (size, coded, chunks)."""
        decoded = _decode_own(bitstream.write(coded, extra), coded).points
        if bound is None:
            payload = exact.lossless_payload(motion.points, decoded, valid, factor, kind, q)
        else:
            payload = exact.max_error_payload(motion.points, decoded, valid, bound)
        chunks = extra + [(exact.EXACT, payload)]
        return len(bitstream.write(coded, chunks)), coded, chunks

    best, kept, refusal = None, None, None
    for rmse in layers:  # the layers of the dead-zone quantiser; the one kept is then polished
        try:
            result = solver.solve_rmse(rmse, polish=False)
        except BudgetError as exc:
            refusal = exc
            continue
        tried = layered(result.coded)
        if best is None or tried[0] < best[0]:
            best, kept = tried, (result, rmse)
    if best is None and bound is None and valid.any():
        norms = np.sqrt(np.mean(np.sum(motion.points[valid] ** 2, axis=-1)))
        rmse = LOSSLESS_FALLBACK_FACTOR * float(norms) + 1.0
        try:
            result = solver.solve_rmse(rmse, polish=False)
            best, kept = layered(result.coded), (result, rmse)
        except BudgetError as exc:
            refusal = exc
    if best is None:
        raise BudgetError(f"no lossy layer could be built for the exact encoding: {refusal}")
    polished = solver.polish(*kept)
    if polished is not kept[0]:
        best = min(best, layered(polished.coded), key=lambda found: found[0])
    return best[1], best[2]


def _float32_spacing(coords: np.ndarray) -> float:
    """Spacing of float32 values at the median coordinate magnitude (mm)."""
    typical = float(np.median(np.abs(coords))) if coords.size else 1.0
    value = np.float32(min(max(typical, 1e-3), float(np.finfo(np.float32).max)))
    return float(value - np.nextafter(value, np.float32(0)))  # (the spacing below: finite at float32's largest)


def _check(motion, decoded, valid, achieved, worst, target_rmse, bound, lossless) -> None:
    """The encoder's promise, verified on its own decoded output."""
    if target_rmse is not None and achieved > target_rmse:
        raise BudgetError(f"internal check failed: achieved RMSE {achieved:.6g} mm exceeds {target_rmse:g} mm")
    if bound is not None and worst > bound:
        raise BudgetError(f"internal check failed: max error {worst:.6g} mm exceeds {bound:g} mm")
    if lossless and not same_bits(decoded.points[valid], motion.points[valid]):
        raise BudgetError("internal check failed: the lossless reconstruction is not exact")


ANALOG_OPTIONS = ("lossless", "lossy", "drop")


def extra_chunks(
    motion: Motion, analogs: str, analog_error: float | None, exact_words: bool = False
) -> list[tuple[str, bytes]]:
    """PARM, ANLG, PMET, evnt and CLAY chunks of ``motion.extras`` (what a C3D holds besides points), for
    options :func:`check_options` has checked. ``exact_words``: the points are coded losslessly, and
    CLAY keeps every word of the source (see :mod:`bstcodec.source`)."""
    ex = motion.extras
    if ex is None:
        return []
    extras.check(ex, motion.n_frames, motion.n_markers)
    if ex.residuals is not None and (np.asarray(ex.residuals)[valid_mask(motion.points)] < 0).any():
        raise InputError("point residuals are negative (missing) for samples whose coordinates are valid")
    chunks = []
    if ex.parameters:
        try:
            chunks.append((extras.PARAMETERS, extras.parameters_payload(ex.parameters)))
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise InputError(f"malformed C3D parameters in the recording's extras: {exc!r}") from exc
    if ex.analogs is not None and ex.analogs.size and analogs != "drop":
        if ex.analogs.shape[1] % motion.n_frames:
            raise InputError(f"{ex.analogs.shape[1]} analog samples are not a whole number per frame")
        coded = ex.copy()
        coded.analog_error = analog_error
        try:
            chunks.append((extras.ANALOGS, extras.analogs_payload(coded)))
        except ValueError as exc:
            raise UsageError(str(exc)) from exc
    if ex.residuals is not None or ex.camera_masks is not None:
        chunks.append((extras.POINT_META, extras.point_meta_payload(ex)))
    if ex.events is not None and not ex.events.empty():
        chunks.append((extras.HEADER_EVENTS, extras.events_payload(ex.events)))
    return source.with_layout(motion, chunks, analogs, exact_words)


def _stats(choice: ModelChoice, rmse: float | None, size: int | None, source_bytes: int | None) -> values.Stats:
    rule = ""
    if choice.kind == "paper":
        rule = "search" if choice.search else ("fixed" if choice.ks or choice.kt else "alpha")
    return values.Stats(
        model=choice.kind,
        rule=rule,
        alpha=choice.alpha if rule == "alpha" else 0.0,
        target_rmse_mm=rmse or 0.0,
        target_bytes=size or 0,
        source_bytes=int(source_bytes or 0),
        encoder=f"bstcodec {_version()}",
    )


@one_blas_thread
def decode(data: bytes, *, frames: slice | None = None) -> Motion:
    """Decode ``.bst`` bytes into a :class:`Motion`.

    Parameters
    ----------
    data
        The whole file.
    frames
        Optional frame range (``slice(start, stop)``, 0-based within the
        recording); only the DCT segments it touches are decoded. The result's
        ``first_frame`` is shifted by ``start``.
    """
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise UsageError("decode expects bytes")
    return _decode(bytes(data), frames)


def _decode_own(data: bytes, coded: Coded) -> Motion:
    """:func:`decode` of the bytes an encoder wrote from ``coded``.

    When the file parses to the same values as ``coded``, the points are synthesised from
    ``coded``, whose reconstruction the encoder has already computed (``Coded.synthesis``):
    the same computation on the same values.
    """
    return _decode(data, None, coded)


def _decode(data: bytes, frames: slice | None, own: Coded | None = None) -> Motion:
    if stored.is_stored(data):
        return source.read_stored(data, frames)
    # Hostile steps overflow to inf/NaN, which the finiteness checks refuse: no warnings on the way.
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"), entropy.symbol_budget(len(data)):
        return _decode_parsed(data, frames, own)


def _decode_parsed(data: bytes, frames: slice | None, own: Coded | None) -> Motion:
    parsed = bitstream.read(data, frames=frames)
    types = {c.type for c in parsed.chunks}
    if copies.COPY in types and exact.EXACT in types:
        raise FormatError("a file cannot hold both COPY and EXAC")
    source.check_chunks(parsed.chunks)
    if frames is not None and types & {copies.COPY, exact.EXACT}:  # they index the whole recording: decode it all
        parsed = bitstream.read(bytes(data))
    coded = parsed.coded
    if own is not None and own.synthesis is not None and values.same_values(coded, own):
        coded = own
    repeated = copies.of_file(parsed)
    points = bilinear.synthesize(coded, parsed.segments)
    if repeated is not None:
        points = repeated.apply(points)  # (refuses samples it would fill with non-finite values)
    if exact.EXACT in types:
        exactness = next(c for c in parsed.chunks if c.type == exact.EXACT)
        valid_all = np.zeros(points.shape[:2], dtype=bool)
        valid_all[:, coded.modelled] = coded.mask
        h = coded.header
        points = exact.apply(exactness.payload, exactness.offset, points, valid_all, h.mm_per_unit, h.format_major)
    f0 = int(coded.segment_starts()[parsed.segments.start])
    start, stop = 0, coded.header.n_frames
    if frames is not None:
        _, start, stop = bitstream.segment_range(coded.segment_lengths, frames)
        points = points[start - f0 : stop - f0]
    ex = _read_extras(parsed, start, stop, len(data))
    layout = next((c for c in parsed.chunks if c.type == source.LAYOUT), None)
    if layout is not None:
        points, ex = source.read(layout, points, ex, coded.header.mm_per_unit, whole=frames is None)
    motion = Motion(
        points=points,
        labels=coded.labels,
        rate=coded.header.rate,
        first_frame=coded.header.first_frame + start,
        units=coded.header.units,
        extras=ex,
    )
    if layout is not None and ex.layout is not None:
        source.belongs_to(ex.layout, motion)
    return motion


def _read_extras(parsed: bitstream.ParsedFile, start: int, stop: int, file_size: int) -> extras.Extras | None:
    """The PARM/ANLG/PMET/evnt chunks of a file, cut to frames [start, stop) (events are kept whole)."""
    h = parsed.coded.header
    found = {c.type: c for c in parsed.chunks if c.type in extras.CHUNK_TYPES}
    if not found:
        return None
    ex = extras.Extras()
    if extras.PARAMETERS in found:
        c = found[extras.PARAMETERS]
        ex.parameters = extras.read_parameters(c.payload, c.offset)
    if extras.ANALOGS in found:
        c = found[extras.ANALOGS]
        data = extras.read_analogs(c.payload, c.offset, file_size, h.format_major)
        if data.shape[1] % h.n_frames:
            raise FormatError("analog samples are not a whole number per frame", offset=c.offset, chunk=c.type)
        per_frame = data.shape[1] // h.n_frames
        ex.analogs = data[:, start * per_frame : stop * per_frame]
    if extras.POINT_META in found:
        c = found[extras.POINT_META]
        major = h.format_major
        residuals, cameras = extras.read_point_meta(c.payload, c.offset, h.n_frames, h.n_markers, file_size, major)
        if residuals is not None:
            valid = np.zeros((h.n_frames, h.n_markers), dtype=bool)
            valid[:, parsed.coded.modelled] = parsed.coded.mask
            if (residuals[valid] < 0).any():
                raise FormatError("PMET residuals mark valid samples missing", offset=c.offset, chunk=c.type)
        ex.residuals = None if residuals is None else residuals[start:stop]
        ex.camera_masks = None if cameras is None else cameras[start:stop]
    if extras.HEADER_EVENTS in found:
        c = found[extras.HEADER_EVENTS]
        ex.events = extras.read_events(c.payload, c.offset)
    return ex


def error_of(original: Motion, decoded: Motion) -> tuple[float, float]:
    """(3D RMSE, max error) in mm of ``decoded`` against ``original`` on its valid samples."""
    mask = valid_mask(original.points)
    return error_3d(original.points, decoded.points, mask)
