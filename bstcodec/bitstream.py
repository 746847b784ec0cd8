"""Chunk payloads of the ``.bst`` format and the values they carry.

:class:`Coded` holds every number a file stores about the points; ``write``
turns it into chunks and ``read`` back, checking every count against its limit
before anything is allocated. The byte layout is ``spec/bst-format.md``.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import numpy as np
import zstandard

from . import container
from .binary import ByteReader, ByteWriter
from .entropy import FIXED_TABLE, N_TABLES, SymbolReader, SymbolWriter, magnitude_class
from .errors import FormatError, UnsupportedError, UsageError
from .motion import XYZ

FORMAT_MAJOR = 1
FORMAT_MINOR = 0

#: Chunk types (upper case first letter: critical; lower case: ancillary).
LABELS = "LABL"
MODEL = "MODL"
MASK = "MASK"
SHAPE = "SHAP"
COEFFICIENTS = "COEF"
STATS = "stat"

MODEL_BILINEAR = 0
SHAPE_IDENTITY = 0
SHAPE_STORED = 1
#: MODL flag: the coefficient support is the paper's rectangular Ks x Kt block.
FLAG_PAPER = 1

#: Frequency bands of the coefficient tables: band 0 is the DC row; row u > 0 of a
#: segment of length L is in band 1 + magnitude_class((u << BAND_RESOLUTION_BITS) // L).
BAND_RESOLUTION_BITS = 10
N_BANDS = 1 + int(magnitude_class(np.array([(1 << BAND_RESOLUTION_BITS) - 1]))[0]) + 1

#: Table index the table-map deltas start from.
TABLE_MAP_START = FIXED_TABLE

#: Largest marker count (C3D stores it in 16 bits).
MAX_MARKERS = 65535
#: Largest frame count (the HEAD field is u32).
MAX_FRAMES = 2**32 - 1
#: A file may not declare more decoded float32 values than this many per byte it holds.
MAX_EXPANSION = 1 << 16
#: Slack for the expansion bound, so that tiny files of tiny recordings decode.
EXPANSION_ALLOWANCE = 1 << 20
#: Largest quantiser step exponent magnitude (steps are ldexp(step, e)).
MAX_STEP_EXPONENT = 60
#: Labels blob: at most this many bytes per label, and total bound for zstd.
MAX_LABEL_BYTES = 1 << 12
#: Ancillary JSON chunk size limit.
MAX_STATS_BYTES = 1 << 20


@dataclass
class Header:
    """The ``HEAD`` chunk: what the recording is."""

    n_frames: int
    n_markers: int
    rate: float
    first_frame: int = 0
    units: str = "mm"
    mm_per_unit: float = 1.0
    flags: int = 0


@dataclass
class Coded:
    """Every value a ``.bst`` file stores about the points.

    Dequantised values: ``mean = mean_q * mean_step``; basis column k is
    ``basis_q[:, k] * ldexp(basis_step, basis_exp[k])``; segment s has
    coefficients ``coefs[s] * coef_step`` (Kt_s x Ks).
    """

    header: Header
    labels: list[str]
    modelled: np.ndarray
    mask: np.ndarray
    segment_lengths: np.ndarray
    shape_kind: int
    ks: int
    coef_step: float
    table_map: np.ndarray
    mean_step: float
    mean_q: np.ndarray
    basis_step: float
    basis_exp: np.ndarray
    basis_q: np.ndarray
    coefs: list[np.ndarray]
    gains: np.ndarray
    flags: int = 0
    stats: dict = field(default_factory=dict)

    @property
    def n_modelled(self) -> int:
        return len(self.modelled)

    def mean(self) -> np.ndarray:
        return self.mean_q * self.mean_step

    def basis(self) -> np.ndarray:
        """The 3Pm x Ks shape basis (identity for ``SHAPE_IDENTITY``)."""
        if self.shape_kind == SHAPE_IDENTITY:
            return np.eye(XYZ * self.n_modelled)
        steps = np.ldexp(self.basis_step, self.basis_exp.astype(np.int64))
        return self.basis_q * steps[None, :]

    def segment_starts(self) -> np.ndarray:
        return np.concatenate([[0], np.cumsum(self.segment_lengths)[:-1]]).astype(np.int64)


def coef_bands(kt: int, length: int) -> np.ndarray:
    """Band of each coefficient row u < kt of a segment of ``length`` frames."""
    u = np.arange(kt, dtype=np.int64)
    bands = 1 + magnitude_class((u << BAND_RESOLUTION_BITS) // length)
    bands[u == 0] = 0
    return bands


def coef_tables(table_map: np.ndarray, kt: int, length: int, gain: int) -> np.ndarray:
    """Table index of each coefficient (kt x Ks) of a segment."""
    bands = coef_bands(kt, length)
    return np.clip(table_map[:, bands].T + gain, 0, N_TABLES - 1)


# --------------------------------------------------------------------------- writing


def write(coded: Coded, extra_chunks: list[tuple[str, bytes]] | None = None) -> bytes:
    """Serialise ``coded`` (plus already-built chunks) into a complete file."""
    chunks = [
        (container.HEAD, _head_payload(coded.header)),
        (LABELS, _labels_payload(coded.labels)),
        (MODEL, _model_payload(coded)),
        (MASK, _mask_payload(coded.mask)),
        (SHAPE, _shape_payload(coded)),
        (COEFFICIENTS, _coef_payload(coded, 0, len(coded.coefs))),
    ]
    chunks.extend(extra_chunks or [])
    if coded.stats:
        chunks.append((STATS, json.dumps(coded.stats, sort_keys=True, separators=(",", ":")).encode()))
    return container.assemble(chunks)


def _head_payload(h: Header) -> bytes:
    w = ByteWriter()
    w.u16(FORMAT_MAJOR)
    w.u16(FORMAT_MINOR)
    w.u32(h.flags)
    w.u32(h.n_frames)
    w.u32(h.n_markers)
    w.f64(h.rate)
    w.i64(h.first_frame)
    w.f64(h.mm_per_unit)
    w.text(h.units)
    return w.getvalue()


def _labels_payload(labels: list[str]) -> bytes:
    raw = ByteWriter()
    for label in labels:
        raw.text(label)
    blob = raw.getvalue()
    w = ByteWriter()
    w.varint(len(blob))
    w.raw(zstandard.ZstdCompressor(level=19, write_content_size=True).compress(blob))
    return w.getvalue()


def _deltas(values: np.ndarray, start: int) -> np.ndarray:
    return np.diff(np.concatenate([[start], values])).astype(np.int64)


def _model_payload(coded: Coded) -> bytes:
    from .entropy import best_table

    w = ByteWriter()
    w.u8(MODEL_BILINEAR)
    w.u8(coded.flags)
    w.f64(coded.coef_step)
    gaps = _deltas(coded.modelled, -1) - 1
    map_deltas = _deltas(coded.table_map.ravel(), TABLE_MAP_START)
    t_gaps, t_len, t_map = best_table(gaps), best_table(coded.segment_lengths), best_table(map_deltas)
    s = SymbolWriter()
    s.add([coded.n_modelled, coded.ks, len(coded.segment_lengths), t_gaps, t_len, t_map], FIXED_TABLE)
    s.add(gaps, t_gaps)
    s.add(coded.segment_lengths, t_len)
    s.add(map_deltas, t_map)
    w.raw(s.getvalue())
    return w.getvalue()


def mask_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split an (F, Pm) validity mask into per-marker run counts and explicit runs.

    Each marker's runs alternate valid, missing, valid, ... starting with a
    (possibly empty) valid run; the last run of each marker is implied by the
    frame count and not returned.

    Returns
    -------
    counts, valid_runs, gap_runs
    """
    n_frames, n_markers = mask.shape
    if n_markers == 0:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    cols = mask.T.astype(np.int8)
    change = np.zeros((n_markers, n_frames + 1), dtype=bool)
    change[:, 1:-1] = cols[:, 1:] != cols[:, :-1]
    change[:, 0] = True
    change[:, -1] = True
    marker, pos = np.nonzero(change)
    starts_valid = cols[:, 0] == 1
    # A marker starting with a gap gets an empty first valid run.
    extra = np.flatnonzero(~starts_valid)
    marker = np.concatenate([marker, extra])
    pos = np.concatenate([pos, np.zeros(len(extra), dtype=pos.dtype)])
    order = np.lexsort((pos, marker))
    marker, pos = marker[order], pos[order]
    runs = np.diff(pos)
    same = marker[1:] == marker[:-1]
    runs, run_marker = runs[same], marker[:-1][same]
    counts = np.bincount(run_marker, minlength=n_markers)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]])
    index = np.arange(len(runs)) - first[run_marker]
    last = index == counts[run_marker] - 1
    valid = index % 2 == 0
    return counts.astype(np.int64), runs[valid & ~last].astype(np.int64), runs[~valid & ~last].astype(np.int64)


