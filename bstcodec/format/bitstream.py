"""The points' chunks of a ``.bst`` file, written and read.

:class:`~bstcodec.format.values.Coded` holds every number a file stores about the points;
:func:`write` turns it into chunks and :func:`read` back, checking every count against its
limit before anything is allocated (``spec/bst-format.md`` §4-§11). The coefficients' chunk is
:mod:`.coefficients`. About 700 lines, kept in one module on purpose: each chunk's writer beside its
reader (HEAD, LABL, MODL, MASK, SHAP, stat), sharing the header's limits and the readers' checks.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import TypeVar

import numpy as np

from ..coding.entropy import FIXED_TABLE, N_TABLES, SymbolReader, SymbolWriter, best_table, best_tables, symbol_budget
from ..coding.tablemodel import N_BANDS, P_START, TableModel
from ..errors import FormatError, UsageError
from ..model import runs
from ..motion import XYZ
from . import container, labels
from .binary import ByteReader, ByteWriter
from .coefficients import coef_payload, coefficients_beside, gain_table, read_coef_chunks, run_cells
from .values import (
    AXIS_STRIDE,
    BACKGROUND_SEGMENT_BYTES,
    BASIS_WORK_ALLOWANCE,
    BASIS_WORK_PER_BYTE,
    COEFFICIENTS,
    COMPACT_MAJOR,
    COPY,
    EXPANSION_ALLOWANCE,
    FLAG_AXIS_LEVELS,
    FLAG_PAPER,
    FLAG_RUNS,
    FORMAT_MAJOR,
    FORMAT_MINOR,
    GROUPED_KINDS,
    HEAD_F32_RATE,
    HEAD_FIRST_LIMIT,
    HEAD_FLAGS,
    HEAD_INTEGER_LIMIT,
    HEAD_INTEGER_RATE,
    HEAD_INTEGER_SCALE,
    HEAD_UNIT_MASK,
    HEAD_UNIT_SHIFT,
    HEAD_UNITS,
    HEAD_VARINT_FIRST,
    LABELS,
    LAYOUT_MAJOR,
    LETTER_MAJOR,
    MASK,
    MAX_EXPANSION,
    MAX_FRAMES,
    MAX_MARKERS,
    MAX_STEP_EXPONENT,
    MAX_UNITS_BYTES,
    MODEL,
    MODEL_BILINEAR,
    READABLE_MAJORS,
    SEGMENTS_PER_CHUNK,
    SHAPE,
    SHAPE_IDENTITY,
    SHAPE_SHARED,
    SHAPE_STORED,
    SHARED_MAJOR,
    SMALL_MAJOR,
    STATS,
    STATS_MODELS,
    STATS_RULES,
    Coded,
    Header,
    Segment,
    Shape,
    Stats,
    whole_words,
)

T = TypeVar("T")
_STATS_FLOAT, _STATS_FLOATS = struct.Struct("<f"), struct.Struct("<fff")
#: The rule whose alpha ``stat`` stores (7.0; every rule's before).
STATS_ALPHA_RULE = "alpha"

# =========================================================================== writing


def write(coded: Coded, extra_chunks: list[tuple[str, bytes]] | None = None) -> bytes:
    """Serialise ``coded`` (plus already-built chunks) into a complete file."""
    chunks = list(core_chunks(coded))
    chunks.extend(extra_chunks or [])
    if coded.stats is not None:
        chunks.append((STATS, stats_payload(coded.stats)))
    return container.assemble(chunks)


def core_chunks(coded: Coded) -> list[tuple[str, bytes]]:
    """The (type, payload) of HEAD, LABL, MODL, MASK, SHAP and COEF, built once per ``coded``.

    An encoder measures a candidate's size and writes the winner several times
    (with and without ``stat``); the points' chunks do not change in between.
    """
    if coded.chunk_cache is not None:
        return coded.chunk_cache
    shared = {} if coded.shared_chunks is None else coded.shared_chunks
    if LABELS not in shared:
        shared[LABELS] = labels.payload(coded.labels)
    if MASK not in shared:
        shared[MASK] = _mask_payload(coded.mask)
    chunks = [
        (container.HEAD, head_payload(coded.header)),
        (LABELS, shared[LABELS]),
        (MODEL, _model_payload(coded)),
        (MASK, shared[MASK]),
        (SHAPE, shape_payload(coded)),
    ]
    if coded.coef_payloads is not None:
        chunks.extend((COEFFICIENTS, payload) for payload in coded.coef_payloads)
    else:
        t_gain = gain_table(coded)
        cells = run_cells(coded.runs_layout()) if coded.flags & FLAG_RUNS else None
        for first in range(0, len(coded.segments), SEGMENTS_PER_CHUNK):
            stop = min(first + SEGMENTS_PER_CHUNK, len(coded.segments))
            held = None if cells is None else cells[first:stop]
            chunks.append((COEFFICIENTS, coef_payload(coded.tables, t_gain, first, coded.segments[first:stop], held)))
    coded.chunk_cache = chunks
    return chunks


def head_payload(h: Header) -> bytes:
    """HEAD (§4) of ``h``, in this encoder's format version."""
    integer_rate, integer_scale = head_integer(h.rate), head_integer(h.mm_per_unit)
    single_rate = not integer_rate and float(np.float32(h.rate)) == h.rate
    varint_first = abs(h.first_frame) < HEAD_FIRST_LIMIT
    w = ByteWriter()
    w.u8(FORMAT_MAJOR)
    w.u8(FORMAT_MINOR)
    w.varint(h.n_frames)
    w.varint(h.n_markers)
    flags = integer_rate * HEAD_INTEGER_RATE | integer_scale * HEAD_INTEGER_SCALE | varint_first * HEAD_VARINT_FIRST
    unit = next((code for code, named in HEAD_UNITS.items() if named == (h.units, h.mm_per_unit)), 0)
    if unit:
        flags &= ~HEAD_INTEGER_SCALE
    w.u8(flags | single_rate * HEAD_F32_RATE | unit << HEAD_UNIT_SHIFT)
    if integer_rate:
        w.varint(int(h.rate))
    else:
        w.f32(h.rate) if single_rate else w.f64(h.rate)
    w.varint(zigzag(h.first_frame)) if varint_first else w.i64(h.first_frame)
    if not unit:
        w.varint(int(h.mm_per_unit)) if integer_scale else w.f64(h.mm_per_unit)
        w.text(h.units)
    return w.getvalue()


