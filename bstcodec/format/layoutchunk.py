"""``CLAY``: the source C3D's layout in ``.bst`` (``spec/bst-format.md`` §18).

The decoder predicts every data word from the decoded points and analogs
(:func:`bstcodec.io.c3dlayout.predicted_words`); the chunk holds what the values
do not give: the bytes before the data and after it, the residual/camera word
of every sample as (residual byte, camera byte) fields, the x, y, z words of
the missing samples, and every other word that differs from its prediction.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from ..io.c3dlayout import MISSING_FIELD, POINT_WORDS, SourceLayout, fourth_fields, fourth_words, predicted_words
from ..io.c3draw import PROCESSORS, float32_to_words
from ..motion import XYZ
from .binary import VARINT_LIMIT, ByteReader, ByteWriter, byte_planes, from_byte_planes, pack, unpack

LAYOUT = "CLAY"
#: Flags: bit 0, every word of the source is kept (the file decodes to its source byte for byte);
#: bit 1, the C3D parameters and header events are read from the prefix (no PARM, no evnt chunk).
FLAG_EXACT, FLAG_PARAMETERS = 1, 2
FLAGS = FLAG_EXACT | FLAG_PARAMETERS
#: Largest prefix (255 blocks of parameters after up to 255 blocks of header and gap) and tail.
MAX_PREFIX_BYTES = 1 << 18
MAX_TAIL_BYTES = 1 << 28
#: The missing samples' coordinate words: as stored, or as differences from the previous frame's word.
#: Hidden words mode: the words, their differences along time, or none stored (lossy: NaN or 0 words).
HIDDEN_RAW, HIDDEN_DELTA, HIDDEN_ZERO = 0, 1, 2
STORAGE_INTEGER, STORAGE_FLOAT = 0, 1


# --------------------------------------------------------------------------- writing


def payload(layout: SourceLayout, points_mm: np.ndarray, analogs: np.ndarray | None, exact: bool, own: bool) -> bytes:
    """``CLAY`` of ``layout`` for a file whose decoder gives ``points_mm`` (NaN: missing) and ``analogs``.

    ``exact``: list every word that differs from its prediction (a lossless file);
    otherwise the coordinate words of valid samples are written from the decoded values.
    ``own``: the parameters and header events are read from the prefix (no PARM, no evnt).
    """
    analogs = np.zeros((0, 0)) if analogs is None else analogs
    w = ByteWriter()
    w.u8((FLAG_EXACT if exact else 0) | (FLAG_PARAMETERS if own else 0))
    w.u8(layout.processor)
    w.u8(STORAGE_INTEGER if layout.integer else STORAGE_FLOAT)
    w.varint(layout.analog_words)
    pack(w, layout.prefix)
    pack(w, layout.tail)
    fields, odd = fourth_fields(layout)
    pack(w, byte_planes(np.ascontiguousarray(fields.T)))
    missing = ~np.isfinite(points_mm).all(axis=-1)
    predicted = _predicted(layout, points_mm, analogs, fields, missing)
    # A lossy file keeps no coordinate word of a missing sample (they decode as NaN words, 0 in an
    # integer file): readers ignore them, and a lossy decode's valid words, from which differences
    # would run, are not known here. A lossless file keeps them, as words or as differences.
    best = (HIDDEN_ZERO, b"")
    if exact:
        stored = layout.xyz_words()
        series = np.transpose(stored, (1, 2, 0))  # (P, 3, F)
        hidden = np.repeat(missing.T[:, None, :], XYZ, axis=1)
        delta = series.astype(np.int64) - np.concatenate([np.zeros_like(series[..., :1]), series[..., :-1]], axis=-1)
        delta = (delta % (1 << (8 * stored.dtype.itemsize))).astype(stored.dtype)
        packed = []
        for mode, values in ((HIDDEN_RAW, series[hidden]), (HIDDEN_DELTA, delta[hidden])):
            trial = ByteWriter()
            pack(trial, byte_planes(values))
            packed.append((len(trial.getvalue()), mode, trial.getvalue()))
        _, mode, blob = min(packed)  # (the stored words on a tie)
        best = (mode, blob)
    w.u8(best[0])
    w.raw(best[1])
    differs = predicted != layout.words
    differs[:, : POINT_WORDS * layout.n_points].reshape(layout.n_frames, layout.n_points, POINT_WORDS)[..., :XYZ][
        missing
    ] = False
    if not exact:
        block = differs[:, : POINT_WORDS * layout.n_points].reshape(layout.n_frames, layout.n_points, POINT_WORDS)
        block[..., :XYZ] = False
    positions = np.flatnonzero(differs)
    e = ByteWriter()
    e.varint(len(positions))
    for gap in np.diff(np.concatenate([[-1], positions])) - 1:
        e.varint(int(gap))
    e.raw(byte_planes(layout.words.ravel()[positions]))
    pack(w, e.getvalue())
    return w.getvalue()


def _predicted(layout, points_mm, analogs, fields, missing) -> np.ndarray:
    """Words from the values, the residual/camera fields and (left to the hidden stream) zeros."""
    words = predicted_words(layout, points_mm, analogs)
    block = words[:, : POINT_WORDS * layout.n_points].reshape(layout.n_frames, layout.n_points, POINT_WORDS)
    block[..., 3] = fourth_words(layout, fields)
    block[..., :XYZ][missing] = 0
    return words


# --------------------------------------------------------------------------- reading


def read(payload_bytes: bytes, offset: int, template: dict, points_mm: np.ndarray, analogs: np.ndarray | None):
    """(layout, flags) of a ``CLAY`` chunk, for a file whose decoded values are given.

    ``template`` gives what the decoder knows of the source besides this chunk: ``parameters``
    (for the analog scaling), ``mm_per_unit``. The layout's points and analogs are the given ones.
    """
    r = ByteReader(payload_bytes, offset, LAYOUT)
    flags, processor, storage, n_analog = _header(r)
    n_frames, n_points = points_mm.shape[:2]
    analogs = np.zeros((0, 0)) if analogs is None else analogs
    if n_analog * n_frames != analogs.size:
        raise r.error(f"{n_analog} analog words per frame do not hold the {analogs.size} decoded samples")
    prefix = unpack(r, MAX_PREFIX_BYTES, "prefix")
    tail = unpack(r, MAX_TAIL_BYTES, "tail")
    integer = storage == STORAGE_INTEGER
    dtype = np.dtype(np.uint16 if integer else np.uint32)
    n_words = POINT_WORDS * n_points + n_analog
    layout = SourceLayout(
        processor=processor,
        integer=integer,
        prefix=prefix,
        tail=tail,
        words=np.zeros((n_frames, n_words), dtype=dtype),
        n_points=n_points,
        points=points_mm,
        analogs=analogs if analogs.size else None,
        scale=template["scale"],
        mm_per_unit=template["mm_per_unit"],
        analog_scaling=template["analog_scaling"],
    )
    fields_blob = unpack(r, 2 * n_frames * n_points, "residual/camera fields")
    if len(fields_blob) != 2 * n_frames * n_points:
        raise r.error("the residual/camera fields are not one per sample")
    fields = from_byte_planes(fields_blob, np.uint16, n_frames * n_points).reshape(n_points, n_frames).T
    if not integer and (fields > MISSING_FIELD).any():
        raise r.error("a float residual/camera field above the missing field")
    missing = ~np.isfinite(points_mm).all(axis=-1)
    mode = r.u8("hidden words mode")
    if mode not in (HIDDEN_RAW, HIDDEN_DELTA, HIDDEN_ZERO) or (mode == HIDDEN_ZERO and flags & FLAG_EXACT):
        raise r.error(f"unknown hidden words mode {mode}" + (" in a lossless layout" if mode == HIDDEN_ZERO else ""))
    n_hidden = XYZ * int(missing.sum())
    if mode == HIDDEN_ZERO:  # (a float file: NaN words, so that a missing sample reads as missing)
        word = 0 if integer else int(float32_to_words(np.array([np.nan], dtype=np.float32), processor)[0])
        hidden, mode = np.full(n_hidden, word, dtype=dtype), HIDDEN_RAW
    else:
        hidden_blob = unpack(r, n_hidden * dtype.itemsize, "hidden coordinate words")
        if len(hidden_blob) != n_hidden * dtype.itemsize:
            raise r.error("the hidden coordinate words are not three per missing sample")
        hidden = from_byte_planes(hidden_blob, dtype, n_hidden)
    words = _predicted(layout, points_mm, analogs, fields, missing)
    exceptions = ByteReader(unpack(r, 9 * words.size + 16, "exceptions"), r.offset, LAYOUT)
    count = exceptions.varint("exception count", words.size)
    gaps = np.array([exceptions.varint("exception gap", words.size) for _ in range(count)], dtype=np.int64)
    positions = np.cumsum(gaps + 1) - 1
    if count and positions[-1] >= words.size:
        raise r.error("an exception position is past the data")
    values = from_byte_planes(bytes(exceptions.take(count * dtype.itemsize, "exception words")), dtype, count)
    exceptions.expect_end("exceptions")
    r.expect_end("CLAY chunk")
    flat = words.ravel()
    flat[positions] = values
    _fill_hidden(words, n_points, missing, hidden, mode)
    return replace(layout, words=words), flags


def _header(r: ByteReader) -> tuple[int, int, int, int]:
    """(flags, processor, storage, analog words per frame), checked."""
    flags = r.u8("layout flags")
    if flags & ~FLAGS:
        raise r.error(f"unknown layout flags {flags:#x}")
    processor = r.u8("processor type")
    if processor not in PROCESSORS:
        raise r.error(f"unknown processor type {processor}")
    storage = r.u8("storage")
    if storage not in (STORAGE_INTEGER, STORAGE_FLOAT):
        raise r.error(f"unknown storage {storage}")
    return flags, processor, storage, r.varint("analog words per frame", VARINT_LIMIT - 1)


def storage_of(payload_bytes: bytes, offset: int) -> dict:
    """The processor type and storage a ``CLAY`` chunk declares."""
    _, processor, storage, _ = _header(ByteReader(payload_bytes, offset, LAYOUT))
    return {"processor": processor, "integer": storage == STORAGE_INTEGER}


def read_prefix(
    payload_bytes: bytes, offset: int, shape: tuple, analogs: np.ndarray | None
) -> tuple[bytes, int, bytes]:
    """(prefix, bytes of the data section, tail) of a ``CLAY`` chunk, for decoded points of ``shape``."""
    r = ByteReader(payload_bytes, offset, LAYOUT)
    _, _, storage, n_analog = _header(r)
    n_samples = 0 if analogs is None else analogs.size
    if n_analog * shape[0] != n_samples:
        raise r.error(f"{n_analog} analog words per frame do not hold the {n_samples} decoded samples")
    word = 2 if storage == STORAGE_INTEGER else 4
    prefix = unpack(r, MAX_PREFIX_BYTES, "prefix")
    return prefix, shape[0] * (POINT_WORDS * shape[1] + n_analog) * word, unpack(r, MAX_TAIL_BYTES, "tail")


def _fill_hidden(words: np.ndarray, n_points: int, missing: np.ndarray, hidden: np.ndarray, mode: int) -> None:
    """Put the missing samples' coordinate words (as stored, or as differences from the previous frame)."""
    n_frames = words.shape[0]
    block = words[:, : POINT_WORDS * n_points].reshape(n_frames, n_points, POINT_WORDS)
    series = np.ascontiguousarray(np.transpose(block[..., :XYZ], (1, 2, 0))).astype(np.int64)  # (P, 3, F)
    where = np.repeat(missing.T[:, None, :], XYZ, axis=1)
    if mode == HIDDEN_RAW:
        series[where] = hidden
    else:
        d = np.zeros(series.shape, dtype=np.int64)
        d[where] = hidden
        flat_where = where.reshape(-1, n_frames)
        flat = series.reshape(-1, n_frames)
        # within a run of missing frames, word[f] = word[f - 1] + d[f]: the run's base is the word before it
        prev = np.concatenate([np.zeros((flat.shape[0], 1), dtype=np.int64), flat[:, :-1]], axis=1)
        start = flat_where & ~np.concatenate([np.zeros((flat.shape[0], 1), dtype=bool), flat_where[:, :-1]], axis=1)
        x = np.where(start, prev, 0) + d.reshape(-1, n_frames)
        total = np.cumsum(x, axis=1)
        run_begin = np.where(start, np.arange(n_frames)[None, :], 0)
        run_begin = np.maximum.accumulate(run_begin, axis=1)
        before = np.where(run_begin > 0, np.take_along_axis(total, np.maximum(run_begin - 1, 0), axis=1), 0)
        flat[flat_where] = (total - before)[flat_where]
        series = flat.reshape(series.shape)
    modulus = 1 << (8 * words.dtype.itemsize)
    block[..., :XYZ] = np.transpose(series % modulus, (2, 0, 1)).astype(words.dtype)