def _mask_payload(mask: np.ndarray) -> bytes:
    from .entropy import best_table

    counts, valid_runs, gap_runs = mask_runs(mask)
    t_count, t_valid, t_gap = best_table(counts - 1), best_table(valid_runs), best_table(gap_runs - 1)
    s = SymbolWriter()
    s.add([t_count, t_valid, t_gap], FIXED_TABLE)
    s.add(counts - 1, t_count)
    s.add(valid_runs, t_valid)
    s.add(gap_runs - 1, t_gap)
    return s.getvalue()


def _shape_payload(coded: Coded) -> bytes:
    from .entropy import best_table

    w = ByteWriter()
    w.u8(coded.shape_kind)
    w.f64(coded.mean_step)
    w.f64(coded.basis_step)
    t_mean = best_table(coded.mean_q)
    s = SymbolWriter()
    s.add([t_mean], FIXED_TABLE)
    s.add(coded.mean_q, t_mean)
    if coded.shape_kind == SHAPE_STORED:
        tables = np.array([best_table(coded.basis_q[:, k]) for k in range(coded.ks)], dtype=np.int64)
        s.add(coded.basis_exp, FIXED_TABLE)
        s.add(tables, FIXED_TABLE)
        s.add(coded.basis_q.T, np.repeat(tables, coded.basis_q.shape[0]))
    w.raw(s.getvalue())
    return w.getvalue()