def head_integer(x: float) -> bool:
    """Whether HEAD stores ``x`` as a varint: a whole number in 1 .. HEAD_INTEGER_LIMIT - 1."""
    return 1 <= x < HEAD_INTEGER_LIMIT and x == int(x)


def zigzag(n: int) -> int:
    """0, -1, 1, -2, ... as 0, 1, 2, 3, ..."""
    return 2 * n if n >= 0 else -2 * n - 1


def unzigzag(z: int) -> int:
    """Inverse of :func:`zigzag`."""
    return z // 2 if z % 2 == 0 else -(z + 1) // 2


def _deltas(values: np.ndarray, start: int) -> np.ndarray:
    return np.diff(np.concatenate([[start], np.asarray(values, dtype=np.int64)])).astype(np.int64)


def _p_deltas(p: np.ndarray, stride: int = 1) -> np.ndarray:
    """P predicted from the row ``stride`` above (the first rows from P_START)."""
    prev = np.vstack([np.full((min(stride, len(p)), p.shape[1]), P_START), p[:-stride]])[: len(p)]
    return (p - prev).ravel()


def _p_sums(deltas: np.ndarray, stride: int) -> np.ndarray:
    """Inverse of :func:`_p_deltas`: ``deltas`` (Ks x NP) summed down every ``stride``-th row."""
    p = np.empty_like(deltas)
    for first in range(min(stride, len(deltas))):
        p[first::stride] = np.cumsum(deltas[first::stride], axis=0) + P_START
    return p


def _model_payload(coded: Coded) -> bytes:
    """MODL (§6), its component levels predicted from the row above or (FLAG_AXIS_LEVELS) from the
    same axis of the previous marker, whichever is shorter."""
    return min((model_payload(coded, axis) for axis in (False, True)), key=len)


def model_payload(coded: Coded, axis: bool) -> bytes:
    """MODL (§6) with its component levels predicted from the row above, or with ``axis`` from the
    same axis of the previous marker (FLAG_AXIS_LEVELS)."""
    tm = coded.tables
    w = ByteWriter()
    w.u8(MODEL_BILINEAR)
    w.u8(coded.flags | (FLAG_AXIS_LEVELS if axis else 0))
    w.f32(coded.coef_step)
    gaps = _deltas(coded.modelled, -1) - 1
    lengths = coded.segment_lengths
    p_d, b_d = _p_deltas(tm.p, AXIS_STRIDE if axis else 1), _deltas(tm.b, 0)
    t = [best_table(x) for x in (gaps, lengths, p_d, b_d)] + [gain_table(coded)]
    s = SymbolWriter()
    s.add([coded.n_modelled, coded.ks, len(lengths), tm.n_p, tm.n_g, *t], FIXED_TABLE)
    s.add(gaps, t[0])
    s.add(lengths, t[1])
    s.add(p_d, t[2])
    s.add(b_d, t[3])
    w.raw(s.getvalue())
    return w.getvalue()


#: Markers whose mask runs are extracted at a time (bounds the temporary arrays).
MASK_MARKER_BATCH = 8


