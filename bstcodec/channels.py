"""Lossless (or bounded-error) coding of sampled channels: analogs, point residuals, camera masks.

Each channel's float64 samples v are mapped to integers that reproduce them bit
for bit (``spec/bst-format.md`` §12):

- mode 0, integer lattice: ``v = ((r - offset) * scale) * gen`` (C3D integer
  storage, or lossy quantisation with a step of twice the error bound);
- mode 1, float32: r is the order-preserving integer of a float32 f and
  ``v = (float64(f) * scale) * gen`` (C3D float storage);
- mode 2, raw: the float64 samples themselves (anything else);
- mode 3, float32 dictionary: as mode 1 with ``f = dictionary[r]``, for
  channels with few distinct values.

The integers are predicted in time (order 0, 1 or 2) and the residuals, wrapped
to 32 bits, are either entropy coded with the token tables or byte-plane
shuffled and zstd-compressed, whichever is smaller for the channel.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import zstandard

from .binary import ByteReader, ByteWriter, decompress_exact
from .entropy import FIXED_TABLE, MAX_MAGNITUDE, N_TABLES, SymbolReader, SymbolWriter, best_table, charge, cost_bits

MODE_LATTICE = 0
MODE_FLOAT32 = 1
MODE_RAW = 2
MODE_DICTIONARY = 3
MODES = (MODE_LATTICE, MODE_FLOAT32, MODE_RAW, MODE_DICTIONARY)
CODING_TOKENS = 0
CODING_ZSTD = 1
#: Temporal prediction orders tried per channel.
ORDERS = (0, 1, 2)
#: A float32 channel is tried as a dictionary when it has at most this share of distinct values.
DICTIONARY_SHARE = 0.5
_WRAP = 1 << 32
_HALF = 1 << 31
#: Lattice integers stay well inside 32 bits so that order-2 residuals never wrap.
LATTICE_LIMIT = 1 << 29
_F32_SIGN = 0x80000000
_F32_MAGNITUDE = 0x7FFFFFFF
#: Lossy channels: steps shrink by BOUND_SHRINK (at most BOUND_RETRIES times) until
#: float rounding keeps every sample within the bound.
BOUND_SHRINK = 1e-9
BOUND_RETRIES = 8
#: Largest channel count and samples per channel a block may declare.
MAX_CHANNELS = 1 << 16
MAX_SAMPLES = (1 << 31) - 1
_ZSTD_LEVEL = 19
_I32 = np.dtype("<i4")
_F64 = np.dtype("<f8")


@dataclass
class Channel:
    """How one channel is coded: mode, reproduction parameters and integers."""

    mode: int
    scale: float = 1.0
    gen: float = 1.0
    offset: int = 0
    ints: np.ndarray | None = None  # lattice integers, ordered float32s, or dictionary indices
    dictionary: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    raw: np.ndarray | None = None  # mode 2


def float32_to_ordered(f: np.ndarray) -> np.ndarray:
    """Order-preserving int64 of float32 bit patterns (-0.0 maps to -1, +0.0 to 0)."""
    bits = np.asarray(f, dtype=np.float32).view(np.uint32).astype(np.int64)
    return np.where(bits & _F32_SIGN, -(bits & _F32_MAGNITUDE) - 1, bits)


def ordered_to_float32(o: np.ndarray) -> np.ndarray:
    o = np.asarray(o, dtype=np.int64)
    return np.where(o < 0, (-(o + 1)) | _F32_SIGN, o).astype(np.uint32).view(np.float32)


def values(ch: Channel) -> np.ndarray:
    """The float64 samples a channel reproduces."""
    if ch.mode == MODE_RAW:
        return ch.raw
    if ch.mode == MODE_LATTICE:
        return ((ch.ints - ch.offset).astype(np.float64) * ch.scale) * ch.gen
    ordered = ch.dictionary[ch.ints] if ch.mode == MODE_DICTIONARY else ch.ints
    return (ordered_to_float32(ordered).astype(np.float64) * ch.scale) * ch.gen


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-for-bit equality of float64 arrays (tells -0.0 from 0.0)."""
    return a.shape == b.shape and bool(
        np.array_equal(np.asarray(a, np.float64).view(np.uint64), np.asarray(b, np.float64).view(np.uint64))
    )


def fit_channel(v: np.ndarray, candidates: list[tuple[float, float, int]]) -> Channel:
    """The first exact representation of ``v`` among lattice and float32 candidates, else raw.

    ``candidates`` are (scale, gen, offset) triples to try, e.g. the C3D
    parameters of the channel, then (1, 1, 0).
    """
    v = np.asarray(v, dtype=np.float64)
    if np.isfinite(v).all():
        for scale, gen, offset in candidates:
            if not (scale and gen and np.isfinite(scale) and np.isfinite(gen)):
                continue
            exact = _lattice(v, scale, gen, offset) or _float32(v, scale, gen)
            if exact is not None:
                return exact
    return Channel(MODE_RAW, raw=v.copy())