def _coef_payload(coded: Coded, first: int, stop: int) -> bytes:
    w = ByteWriter()
    w.varint(first)
    w.varint(stop - first)
    for s in range(first, stop):
        q = coded.coefs[s]
        kt = q.shape[0]
        sym = SymbolWriter()
        sym.add([kt, int(coded.gains[s])], FIXED_TABLE)
        sym.add(q, coef_tables(coded.table_map, kt, int(coded.segment_lengths[s]), int(coded.gains[s])))
        block = sym.getvalue()
        w.varint(len(block))
        w.raw(block)
    return w.getvalue()


# --------------------------------------------------------------------------- reading


@dataclass
class ParsedFile:
    """A file split into its chunks, with the points data decoded.

    ``segments`` are the DCT segments whose coefficients were decoded; ``coded.coefs``
    holds ``None`` for the others.
    """

    coded: Coded
    chunks: list[container.Chunk]
    unknown: list[str]
    segments: range


def segment_range(lengths: np.ndarray, frames: slice) -> tuple[range, int, int]:
    """Segments covering ``frames`` (0-based, step 1) and the clipped (start, stop)."""
    n = int(lengths.sum())
    start, stop, step = frames.indices(n)
    if step != 1 or start >= stop:
        raise UsageError(f"frame range {frames.start}:{frames.stop} is empty or outside 0:{n}")
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    first = int(np.searchsorted(starts, start, side="right") - 1)
    last = int(np.searchsorted(starts, stop - 1, side="right") - 1)
    return range(first, last + 1), start, stop