def mask_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Split an (F, Pm) validity mask into per-marker run counts and explicit runs.

    Each marker's runs alternate valid, missing, valid, ... starting with a
    (possibly empty) valid run; the last run of each marker is implied by the
    frame count and not returned.

    Returns
    -------
    counts, valid_runs, gap_runs
    """
    parts = [_mask_runs(mask[:, a : a + MASK_MARKER_BATCH]) for a in range(0, mask.shape[1], MASK_MARKER_BATCH)]
    if not parts:
        empty = np.zeros(0, dtype=np.int64)
        return empty, empty, empty
    return tuple(np.concatenate([p[i] for p in parts]) for i in range(3))


def _mask_runs(mask: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n_frames, n_markers = mask.shape
    cols = mask.T.astype(np.int8)
    change = np.zeros((n_markers, n_frames + 1), dtype=bool)
    change[:, 1:-1] = cols[:, 1:] != cols[:, :-1]
    change[:, 0] = True
    change[:, -1] = True
    marker, pos = np.nonzero(change)
    extra = np.flatnonzero(cols[:, 0] == 0)  # a marker starting with a gap gets an empty valid run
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
    """MASK (§7): empty when every sample is valid (8.0), else :func:`mask_symbols`."""
    return b"" if mask.all() else mask_symbols(mask)


def mask_symbols(mask: np.ndarray) -> bytes:
    """The symbol block of MASK (§7): the runs of each marker."""
    counts, valid_runs, gap_runs = mask_runs(mask)
    t_count, t_valid, t_gap = best_table(counts - 1), best_table(valid_runs), best_table(gap_runs - 1)
    s = SymbolWriter()
    s.add([t_count, t_valid, t_gap], FIXED_TABLE)
    s.add(counts - 1, t_count)
    s.add(valid_runs, t_valid)
    s.add(gap_runs - 1, t_gap)
    return s.getvalue()


def shape_payload(coded: Coded) -> bytes:
    sh = coded.shape
    w = ByteWriter()
    w.u8(sh.kind)
    w.f32(sh.mean_step)
    if sh.kind != SHAPE_IDENTITY:
        w.f32(sh.basis_step)
    stored = mean_differences(sh.mean_q)
    t_mean = best_table(stored)
    s = SymbolWriter()
    s.add([t_mean], FIXED_TABLE)
    s.add(stored, t_mean)
    if sh.kind in GROUPED_KINDS:
        s.add([len(sh.group_markers)], FIXED_TABLE)
        s.add(sh.group_markers, FIXED_TABLE)
        s.add(sh.group_ks, FIXED_TABLE)
    if sh.kind == SHAPE_SHARED:
        s.add(sh.group_source, FIXED_TABLE)
    if sh.kind in (SHAPE_STORED, *GROUPED_KINDS):
        sizes = [len(q) for q in sh.basis_q]
        values = np.concatenate(sh.basis_q) if sh.basis_q else np.zeros(0, dtype=np.int64)
        column = np.repeat(np.arange(len(sizes)), sizes)
        tables = best_tables(values, column, len(sizes))[0]  # the cheapest table of each column
        basis_heads(s, np.asarray(sh.basis_exp, dtype=np.int64), tables)
        s.add(values, tables[column])
    w.raw(s.getvalue())
    return w.getvalue()


def basis_heads(s: SymbolWriter, exps: np.ndarray, tables: np.ndarray) -> None:
    """SHAP's basis step exponents and tables (§8, 8.0): the exponents' deltas, and the deltas of each
    column's scale ``table + BASIS_SCALE_PER_EXPONENT * exponent`` (the log scale of its entries, which
    the columns of unit vectors share), each after its best table."""
    exps_d = _deltas(exps, 0)
    scale_d = _deltas(tables + BASIS_SCALE_PER_EXPONENT * exps, 0)
    heads = [best_table(exps_d), best_table(scale_d)]
    s.add(heads, FIXED_TABLE)
    s.add(exps_d, heads[0])
    s.add(scale_d, heads[1])


def _read_basis_heads(r: ByteReader, s: SymbolReader, ks: int, major: int) -> tuple[np.ndarray, np.ndarray]:
    """The basis step exponents and tables of SHAP (§8; as deltas from 8.0 on), checked."""
    if major >= LETTER_MAJOR:
        heads = s.read(2, FIXED_TABLE, "basis head tables")
        _check_tables(r, heads, "basis head tables")
        exps = np.cumsum(s.read(ks, int(heads[0]), "basis step exponents"))
        tables = np.cumsum(s.read(ks, int(heads[1]), "basis scales")) - BASIS_SCALE_PER_EXPONENT * exps
    else:
        exps = s.read(ks, FIXED_TABLE, "basis step exponents")
        tables = s.read(ks, FIXED_TABLE, "basis tables")
    if np.abs(exps).max(initial=0) > MAX_STEP_EXPONENT:
        raise r.error("basis step exponent out of range")
    _check_tables(r, tables, "basis tables")
    return exps, tables


def mean_differences(mean_q: np.ndarray) -> np.ndarray:
    """What SHAP stores of the mean (major >= COMPACT_MAJOR): each coordinate less the previous marker's same one.

    Markers on one body lie close together: the differences are far smaller than the coordinates.
    """
    out = np.array(mean_q, dtype=np.int64)
    out[XYZ:] -= mean_q[:-XYZ]
    return out


def mean_sums(stored: np.ndarray) -> np.ndarray:
    """Inverse of :func:`mean_differences`: running sums down each axis (x, y, z) of the markers."""
    out = np.array(stored, dtype=np.int64)
    for axis in range(min(XYZ, len(out))):
        out[axis::XYZ] = np.cumsum(out[axis::XYZ])
    return out


#: stat's kinds byte (8.0): bit 0 the model, bits 1-2 the rule, bit 3 the worst sample's spike flag,
#: bit 4 set when the encoder is this one (the text is then its version alone, STATS_ENCODER_NAME left out).
STATS_RULE_SHIFT = 1
STATS_SPIKE = 8
STATS_THIS_ENCODER = 16
STATS_KINDS = 31
STATS_ENCODER_NAME = "bstcodec "


def stats_payload(st: Stats) -> bytes:
    """stat (§11, 8.0): the kinds byte (model, rule, worst spike, whether the encoder is this one), alpha
    for the 20-80 rule, the three errors, the budgets, the encoder and the worst sample."""
    located = st.worst_marker >= 0 and st.worst_frame >= 0
    named = st.encoder.startswith(STATS_ENCODER_NAME)
    w = ByteWriter()
    w.u8(
        STATS_MODELS.index(st.model)
        | STATS_RULES.index(st.rule) << STATS_RULE_SHIFT
        | (located and st.worst_spike) * STATS_SPIKE
        | named * STATS_THIS_ENCODER
    )
    if st.rule == STATS_ALPHA_RULE:  # (7.0: alpha only for the 20-80 rule)
        w.raw(_STATS_FLOAT.pack(st.alpha))
    w.raw(_STATS_FLOATS.pack(st.rmse_mm, st.max_error_mm, st.target_rmse_mm))
    w.varint(st.target_bytes)
    w.varint(st.source_bytes)
    w.text(st.encoder[len(STATS_ENCODER_NAME) :] if named else st.encoder)
    w.varint(st.worst_marker + 1 if located else 0)
    w.varint(st.worst_frame if located else 0)
    return w.getvalue()


# =========================================================================== reading


@dataclass
class ParsedFile:
    """A parsed file. ``segments`` were decoded; the others' ``q`` is ``None``."""

    coded: Coded
    chunks: list[container.Chunk]
    unknown: list[str]
    segments: range
    t_gain: int = FIXED_TABLE
    #: With ``read(..., coefficients=False)``: the shape each segment's ``q`` would have (Kt x Ks, or
    #: with mask-adaptive runs its number of coefficients), their coefficients not decoded.
    coefficient_shapes: list[tuple[int, ...]] | None = None