def _lattice(v: np.ndarray, scale: float, gen: float, offset: int) -> Channel | None:
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        r = np.round(v / (scale * gen) + offset)
    if not np.isfinite(r).all() or np.abs(r - offset).max(initial=0) >= LATTICE_LIMIT:
        return None
    ch = Channel(MODE_LATTICE, scale, gen, offset, r.astype(np.int64))
    return ch if same_bits(values(ch), v) else None


def _float32(v: np.ndarray, scale: float, gen: float) -> Channel | None:
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        f = ((v / gen) / scale).astype(np.float32)
    ch = Channel(MODE_FLOAT32, scale, gen, 0, float32_to_ordered(f))
    if not same_bits(values(ch), v):
        return None
    unique, index = np.unique(ch.ints, return_inverse=True)
    if len(unique) <= DICTIONARY_SHARE * len(v):
        as_dict = Channel(MODE_DICTIONARY, scale, gen, 0, index.astype(np.int64), unique)
        if _best_coding(as_dict)[3] + _dictionary_bits(unique) < _best_coding(ch)[3]:
            return as_dict
    return ch


def quantised_channel(v: np.ndarray, bound: float) -> Channel:
    """Lossy channel: every sample within ``bound`` (a lattice of step just under 2 * bound)."""
    v = np.asarray(v, dtype=np.float64)
    if not np.isfinite(v).all():
        return Channel(MODE_RAW, raw=v.copy())  # non-finite samples are kept as they are
    step = 2.0 * bound
    for _ in range(BOUND_RETRIES):
        r = np.round(v / step)
        if np.abs(r).max(initial=0) >= LATTICE_LIMIT:
            raise ValueError("the analog error bound is too small for the channel's range")
        ch = Channel(MODE_LATTICE, step, 1.0, 0, r.astype(np.int64))
        if np.abs(values(ch) - v).max(initial=0) <= bound:
            return ch
        step *= 1 - BOUND_SHRINK  # float rounding put a sample a few ulps over the bound
    raise ValueError("the analog error bound cannot be met in floating point")


def _wrap(x: np.ndarray) -> np.ndarray:
    """x modulo 2**32, as a signed 32-bit value."""
    return ((x + _HALF) % _WRAP) - _HALF


def residuals(r: np.ndarray, order: int) -> np.ndarray:
    """r minus its order-``order`` prediction (``order`` differences from 0), wrapped to 32 bits."""
    e = np.asarray(r, dtype=np.int64)
    for _ in range(order):
        e = np.diff(e, prepend=0)
    return _wrap(e)


def integrate(e: np.ndarray, order: int) -> np.ndarray:
    """Inverse of :func:`residuals`."""
    r = np.asarray(e, dtype=np.int64)
    for _ in range(order):
        r = _wrap(np.cumsum(r))
    return r


def _shuffle(data: np.ndarray) -> bytes:
    """Byte planes of little-endian values, one plane after the other."""
    raw = np.ascontiguousarray(data).view(np.uint8).reshape(-1, data.dtype.itemsize)
    return raw.T.tobytes()


def _unshuffle(blob: bytes, dtype: np.dtype, n: int) -> np.ndarray:
    planes = np.frombuffer(blob, dtype=np.uint8).reshape(dtype.itemsize, n)
    return planes.T.copy().view(dtype).ravel()


def _zstd(blob: bytes) -> bytes:
    return zstandard.ZstdCompressor(level=_ZSTD_LEVEL).compress(blob)


def _best_coding(ch: Channel) -> tuple[int, int, np.ndarray, float, int]:
    """(order, coding, residuals, bytes, table) of the cheapest way to code ``ch.ints``."""
    best = None
    for order in ORDERS:
        e = residuals(ch.ints, order)
        if np.abs(e).max(initial=0) > MAX_MAGNITUDE:
            continue
        t = best_table(e)
        size = cost_bits(e, t) / 8
        if best is None or size < best[3]:
            best = (order, CODING_TOKENS, e, size, t)
    for order in ORDERS:
        e = residuals(ch.ints, order).astype(_I32)
        size = len(_zstd(_shuffle(e)))
        if best is None or size < best[3]:
            best = (order, CODING_ZSTD, e.astype(np.int64), size, FIXED_TABLE)
    return best


def _dictionary_bits(unique: np.ndarray) -> float:
    d = np.diff(unique, prepend=0)
    return cost_bits(d, best_table(d)) / 8 if np.abs(d).max(initial=0) <= MAX_MAGNITUDE else np.inf