def read(data: bytes, *, frames: slice | None = None) -> ParsedFile:
    """Parse and check a whole file; decode the coefficients of the segments ``frames`` needs."""
    chunks = list(container.iter_chunks(data))
    by_type: dict[str, list[container.Chunk]] = {}
    for chunk in chunks:
        by_type.setdefault(chunk.type, []).append(chunk)
    if chunks[0].type != container.HEAD:
        raise FormatError(f"first chunk is {chunks[0].type}, expected HEAD", offset=chunks[0].offset - 8)
    known = {container.HEAD, LABELS, MODEL, MASK, SHAPE, COEFFICIENTS, STATS, container.END}
    known |= EXTRA_CHUNK_TYPES
    unknown = [c.type for c in chunks if c.type not in known]
    for chunk in chunks:
        if chunk.type not in known and chunk.critical:
            raise FormatError(f"unknown critical chunk {chunk.type}", offset=chunk.offset - 8, chunk=chunk.type)
    for required in (container.HEAD, LABELS, MODEL, MASK, SHAPE):
        if required not in by_type:
            raise FormatError(f"missing {required} chunk")
        if len(by_type[required]) > 1:
            raise FormatError(f"more than one {required} chunk", offset=by_type[required][1].offset - 8)
    header = _read_head(by_type[container.HEAD][0])
    _check_expansion(header, len(data))
    labels = _read_labels(by_type[LABELS][0], header.n_markers)
    model = _read_model(by_type[MODEL][0], header)
    mask = _read_mask(by_type[MASK][0], header.n_frames, len(model["modelled"]))
    shape = _read_shape(by_type[SHAPE][0], model["ks"], len(model["modelled"]))
    n_seg = len(model["lengths"])
    wanted = range(n_seg) if frames is None else segment_range(model["lengths"], frames)[0]
    coefs: list[np.ndarray | None] = [None] * n_seg
    gains = np.zeros(n_seg, dtype=np.int64)
    seen = 0
    for chunk in by_type.get(COEFFICIENTS, []):
        seen = _read_coef(chunk, model, seen, wanted, coefs, gains)
    if seen != n_seg:
        raise FormatError(f"COEF chunks hold {seen} of {n_seg} segments")
    stats = {}
    if STATS in by_type:
        stats = _read_stats(by_type[STATS][-1])
    coded = Coded(
        header=header,
        labels=labels,
        modelled=model["modelled"],
        mask=mask,
        segment_lengths=model["lengths"],
        shape_kind=shape["kind"],
        ks=model["ks"],
        coef_step=model["coef_step"],
        table_map=model["table_map"],
        mean_step=shape["mean_step"],
        mean_q=shape["mean_q"],
        basis_step=shape["basis_step"],
        basis_exp=shape["basis_exp"],
        basis_q=shape["basis_q"],
        coefs=coefs,
        gains=gains,
        flags=model["flags"],
        stats=stats,
    )
    return ParsedFile(coded, chunks, unknown, wanted)


#: Chunk types handled outside this module (analogs, parameters, residuals), registered by them.
EXTRA_CHUNK_TYPES: set[str] = set()


def _reader(chunk: container.Chunk) -> ByteReader:
    return ByteReader(chunk.payload, chunk.offset, chunk.type)


def _read_head(chunk: container.Chunk) -> Header:
    r = _reader(chunk)
    major, minor = r.u16("format major version"), r.u16("format minor version")
    if major != FORMAT_MAJOR:
        raise UnsupportedError(
            f"format version {major}.{minor} is not supported (this decoder reads {FORMAT_MAJOR}.x)"
        )
    flags = r.u32("flags")
    if flags:
        raise r.error(f"unknown HEAD flags {flags:#x}")
    n_frames = r.u32("frame count")
    n_markers = r.u32("marker count")
    if n_frames < 1:
        raise r.error("frame count must be at least 1")
    if n_markers > MAX_MARKERS:
        raise r.error(f"marker count {n_markers} exceeds {MAX_MARKERS}")
    rate = r.finite("frame rate", positive=True)
    first_frame = r.i64("first frame")
    mm = r.finite("millimetres per unit", positive=True)
    units = r.text("units", limit=64)
    r.expect_end("HEAD chunk")
    return Header(n_frames, n_markers, rate, first_frame, units, mm, flags)


def _check_expansion(header: Header, file_size: int) -> None:
    values = header.n_frames * header.n_markers * XYZ
    if values > MAX_EXPANSION * file_size + EXPANSION_ALLOWANCE:
        raise FormatError(
            f"HEAD declares {header.n_frames} frames x {header.n_markers} markers, "
            f"implausible for a {file_size}-byte file"
        )