#: Chunk types handled by other modules (each at most once): copies, C3D parameters, analogs,
#: point meta data, exact points, and the ancillary C3D header events.
EXTRA_CHUNK_TYPES = {COPY, "PARM", "ANLG", "PMET", "EXAC", "evnt", "CLAY"}


def segment_range(lengths: np.ndarray, frames: slice) -> tuple[range, int, int]:
    """Segments covering ``frames`` (0-based, step 1) and the clipped (start, stop)."""
    n = int(lengths.sum())
    if not isinstance(frames, slice) or frames.step not in (None, 1):
        raise UsageError(f"frames must be a slice(start, stop) of step 1, got {frames!r}")
    start, stop, step = frames.indices(n)
    if start >= stop:
        raise UsageError(f"frame range {frames.start}:{frames.stop} is empty or outside 0:{n}")
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    first = int(np.searchsorted(starts, start, side="right") - 1)
    last = int(np.searchsorted(starts, stop - 1, side="right") - 1)
    return range(first, last + 1), start, stop


def read(data: bytes, *, frames: slice | None = None, coefficients: bool = True) -> ParsedFile:
    """Parse and check a whole file; decode the coefficients of the segments ``frames`` needs.

    ``coefficients=False`` reads every segment's head (Kt, gains) but decodes no coefficient
    (``bstc info``: a few symbols, which :func:`bstcodec.coding.entropy.interpreted` decodes without
    the compiled kernels): ``q`` is None and :attr:`ParsedFile.coefficient_shapes` gives their shapes.
    """
    with symbol_budget(len(data)):
        return _read(data, frames, coefficients)