def write_block(channels: list[Channel], n_samples: int) -> bytes:
    """Serialise channels of ``n_samples`` samples each."""
    w = ByteWriter()
    w.varint(len(channels))
    w.varint(n_samples)
    plans = []
    for ch in channels:
        w.u8(ch.mode)
        w.f64(ch.scale)
        w.f64(ch.gen)
        w.i64(ch.offset)
        plans.append(None if ch.mode == MODE_RAW else _best_coding(ch))
    s = SymbolWriter()
    s.add([p[0] if p else 0 for p in plans], FIXED_TABLE)
    s.add([p[1] if p else CODING_ZSTD for p in plans], FIXED_TABLE)
    s.add([p[4] if p else FIXED_TABLE for p in plans], FIXED_TABLE)
    s.add([len(ch.dictionary) for ch in channels], FIXED_TABLE)
    dict_deltas = [np.diff(ch.dictionary, prepend=0) for ch in channels if ch.mode == MODE_DICTIONARY]
    s.add([best_table(d) for d in dict_deltas], FIXED_TABLE)
    for d in dict_deltas:
        s.add(d, best_table(d))
    for p in plans:
        if p and p[1] == CODING_TOKENS:
            s.add(p[2], p[4])
    w.raw(s.getvalue())
    for ch, p in zip(channels, plans, strict=True):
        if p is None:
            blob = _zstd(_shuffle(ch.raw.astype(_F64)))
        elif p[1] == CODING_ZSTD:
            blob = _zstd(_shuffle(p[2].astype(_I32)))
        else:
            continue
        w.varint(len(blob))
        w.raw(blob)
    return w.getvalue()


def read_block(
    r: ByteReader, expected_channels: int | None = None, expected_samples: int | None = None, file_size: int = 0
) -> list[Channel]:
    """Parse a channel block written by :func:`write_block`.

    Its samples are charged to the decode's symbol budget (:func:`entropy.symbol_budget`).
    """
    n_ch = r.varint("channel count", MAX_CHANNELS)
    n_samples = r.varint("samples per channel", MAX_SAMPLES)
    charge(n_ch * n_samples, r, "channel samples")
    if expected_channels is not None and n_ch != expected_channels:
        raise r.error(f"{n_ch} channels, expected {expected_channels}")
    if expected_samples is not None and n_samples != expected_samples:
        raise r.error(f"{n_samples} samples per channel, expected {expected_samples}")
    channels = []
    for _ in range(n_ch):
        mode = r.u8("channel mode")
        if mode not in MODES:
            raise r.error(f"unknown channel mode {mode}")
        channels.append(
            Channel(mode, r.finite("channel scale"), r.finite("channel gen scale"), r.i64("channel offset"))
        )
    s = SymbolReader(r)
    orders = s.read(n_ch, FIXED_TABLE, "prediction orders")
    codings = s.read(n_ch, FIXED_TABLE, "channel codings")
    tables = s.read(n_ch, FIXED_TABLE, "channel tables")
    dict_sizes = s.read(n_ch, FIXED_TABLE, "dictionary sizes")
    if n_ch and (
        orders.min() < 0
        or orders.max() > max(ORDERS)
        or codings.min() < 0
        or codings.max() > CODING_ZSTD
        or tables.min() < 0
        or tables.max() >= N_TABLES
        or dict_sizes.min() < 0
        or dict_sizes.max() > n_samples
    ):
        raise r.error("bad channel order, coding, table or dictionary size")
    is_dict = [ch.mode == MODE_DICTIONARY for ch in channels]
    if any(bool(d) != bool(n) for d, n in zip(is_dict, dict_sizes, strict=True)):
        raise r.error("dictionary size given for a channel that is not a dictionary (or missing)")
    dict_tables = s.read(sum(is_dict), FIXED_TABLE, "dictionary tables")
    dt = iter(dict_tables)
    for ch, size in zip(channels, dict_sizes, strict=True):
        if ch.mode == MODE_DICTIONARY:
            ch.dictionary = integrate(s.read(int(size), int(next(dt)), "dictionary"), 1)
    for ch, order, coding, t in zip(channels, orders, codings, tables, strict=True):
        if ch.mode != MODE_RAW and coding == CODING_TOKENS:
            ch.ints = integrate(s.read(n_samples, int(t), "channel residuals"), int(order))
    s.finish("channel symbols")
    for ch, order, coding in zip(channels, orders, codings, strict=True):
        if ch.mode == MODE_RAW:
            ch.raw = _read_zstd(r, _F64, n_samples)
        elif coding == CODING_ZSTD:
            ch.ints = integrate(_read_zstd(r, _I32, n_samples).astype(np.int64), int(order))
        if ch.mode == MODE_DICTIONARY and ch.ints.size and (ch.ints.min() < 0 or ch.ints.max() >= len(ch.dictionary)):
            raise r.error("dictionary index out of range")
    r.expect_end("channel block")
    return channels


def _read_zstd(r: ByteReader, dtype: np.dtype, n: int) -> np.ndarray:
    size = r.varint("compressed channel size", r.remaining())
    offset = r.offset
    blob = decompress_exact(
        bytes(r.take(size, "channel data")), n * dtype.itemsize, "channel data", offset=offset, chunk=r.chunk
    )
    return _unshuffle(blob, dtype, n)