def _read_labels(chunk: container.Chunk, n_markers: int) -> list[str]:
    r = _reader(chunk)
    limit = n_markers * (MAX_LABEL_BYTES + 2)
    size = r.varint("labels size", limit)
    try:
        blob = zstandard.ZstdDecompressor().decompress(bytes(r.rest()), max_output_size=size)
    except zstandard.ZstdError as exc:
        raise FormatError(f"labels cannot be decompressed: {exc}", offset=chunk.offset, chunk=chunk.type) from exc
    if len(blob) != size:
        raise FormatError("labels size does not match", offset=chunk.offset, chunk=chunk.type)
    lr = ByteReader(blob, chunk.offset, chunk.type)
    labels = [lr.text("label", MAX_LABEL_BYTES) for _ in range(n_markers)]
    lr.expect_end("labels")
    return labels


def _read_model(chunk: container.Chunk, header: Header) -> dict:
    r = _reader(chunk)
    kind = r.u8("model kind")
    if kind != MODEL_BILINEAR:
        raise UnsupportedError(f"model kind {kind} is not supported")
    flags = r.u8("model flags")
    if flags & ~FLAG_PAPER:
        raise r.error(f"unknown model flags {flags:#x}")
    coef_step = r.finite("coefficient step", positive=True)
    s = SymbolReader(r)
    n_modelled, ks, n_seg, t_gaps, t_len, t_map = (int(v) for v in s.read(6, FIXED_TABLE, "model header"))
    if not 0 <= n_modelled <= header.n_markers:
        raise r.error(f"{n_modelled} modelled markers out of {header.n_markers}")
    if not 0 <= ks <= XYZ * n_modelled:
        raise r.error(f"Ks = {ks} out of range for {n_modelled} markers")
    if not 1 <= n_seg <= header.n_frames:
        raise r.error(f"{n_seg} segments for {header.n_frames} frames")
    for t in (t_gaps, t_len, t_map):
        if not 0 <= t < N_TABLES:
            raise r.error("table index out of range")
    gaps = s.read(n_modelled, t_gaps, "modelled markers")
    if (gaps < 0).any():
        raise r.error("modelled marker indices must increase")
    modelled = np.cumsum(gaps + 1) - 1
    if n_modelled and modelled[-1] >= header.n_markers:
        raise r.error("modelled marker index out of range")
    lengths = s.read(n_seg, t_len, "segment lengths")
    if (lengths < 1).any() or int(lengths.sum()) != header.n_frames:
        raise r.error(f"segment lengths must be positive and sum to {header.n_frames}")
    table_map = np.cumsum(s.read(ks * N_BANDS, t_map, "table map")) + TABLE_MAP_START
    if table_map.size and (table_map.min() < 0 or table_map.max() >= N_TABLES):
        raise r.error("table map index out of range")
    s.finish("MODL symbols")
    r.expect_end("MODL chunk")
    return {
        "flags": flags,
        "coef_step": coef_step,
        "modelled": modelled.astype(np.int64),
        "ks": ks,
        "lengths": lengths.astype(np.int64),
        "table_map": table_map.reshape(ks, N_BANDS).astype(np.int64),
    }