def _read(data: bytes, frames: slice | None, coefficients: bool = True) -> ParsedFile:
    chunks = list(container.iter_chunks(data))
    if chunks[0].type != container.HEAD:
        raise FormatError(f"first chunk is {chunks[0].type}, expected HEAD", offset=chunks[0].start)
    known = {container.HEAD, LABELS, MODEL, MASK, SHAPE, COEFFICIENTS, STATS, container.END} | EXTRA_CHUNK_TYPES
    by_type: dict[str, list[container.Chunk]] = {}
    for chunk in chunks:
        by_type.setdefault(chunk.type, []).append(chunk)
        if chunk.type not in known and chunk.critical:
            raise FormatError(f"unknown critical chunk {chunk.type}", offset=chunk.start, chunk=chunk.type)
    for required in (container.HEAD, LABELS, MODEL, MASK, SHAPE):
        if required not in by_type:
            raise FormatError(f"missing {required} chunk")
    for single in (container.HEAD, LABELS, MODEL, MASK, SHAPE, *sorted(EXTRA_CHUNK_TYPES)):
        if len(by_type.get(single, [])) > 1:
            raise FormatError(f"more than one {single} chunk", offset=by_type[single][1].start, chunk=single)
    header = read_head(by_type[container.HEAD][0])
    if "CLAY" in by_type and header.format_major < LAYOUT_MAJOR:
        raise FormatError("a file before 4.0 cannot hold CLAY", chunk="CLAY")
    _check_expansion(header, len(data))
    marker_labels = labels.read(by_type[LABELS][0], header.n_markers, header.format_major)
    mdl = _read_model(by_type[MODEL][0], header)
    n_modelled = len(mdl["modelled"])
    lengths = mdl["lengths"]
    wanted = range(len(lengths)) if frames is None else segment_range(lengths, frames)[0]
    segments: list[Segment | None] = [None] * len(lengths)
    coef_chunks = by_type.get(COEFFICIENTS, [])
    # Without mask-adaptive runs the coefficients need only MODL: they are decoded while another
    # thread reads the mask and shape (and builds the basis the synthesis needs).
    coef_bytes = sum(len(c.payload) for c in coef_chunks)
    beside = (
        coefficients and not mdl["flags"] & FLAG_RUNS and coef_bytes >= BACKGROUND_SEGMENT_BYTES * max(len(wanted), 1)
    )
    mdl["cells"] = None
    shapes: dict[int, tuple[int, ...]] | None = None if coefficients else {}

    def mask_and_shape() -> tuple[np.ndarray, Shape, np.ndarray | None]:
        mask = _read_mask(by_type[MASK][0], header.n_frames, n_modelled, header.format_major)
        shape = _read_shape(by_type[SHAPE][0], mdl["ks"], XYZ * n_modelled, len(data), header.format_major)
        if header.format_major < SHARED_MAJOR and (shape.kind == SHAPE_SHARED or COPY in by_type):
            raise FormatError(f"a {header.format_major}.x file cannot hold shared basis groups or COPY (added in 3.0)")
        if mdl["flags"] & FLAG_RUNS and shape.kind != SHAPE_IDENTITY:
            raise FormatError("mask-adaptive runs need the identity shape basis", chunk=MODEL)
        basis = shape.basis(XYZ * n_modelled) if beside and shape.kind != SHAPE_IDENTITY else None
        return mask, shape, basis

    layout = None
    if beside:
        mask, shape, basis = coefficients_beside(coef_chunks, mdl, segments, wanted, mask_and_shape)
    else:
        mask, shape, basis = mask_and_shape()
        if shapes is not None and mdl["flags"] & FLAG_RUNS:  # (heads only: no layout, a count per segment)
            starts = np.concatenate([[0], np.cumsum(lengths)[:-1]]).astype(np.int64)
            valid = np.add.reduceat(mask.sum(axis=1), starts) if len(mask) else np.zeros(len(lengths), np.int64)
            mdl["run_counts"] = XYZ * np.asarray(valid, dtype=np.int64)
        else:
            layout = runs.layout(mask, lengths) if mdl["flags"] & FLAG_RUNS else None
            mdl["cells"] = run_cells(layout) if layout is not None else None
        read_coef_chunks(coef_chunks, mdl, segments, wanted, shapes)
    missing = [i for i, s in enumerate(segments) if s is None]
    if missing:
        raise FormatError(f"no COEF data for segment {missing[0]} (of {len(lengths)})")
    stats = _read_stats(by_type[STATS][-1], header.format_major) if STATS in by_type else None
    coded = Coded(
        header=header,
        labels=marker_labels,
        modelled=mdl["modelled"],
        mask=mask,
        coef_step=mdl["coef_step"],
        ks=mdl["ks"],
        shape=shape,
        tables=mdl["tables"],
        segments=segments,
        flags=mdl["flags"],
        layout_cache=layout,
        stats=stats,
        basis_cache=basis,
    )
    unknown = [c.type for c in chunks if c.type not in known]
    parsed = ParsedFile(coded, chunks, unknown, wanted, mdl["t_gain"])
    if shapes is not None:
        parsed.coefficient_shapes = [shapes.get(i, (0,)) for i in range(len(lengths))]
    return parsed


def decode_segments(parsed: ParsedFile, wanted: range) -> None:
    """Decode the coefficients of the segments ``wanted`` of an already parsed file (in place)."""
    coded = parsed.coded
    mdl = {
        "lengths": coded.segment_lengths,
        "tables": coded.tables,
        "ks": coded.ks,
        "t_gain": parsed.t_gain,
        "flags": coded.flags,
        "whole_words": whole_words(coded.header.format_major),
        "cells": run_cells(coded.runs_layout()) if coded.flags & FLAG_RUNS else None,
    }
    fresh: list[Segment | None] = [None] * len(coded.segments)
    read_coef_chunks([c for c in parsed.chunks if c.type == COEFFICIENTS], mdl, fresh, wanted)
    for i in wanted:
        coded.segments[i] = fresh[i]
    for i in range(len(coded.segments)):
        if i not in wanted:
            coded.segments[i] = Segment(coded.segments[i].length, None, None)
    parsed.segments = wanted


def read_head(chunk: container.Chunk) -> Header:
    """The HEAD chunk's header (§4), of any readable major."""
    r = chunk.reader()
    if chunk.framing == container.FRAMING_LETTERS:
        major, minor = r.u8("format major version"), r.u8("format minor version")
    else:
        major, minor = r.u16("format major version"), r.u16("format minor version")
    if major not in READABLE_MAJORS:
        names = [f"{m}.x" for m in READABLE_MAJORS]
        readable = ", ".join(names[:-1]) + " and " + names[-1]
        raise FormatError(f"format version {major}.{minor} is not supported (this decoder reads {readable})")
    if chunk.framing != framing_of(major):
        framing = FRAMING_TEXT[chunk.framing]
        raise FormatError(f"a file of format {major}.{minor} cannot frame its chunks with {framing}", chunk=chunk.type)
    if major >= COMPACT_MAJOR:
        n_frames = r.varint("frame count", MAX_FRAMES)
        n_markers = r.varint("marker count")
        flags = r.u8("HEAD flags")
        known = HEAD_FLAGS | (HEAD_F32_RATE if major >= SMALL_MAJOR else 0)
        known |= HEAD_UNIT_MASK if major >= LETTER_MAJOR else 0
        unit = (flags & HEAD_UNIT_MASK) >> HEAD_UNIT_SHIFT
        clash = (flags & HEAD_INTEGER_RATE and flags & HEAD_F32_RATE) or (unit and flags & HEAD_INTEGER_SCALE)
        if flags & ~known or clash:
            raise r.error(f"unknown HEAD flags {flags:#x}")
    else:
        n_frames, n_markers, flags = r.u32("frame count"), r.u32("marker count"), 0
    if n_frames < 1:
        raise r.error("frame count must be at least 1")
    if n_markers > MAX_MARKERS:
        raise r.error(f"marker count {n_markers} exceeds {MAX_MARKERS}")
    if flags & HEAD_F32_RATE:
        rate = r.finite("frame rate", positive=True, single=True)
    else:
        rate = _head_number(r, flags & HEAD_INTEGER_RATE, "frame rate")
    first_frame = unzigzag(r.varint("first frame")) if flags & HEAD_VARINT_FIRST else r.i64("first frame")
    if flags & HEAD_UNIT_MASK:
        units, mm = HEAD_UNITS[(flags & HEAD_UNIT_MASK) >> HEAD_UNIT_SHIFT]
    else:
        mm = _head_number(r, flags & HEAD_INTEGER_SCALE, "millimetres per unit")
        units = r.text("units", limit=MAX_UNITS_BYTES)
    r.expect_end("HEAD chunk")
    return Header(n_frames, n_markers, rate, first_frame, units, mm, minor, major)


#: SHAP (8.0): a column's scale is its table plus this many times its step exponent (table t has scale
#: 2 ** (t / 4) steps, up to a constant: the scale in units of the basis step).
BASIS_SCALE_PER_EXPONENT = 4

#: How an error names each framing of the container (spec §2).
FRAMING_TEXT = {
    container.FRAMING_LEGACY: "a CRC per chunk",
    container.FRAMING_NAMES: "4-letter types",
    container.FRAMING_LETTERS: "1-letter types",
}


def framing_of(major: int) -> int:
    """The container framing of files of ``major`` (spec §2)."""
    if major >= LETTER_MAJOR:
        return container.FRAMING_LETTERS
    return container.FRAMING_NAMES if major >= SMALL_MAJOR else container.FRAMING_LEGACY


def _head_number(r: ByteReader, integer: int, what: str) -> float:
    """A positive HEAD number: a varint (>= 1) when ``integer``, else a finite f64."""
    if not integer:
        return r.finite(what, positive=True)
    value = r.varint(what, HEAD_INTEGER_LIMIT - 1)
    if value < 1:
        raise r.error(f"{what} must be positive")
    return float(value)


def _check_expansion(header: Header, file_size: int) -> None:
    values = header.n_frames * header.n_markers * XYZ
    if values > MAX_EXPANSION * file_size + EXPANSION_ALLOWANCE:
        raise FormatError(
            f"HEAD declares {header.n_frames} frames x {header.n_markers} markers, "
            f"implausible for a {file_size}-byte file"
        )


def _check_tables(r: ByteReader, values, what: str) -> None:
    values = np.asarray(values)
    if values.size and (values.min() < 0 or values.max() >= N_TABLES):
        raise r.error(f"{what}: table index out of range")