def _read_mask(chunk: container.Chunk, n_frames: int, n_modelled: int) -> np.ndarray:
    r = _reader(chunk)
    s = SymbolReader(r)
    t_count, t_valid, t_gap = (int(v) for v in s.read(3, FIXED_TABLE, "mask header"))
    counts = s.read(n_modelled, t_count, "run counts") + 1
    if (counts < 1).any() or (counts > n_frames + 1).any():
        raise r.error("run count out of range")
    last_valid = (counts - 1) % 2 == 0
    n_valid = int(((counts + 1) // 2 - last_valid).sum())
    n_gap = int((counts // 2 - ~last_valid).sum())
    valid_runs = s.read(n_valid, t_valid, "valid runs")
    gap_runs = s.read(n_gap, t_gap, "gap runs") + 1
    s.finish("MASK symbols")
    r.expect_end("MASK chunk")
    return expand_runs(counts, valid_runs, gap_runs, n_frames, r)


def expand_runs(
    counts: np.ndarray, valid_runs: np.ndarray, gap_runs: np.ndarray, n_frames: int, r: ByteReader | None = None
) -> np.ndarray:
    """Rebuild the (F, Pm) mask from :func:`mask_runs` output, checking consistency."""
    n_markers = len(counts)
    total = int(counts.sum())
    run_marker = np.repeat(np.arange(n_markers), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    index = np.arange(total) - first[run_marker]
    last = index == counts[run_marker] - 1
    is_valid = index % 2 == 0
    runs = np.zeros(total, dtype=np.int64)
    if (valid_runs < 0).any() or (gap_runs < 1).any():
        raise (r.error if r else FormatError)("negative or empty mask run")
    runs[is_valid & ~last] = valid_runs
    runs[~is_valid & ~last] = gap_runs
    explicit = np.bincount(run_marker, weights=runs, minlength=n_markers).astype(np.int64)
    implied = n_frames - explicit
    if (implied < 1).any():
        raise (r.error if r else FormatError)("mask runs exceed the frame count")
    runs[last] = implied
    mask = np.repeat(is_valid, runs)
    return mask.reshape(n_markers, n_frames).T.copy()


def _read_shape(chunk: container.Chunk, ks: int, n_modelled: int) -> dict:
    r = _reader(chunk)
    kind = r.u8("shape basis kind")
    if kind not in (SHAPE_IDENTITY, SHAPE_STORED):
        raise UnsupportedError(f"shape basis kind {kind} is not supported")
    d = XYZ * n_modelled
    if kind == SHAPE_IDENTITY and ks != d:
        raise r.error(f"identity shape basis needs Ks = {d}, MODL says {ks}")
    mean_step = r.finite("mean step", positive=True)
    basis_step = r.finite("basis step", positive=True)
    s = SymbolReader(r)
    (t_mean,) = (int(v) for v in s.read(1, FIXED_TABLE, "shape header"))
    if not 0 <= t_mean < N_TABLES:
        raise r.error("table index out of range")
    mean_q = s.read(d, t_mean, "mean shape")
    basis_exp = np.zeros(0, dtype=np.int64)
    basis_q = np.zeros((d, 0), dtype=np.int64)
    if kind == SHAPE_STORED:
        basis_exp = s.read(ks, FIXED_TABLE, "basis step exponents")
        if ks and np.abs(basis_exp).max() > MAX_STEP_EXPONENT:
            raise r.error("basis step exponent out of range")
        tables = s.read(ks, FIXED_TABLE, "basis tables")
        if ks and (tables.min() < 0 or tables.max() >= N_TABLES):
            raise r.error("table index out of range")
        basis_q = s.read(d * ks, np.repeat(tables, d), "basis").reshape(ks, d).T.copy()
    s.finish("SHAP symbols")
    r.expect_end("SHAP chunk")
    return {"kind": kind, "mean_step": mean_step, "basis_step": basis_step, "mean_q": mean_q,
            "basis_exp": basis_exp, "basis_q": basis_q}


def _read_coef(chunk: container.Chunk, model: dict, seen: int, wanted: range, coefs: list, gains: np.ndarray) -> int:
    r = _reader(chunk)
    lengths = model["lengths"]
    first = r.varint("first segment", len(lengths))
    count = r.varint("segment count", len(lengths) - first)
    if first != seen:
        raise r.error(f"COEF chunk starts at segment {first}, expected {seen}")
    for s in range(first, first + count):
        size = r.varint("segment size", r.remaining())
        block = ByteReader(r.take(size, "segment"), r.offset - size, chunk.type)
        if s in wanted:
            coefs[s], gains[s] = _read_segment(block, model, int(lengths[s]))
    r.expect_end("COEF chunk")
    return first + count


def _read_segment(r: ByteReader, model: dict, length: int) -> tuple[np.ndarray, int]:
    ks = model["ks"]
    s = SymbolReader(r)
    kt, gain = (int(v) for v in s.read(2, FIXED_TABLE, "segment header"))
    if not 0 <= kt <= length:
        raise r.error(f"Kt = {kt} out of range for a {length}-frame segment")
    if abs(gain) >= N_TABLES:
        raise r.error("segment gain out of range")
    q = s.read(kt * ks, coef_tables(model["table_map"], kt, length, gain).ravel(), "coefficients")
    s.finish("segment symbols")
    r.expect_end("segment")
    return q.reshape(kt, ks), gain


def _read_stats(chunk: container.Chunk) -> dict:
    if len(chunk.payload) > MAX_STATS_BYTES:
        return {}
    try:
        stats = json.loads(chunk.payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        return {}
    return stats if isinstance(stats, dict) else {}