def _read_model(chunk: container.Chunk, header: Header) -> dict:
    r = chunk.reader()
    kind = r.u8("model kind")
    if kind != MODEL_BILINEAR:
        raise FormatError(f"model kind {kind} is not supported")
    flags = r.u8("model flags")
    if flags & ~(FLAG_PAPER | FLAG_RUNS | (FLAG_AXIS_LEVELS if header.format_major >= SMALL_MAJOR else 0)):
        raise r.error(f"unknown model flags {flags:#x}")
    stride, flags = (AXIS_STRIDE if flags & FLAG_AXIS_LEVELS else 1), flags & ~FLAG_AXIS_LEVELS
    coef_step = r.finite("coefficient step", positive=True, single=header.format_major >= SMALL_MAJOR)
    s = SymbolReader(r, whole_words(header.format_major))
    n_modelled, ks, n_seg, n_p, n_g, *t = (int(v) for v in s.read(10, FIXED_TABLE, "model header"))
    if not 0 <= n_modelled <= header.n_markers:
        raise r.error(f"{n_modelled} modelled markers out of {header.n_markers}")
    if not 0 <= ks <= XYZ * n_modelled:
        raise r.error(f"Ks = {ks} out of range for {n_modelled} markers")
    if not 1 <= n_seg <= header.n_frames:
        raise r.error(f"{n_seg} segments for {header.n_frames} frames")
    if not (1 <= n_p <= N_BANDS and 1 <= n_g <= N_BANDS):
        raise r.error("band group counts out of range")
    _check_tables(r, t, "model header")
    gaps = s.read(n_modelled, t[0], "modelled markers")
    if (gaps < 0).any():
        raise r.error("modelled marker indices must increase")
    modelled = np.cumsum(gaps + 1) - 1
    if n_modelled and modelled[-1] >= header.n_markers:
        raise r.error("modelled marker index out of range")
    lengths = s.read(n_seg, t[1], "segment lengths")
    if (lengths < 1).any() or int(lengths.sum()) != header.n_frames:
        raise r.error(f"segment lengths must be positive and sum to {header.n_frames}")
    p = _p_sums(s.read(ks * n_p, t[2], "component levels").reshape(ks, n_p), stride)
    bb = np.cumsum(s.read(N_BANDS, t[3], "band levels"))
    if np.abs(p).max(initial=0) > 4 * N_TABLES or np.abs(bb).max(initial=0) > 4 * N_TABLES:
        raise r.error("table levels out of range")
    s.finish("MODL symbols")
    r.expect_end("MODL chunk")
    return {
        "flags": flags,
        "coef_step": coef_step,
        "modelled": modelled.astype(np.int64),
        "ks": ks,
        "lengths": lengths.astype(np.int64),
        "tables": TableModel(n_p, n_g, p.astype(np.int64), bb.astype(np.int64)),
        "t_gain": t[4],
        "whole_words": whole_words(header.format_major),
    }


def _read_mask(chunk: container.Chunk, n_frames: int, n_modelled: int, major: int = FORMAT_MAJOR) -> np.ndarray:
    r = chunk.reader()
    if major >= LETTER_MAJOR and not r.remaining():  # (every sample valid)
        return np.ones((n_frames, n_modelled), dtype=bool)
    s = SymbolReader(r, whole_words(major))
    t = [int(v) for v in s.read(3, FIXED_TABLE, "mask header")]
    _check_tables(r, t, "mask header")
    counts = s.read(n_modelled, t[0], "run counts") + 1
    if (counts < 1).any() or (counts > n_frames + 1).any():
        raise r.error("run count out of range")
    last_valid = (counts - 1) % 2 == 0
    n_valid = int(((counts + 1) // 2 - last_valid).sum())
    n_gap = int((counts // 2 - ~last_valid).sum())
    valid_runs = s.read(n_valid, t[1], "valid runs")
    gap_runs = s.read(n_gap, t[2], "gap runs") + 1
    s.finish("MASK symbols")
    r.expect_end("MASK chunk")
    return expand_runs(counts, valid_runs, gap_runs, n_frames, r)


def expand_runs(
    counts: np.ndarray, valid_runs: np.ndarray, gap_runs: np.ndarray, n_frames: int, r: ByteReader
) -> np.ndarray:
    """Rebuild the (F, Pm) mask from :func:`mask_runs` output, checking consistency."""
    n_markers = len(counts)
    total = int(counts.sum())
    run_marker = np.repeat(np.arange(n_markers), counts)
    first = np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64)
    index = np.arange(total) - first[run_marker]
    last = index == counts[run_marker] - 1
    is_valid = index % 2 == 0
    if (valid_runs < 0).any() or (gap_runs < 1).any():
        raise r.error("negative or empty mask run")
    runs = np.zeros(total, dtype=np.int64)
    runs[is_valid & ~last] = valid_runs
    runs[~is_valid & ~last] = gap_runs
    implied = n_frames - np.bincount(run_marker, weights=runs, minlength=n_markers).astype(np.int64)
    if (implied < 1).any():
        raise r.error("mask runs exceed the frame count")
    runs[last] = implied
    return np.repeat(is_valid, runs).reshape(n_markers, n_frames).T.copy()


def _read_shape(chunk: container.Chunk, ks: int, dim: int, file_size: int, major: int = FORMAT_MAJOR) -> Shape:
    r = chunk.reader()
    kind = r.u8("shape basis kind")
    if kind not in (SHAPE_IDENTITY, SHAPE_STORED, *GROUPED_KINDS):
        raise FormatError(f"shape basis kind {kind} is not supported")
    if kind == SHAPE_IDENTITY and ks != dim:
        raise r.error(f"identity shape basis needs Ks = {dim}, MODL says {ks}")
    single = major >= SMALL_MAJOR
    mean_step = r.finite("mean step", positive=True, single=single)
    basis_step = 1.0 if single and kind == SHAPE_IDENTITY else r.finite("basis step", positive=True, single=single)
    s = SymbolReader(r, whole_words(major))
    t_mean = int(s.read(1, FIXED_TABLE, "shape header")[0])
    _check_tables(r, [t_mean], "shape header")
    mean_q = s.read(dim, t_mean, "mean shape")
    if major >= COMPACT_MAJOR:
        mean_q = mean_sums(mean_q)
    shape = Shape(kind, mean_step, mean_q, basis_step)
    stored_ks = ks
    if kind in GROUPED_KINDS:
        _read_groups(r, s, shape, ks, dim // XYZ)
        stored_ks = sum(k for _, _, k, _ in shape.stored(dim))
    if kind in (SHAPE_STORED, *GROUPED_KINDS):
        shape.basis_exp, tables = _read_basis_heads(r, s, stored_ks, major)
        work = sum(d * k * k for d, _, k, _ in shape.stored(dim)) if kind in GROUPED_KINDS else dim * ks * ks
        if work > BASIS_WORK_PER_BYTE * file_size + BASIS_WORK_ALLOWANCE:
            raise r.error(f"a {dim} x {ks} basis is implausible for a {file_size}-byte file")
        sizes = shape.column_sizes(dim)
        values = s.read(int(sizes.sum()), np.repeat(tables, sizes), "basis")
        shape.basis_q = np.split(values, np.cumsum(sizes)[:-1]) if stored_ks else []
    s.finish("SHAP symbols")
    r.expect_end("SHAP chunk")
    return shape


def _read_groups(r: ByteReader, s: SymbolReader, shape: Shape, ks: int, n_modelled: int) -> None:
    """The marker groups of a grouped basis: 2..Pm groups of >= 1 markers, Ks split among them."""
    n_groups = int(s.read(1, FIXED_TABLE, "basis group count")[0])
    if not 2 <= n_groups <= n_modelled:
        raise r.error(f"{n_groups} basis groups for {n_modelled} modelled markers")
    markers = s.read(n_groups, FIXED_TABLE, "basis group markers")
    columns = s.read(n_groups, FIXED_TABLE, "basis group columns")
    if (markers < 1).any() or int(markers.sum()) != n_modelled:
        raise r.error(f"basis group sizes must be positive and sum to {n_modelled} markers")
    if (columns < 0).any() or (columns > XYZ * markers).any() or int(columns.sum()) != ks:
        raise r.error(f"basis group columns must lie in 0..3 x markers and sum to Ks = {ks}")
    shape.group_markers, shape.group_ks = markers, columns
    if shape.kind == SHAPE_SHARED:
        source = s.read(n_groups, FIXED_TABLE, "basis group sources")
        owner = np.arange(n_groups) - source
        if (source < 0).any() or (owner < 0).any():
            raise r.error("a basis group's source must be itself or an earlier group")
        if (source[owner] != 0).any() or (markers[owner] != markers).any() or (columns > columns[owner]).any():
            raise r.error("a shared basis group must use a group storing its basis, with as many markers and columns")
        shape.group_source = source


def _read_stats(chunk: container.Chunk, major: int = FORMAT_MAJOR) -> Stats:
    r = chunk.reader()
    kinds = spike = 0
    if major >= LETTER_MAJOR:
        kinds = r.u8("stats kinds")
        if kinds & ~STATS_KINDS:
            raise r.error(f"unknown stats kinds {kinds:#x}")
        model, rule, spike = kinds & 1, (kinds >> STATS_RULE_SHIFT) & 3, int(bool(kinds & STATS_SPIKE))
    else:
        model, rule = r.u8("stats model"), r.u8("stats rule")
    if model >= len(STATS_MODELS) or rule >= len(STATS_RULES):
        raise r.error("unknown model or rule in stats")
    alpha = 0.0
    if major < SMALL_MAJOR or STATS_RULES[rule] == STATS_ALPHA_RULE:
        (alpha,) = _STATS_FLOAT.unpack(r.take(_STATS_FLOAT.size, "stats alpha"))
    rmse, worst, target = _STATS_FLOATS.unpack(r.take(_STATS_FLOATS.size, "stats values"))
    st = Stats(
        model=STATS_MODELS[model],
        rule=STATS_RULES[rule],
        alpha=alpha,
        rmse_mm=rmse,
        max_error_mm=worst,
        target_rmse_mm=target,
        target_bytes=r.varint("target bytes"),
        source_bytes=r.varint("source bytes"),
    )
    name = STATS_ENCODER_NAME if kinds & STATS_THIS_ENCODER else ""
    st.encoder = name + r.text("encoder", MAX_UNITS_BYTES)
    marker = frame = -1
    if r.remaining():  # (a payload that ends here, before 4.0, records no worst sample)
        marker, frame = r.varint("worst marker") - 1, r.varint("worst frame")
        if major < LETTER_MAJOR:
            spike = r.u8("worst spike")
        if spike > 1 or (marker < 0 and (frame or spike)):
            raise r.error("bad worst sample in stats")
    elif spike:
        raise r.error("bad worst sample in stats")
    if marker >= 0:
        st.worst_marker, st.worst_frame, st.worst_spike = marker, frame, bool(spike)
    r.expect_end("stat chunk")
    return st
