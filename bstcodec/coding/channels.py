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
shuffled and zstd-compressed; or (format 5.0, modes 0 and 1) the channel's int32
integers or float32 values are a pcodec standalone file, whose float modes find
the lattices (values near k times a quantum, plus an offset) that ADC counts
scaled to volts make. Whichever is smallest codes the channel.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from ..errors import UnsupportedError
from ..format.binary import ByteReader, ByteWriter, compress, decompress_exact
from .entropy import FIXED_TABLE, MAX_MAGNITUDE, N_TABLES, SymbolReader, SymbolWriter, best_table, charge, cost_bits

MODE_LATTICE = 0
MODE_FLOAT32 = 1
MODE_RAW = 2
MODE_DICTIONARY = 3
MODES = (MODE_LATTICE, MODE_FLOAT32, MODE_RAW, MODE_DICTIONARY)
CODING_TOKENS = 0
CODING_ZSTD = 1
CODING_PCODEC = 2
CODINGS = (CODING_TOKENS, CODING_ZSTD, CODING_PCODEC)
#: The format major that added CODING_PCODEC and held channels (spec §12): blocks of earlier files
#: hold neither (and no hold reads).
HOLD_MAJOR = 5
#: Held channels (5.0): each integer stands for h consecutive samples, h = 2 .. MAX_HOLD (sample
#: and hold at a multiple of the channel's own rate); the encoder looks for the holds of HOLDS.
MAX_HOLD = 16
HOLDS = (4, 3, 2)  # (the largest first: groups of 4 are groups of 2 too)
#: The modes pcodec may code (their integers as int32, or their float32 values), the level it
#: compresses at (its highest), and the fewest samples worth a try (its header is about 30 bytes).
PCODEC_MODES = (MODE_LATTICE, MODE_FLOAT32)
PCODEC_LEVEL = 12
PCODEC_MIN_SAMPLES = 64
#: Temporal prediction orders tried per channel.
ORDERS = (0, 1, 2)
#: A float32 channel is tried as a dictionary when it has at most this share of distinct values.
DICTIONARY_SHARE = 0.5
_LOW_32 = (1 << 32) - 1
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
#: zstd trials: each order's residuals are compressed at this fast level first, and the smallest
#: at ``binary.ZSTD_LEVEL`` (about half an analog encode's time, for 0.1 % of its bytes).
ZSTD_PROBE_LEVEL = 1
_I32 = np.dtype("<i4")
#: A channel's header in a block (§12): u8 mode, f64 scale, f64 gen, i64 offset, packed.
_HEADER = np.dtype([("mode", "u1"), ("scale", "<f8"), ("gen", "<f8"), ("offset", "<i8")])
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
    #: Samples i and j share an integer when (i + phase) // hold == (j + phase) // hold (5.0): ``ints``
    #: holds every sample's, the block one per group (:func:`held_ints`).
    hold: int = 1
    phase: int = 0
    #: The cheapest coding of :func:`held_ints` (:func:`_best_coding`), found once.
    plan: Coding | None = field(default=None, repr=False, compare=False)

    @property
    def n_samples(self) -> int:
        return len(self.raw) if self.mode == MODE_RAW else len(self.ints)


def float32_to_ordered(f: np.ndarray) -> np.ndarray:
    """Order-preserving int64 of float32 bit patterns (-0.0 maps to -1, +0.0 to 0)."""
    bits = np.asarray(f, dtype=np.float32).view(np.uint32).astype(np.int64)
    return np.where(bits & _F32_SIGN, -(bits & _F32_MAGNITUDE) - 1, bits)


def ordered_to_float32(o: np.ndarray) -> np.ndarray:
    o = np.asarray(o, dtype=np.int64)
    return np.where(o < 0, (-(o + 1)) | _F32_SIGN, o).astype(np.uint32).view(np.float32)


def values(ch: Channel) -> np.ndarray:
    """The float64 samples a channel reproduces."""
    return block_values([ch], ch.n_samples)[0]


def block_values(chans: list[Channel], n_samples: int) -> np.ndarray:
    """The float64 samples of channels of ``n_samples`` each (C x N), every mode's channels at once.

    Sample i of a channel is (§12) ``((r[i] - offset) * scale) * gen`` (lattice) or
    ``(float64(float32(o[i])) * scale) * gen`` (float32; o the dictionary entry r[i] indexes for
    a dictionary), the same operations whether a channel is alone or among others.
    """
    out = np.empty((len(chans), n_samples), dtype=np.float64)
    modes = np.array([ch.mode for ch in chans], dtype=np.int64)
    for mode in MODES:
        rows = np.flatnonzero(modes == mode)
        if not rows.size:
            continue
        chosen = [chans[i] for i in rows]
        every = rows.size == len(chans)  # (usually: a recording's analogs share one storage)
        if mode == MODE_RAW:
            out[rows] = np.stack([ch.raw for ch in chosen])
            continue
        ints = np.stack([ch.dictionary[ch.ints] if mode == MODE_DICTIONARY else ch.ints for ch in chosen])
        ints = ints.astype(np.int64, copy=False)
        scale = np.array([ch.scale for ch in chosen], dtype=np.float64)[:, None]
        gen = np.array([ch.gen for ch in chosen], dtype=np.float64)[:, None]
        if mode == MODE_LATTICE:
            ints -= np.array([ch.offset for ch in chosen], dtype=np.int64)[:, None]
            samples = ints.astype(np.float64)
        else:
            samples = ordered_to_float32(ints).astype(np.float64)
        samples *= scale
        samples *= gen
        if every:
            return samples
        out[rows] = samples
    return out


def same_bits(a: np.ndarray, b: np.ndarray) -> bool:
    """Bit-for-bit equality of float64 arrays (tells -0.0 from 0.0)."""
    return a.shape == b.shape and bool(
        np.array_equal(np.asarray(a, np.float64).view(np.uint64), np.asarray(b, np.float64).view(np.uint64))
    )


def coded_channel(v: np.ndarray, candidates: list[tuple[float, float, int]]) -> Channel:
    """The channel the encoder writes for ``v``: :func:`fit_channel`'s representation, held where
    its samples come in groups (:func:`find_hold`), or for a float32 channel with few distinct
    values its dictionary form when that codes smaller."""
    ch = fit_channel(v, candidates)
    if ch.mode == MODE_RAW:
        return ch
    ch.hold, ch.phase = find_hold(ch.ints)
    if ch.mode != MODE_FLOAT32:
        return ch
    unique, index = np.unique(ch.ints, return_inverse=True)
    if len(unique) <= DICTIONARY_SHARE * len(v):
        as_dict = Channel(MODE_DICTIONARY, ch.scale, ch.gen, 0, index.astype(np.int64), unique, hold=ch.hold)
        as_dict.phase = ch.phase
        if _best_coding(as_dict).size + _dictionary_bits(unique) < _best_coding(ch).size:
            return as_dict
    return ch


def groups(n: int, hold: int, phase: int) -> np.ndarray:
    """The group of each of ``n`` samples held ``hold`` at ``phase``: (i + phase) // hold."""
    return (np.arange(n, dtype=np.int64) + phase) // hold


def group_count(n: int, hold: int, phase: int) -> int:
    """How many integers a held channel of ``n`` samples stores."""
    return 0 if n == 0 else (n - 1 + phase) // hold + 1


def find_hold(ints: np.ndarray) -> tuple[int, int]:
    """(hold, phase) of the first of HOLDS at which ``ints`` come in equal groups, else (1, 0).

    A channel resampled by sample and hold repeats each sample h times; a constant channel
    is not held (it costs nothing as it is).
    """
    n = len(ints)
    same = ints[1:] == ints[:-1]
    if n < 2 * max(HOLDS) or same.all():
        return 1, 0
    for h in HOLDS:
        if same.mean() < (h - 1) / h - 1 / n:  # (too few repeats for groups of h)
            continue
        for p in range(h):
            starts = np.flatnonzero(np.diff(groups(n, h, p))) + 1  # where each group but the first begins
            inside = np.ones(n - 1, dtype=bool)
            inside[starts - 1] = False  # sample i - 1 -> i crosses into a new group
            if same[inside].all():
                return h, p
    return 1, 0


def held_ints(ch: Channel) -> np.ndarray:
    """The integers the block stores of ``ch``: one per group of held samples."""
    if ch.hold == 1:
        return ch.ints
    n = len(ch.ints)
    first = np.concatenate([[0], np.flatnonzero(np.diff(groups(n, ch.hold, ch.phase))) + 1])
    return ch.ints[first]


def fit_channel(v: np.ndarray, candidates: list[tuple[float, float, int]]) -> Channel:
    """The first exact representation of ``v`` among lattice and float32 candidates, else raw
    (what a C3D writer needs; :func:`coded_channel` also weighs a dictionary).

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
    return ch if same_bits(values(ch), v) else None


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
    """x modulo 2**32, as a signed 32-bit value (int64): ``((x + 2**31) mod 2**32) - 2**31``, from
    the low 32 bits read as two's complement (no division)."""
    return (np.asarray(x, dtype=np.int64) & _LOW_32).astype(np.uint32).view(np.int32).astype(np.int64)


def residuals(r: np.ndarray, order: int) -> np.ndarray:
    """r minus its order-``order`` prediction (``order`` differences from 0), wrapped to 32 bits."""
    e = np.asarray(r, dtype=np.int64)
    for _ in range(order):
        e = np.diff(e, prepend=0)
    return _wrap(e)


def integrate(e: np.ndarray, order: int) -> np.ndarray:
    """Inverse of :func:`residuals`, along the last axis (each row of a 2-D ``e`` is a channel).

    The running sums are taken modulo 2**32 in uint32, where they wrap by definition, which is
    ``wrap`` of the int64 sums; the result is read back as signed.
    """
    r = np.asarray(e, dtype=np.int64)
    if not order:
        return r
    low = r.astype(np.uint32)  # r modulo 2**32
    for _ in range(order):
        low = np.cumsum(low, axis=-1, dtype=np.uint32)
    return low.view(np.int32).astype(np.int64)


def _shuffle(data: np.ndarray) -> bytes:
    """Byte planes of little-endian values, one plane after the other."""
    raw = np.ascontiguousarray(data).view(np.uint8).reshape(-1, data.dtype.itemsize)
    return raw.T.tobytes()


def _unshuffle(blob: bytes, dtype: np.dtype, n: int) -> np.ndarray:
    planes = np.frombuffer(blob, dtype=np.uint8).reshape(dtype.itemsize, n)
    return planes.T.copy().view(dtype).ravel()


class Coding(NamedTuple):
    """How a channel's integers are coded: prediction order, tokens or zstd, the residuals, the
    bytes they take, the token table, and for zstd the compressed frame."""

    order: int
    coding: int
    residuals: np.ndarray
    size: float
    table: int
    frame: bytes | None = None


def _best_coding(ch: Channel) -> Coding:
    """The cheapest way to code ``ch.ints`` (tokens at every order; zstd at the order a fast probe
    finds best), kept on the channel: a channel compared as a dictionary is coded later."""
    if ch.plan is not None:
        return ch.plan
    ints = held_ints(ch)
    trials = [(order, residuals(ints, order)) for order in ORDERS]
    best = _pcodec_coding(ch.mode, ints)
    for order, e in trials:
        if np.abs(e).max(initial=0) > MAX_MAGNITUDE:
            continue
        t = best_table(e)
        size = cost_bits(e, t) / 8
        if best is None or size < best.size:
            best = Coding(order, CODING_TOKENS, e, size, t)
    shuffled = [_shuffle(e.astype(_I32)) for _, e in trials]
    pick = min(range(len(trials)), key=lambda i: len(compress(shuffled[i], ZSTD_PROBE_LEVEL)))
    frame = compress(shuffled[pick])
    if best is None or len(frame) < best.size:
        order, e = trials[pick]
        best = Coding(order, CODING_ZSTD, e, len(frame), FIXED_TABLE, frame)
    ch.plan = best
    return best


def _pcodec_coding(mode: int, ints: np.ndarray) -> Coding | None:
    """A channel's (held) integers as a pcodec standalone file: int32 (mode 0) or their float32
    values (mode 1); None for another mode, too few samples, or values pcodec would not give back
    bit for bit."""
    if mode not in PCODEC_MODES or len(ints) < PCODEC_MIN_SAMPLES:
        return None
    if mode == MODE_LATTICE and np.abs(ints).max() >= 1 << 31:
        return None
    try:  # (imported where a channel is coded: a decode of other files never loads it)
        import pcodec
        import pcodec.standalone
    except ImportError:  # (a core dependency; without it the other codings still work)
        return None
    words = ints.astype(np.int32) if mode == MODE_LATTICE else ordered_to_float32(ints)
    frame = pcodec.standalone.simple_compress(words, pcodec.ChunkConfig(compression_level=PCODEC_LEVEL))
    again = np.empty_like(words)
    progress = pcodec.standalone.simple_decompress_into(frame, again)
    if progress.n_processed != len(words) or again.view(np.uint32).tobytes() != words.view(np.uint32).tobytes():
        return None
    return Coding(0, CODING_PCODEC, ints, len(frame), FIXED_TABLE, frame)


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
    s.add([p.order if p else 0 for p in plans], FIXED_TABLE)
    s.add([p.coding if p else CODING_ZSTD for p in plans], FIXED_TABLE)
    s.add([p.table if p else FIXED_TABLE for p in plans], FIXED_TABLE)
    s.add([len(ch.dictionary) for ch in channels], FIXED_TABLE)
    holds = np.array([ch.hold - 1 for ch in channels], dtype=np.int64)
    phases = np.array([ch.phase for ch in channels], dtype=np.int64)
    t_hold = best_table(np.concatenate([holds, phases]))
    s.add([t_hold], FIXED_TABLE)
    s.add(holds, t_hold)
    s.add(phases, t_hold)
    dict_deltas = [np.diff(ch.dictionary, prepend=0) for ch in channels if ch.mode == MODE_DICTIONARY]
    s.add([best_table(d) for d in dict_deltas], FIXED_TABLE)
    for d in dict_deltas:
        s.add(d, best_table(d))
    for p in plans:
        if p and p.coding == CODING_TOKENS:
            s.add(p.residuals, p.table)
    w.raw(s.getvalue())
    for ch, p in zip(channels, plans, strict=True):
        if p is None:
            blob = compress(_shuffle(ch.raw.astype(_F64)))
        elif p.coding in (CODING_ZSTD, CODING_PCODEC):
            blob = p.frame  # the frame the comparison compressed
        else:
            continue
        w.varint(len(blob))
        w.raw(blob)
    return w.getvalue()


def read_block(
    r: ByteReader,
    expected_channels: int | None = None,
    expected_samples: int | None = None,
    file_size: int = 0,
    major: int = HOLD_MAJOR,
    whole_words: bool = False,
) -> list[Channel]:
    """Parse a channel block written by :func:`write_block`, of a file of format ``major`` (before
    HOLD_MAJOR: no hold reads, no pcodec; ``whole_words``: its symbol block's, spec §3). The channels
    come back unheld (``ints`` per sample).

    Its samples are charged to the decode's symbol budget (:func:`entropy.symbol_budget`).
    """
    n_ch = r.varint("channel count", MAX_CHANNELS)
    n_samples = r.varint("samples per channel", MAX_SAMPLES)
    charge(n_ch * n_samples, r, "channel samples")
    if expected_channels is not None and n_ch != expected_channels:
        raise r.error(f"{n_ch} channels, expected {expected_channels}")
    if expected_samples is not None and n_samples != expected_samples:
        raise r.error(f"{n_samples} samples per channel, expected {expected_samples}")
    channels = _read_headers(r, n_ch)
    s = SymbolReader(r, whole_words)
    orders = s.read(n_ch, FIXED_TABLE, "prediction orders")
    codings = s.read(n_ch, FIXED_TABLE, "channel codings")
    tables = s.read(n_ch, FIXED_TABLE, "channel tables")
    dict_sizes = s.read(n_ch, FIXED_TABLE, "dictionary sizes")
    allowed = CODINGS if major >= HOLD_MAJOR else (CODING_TOKENS, CODING_ZSTD)
    if n_ch and (
        orders.min() < 0
        or orders.max() > max(ORDERS)
        or not np.isin(codings, allowed).all()
        or tables.min() < 0
        or tables.max() >= N_TABLES
        or dict_sizes.min() < 0
        or dict_sizes.max() > n_samples
    ):
        raise r.error("bad channel order, coding, table or dictionary size")
    holds, phases = np.ones(n_ch, dtype=np.int64), np.zeros(n_ch, dtype=np.int64)
    if major >= HOLD_MAJOR:
        t_hold = int(s.read(1, FIXED_TABLE, "channel hold table")[0])
        if not 0 <= t_hold < N_TABLES:
            raise r.error("bad channel hold table")
        holds = s.read(n_ch, t_hold, "channel holds") + 1
        phases = s.read(n_ch, t_hold, "channel hold phases")
        if n_ch and (holds.min() < 1 or holds.max() > MAX_HOLD or phases.min() < 0 or (phases >= holds).any()):
            raise r.error(f"bad channel hold (1 .. {MAX_HOLD}) or phase (below the hold)")
    modes = np.array([ch.mode for ch in channels], dtype=np.int64)
    if ((modes == MODE_RAW) & (holds > 1)).any():
        raise r.error("a raw channel cannot be held")
    by_pcodec = (codings == CODING_PCODEC) & (modes != MODE_RAW)
    if (by_pcodec & ~np.isin(modes, PCODEC_MODES)).any() or (orders[by_pcodec] != 0).any():
        raise r.error("pcodec codes a lattice or float32 channel at prediction order 0 only")
    is_dict = modes == MODE_DICTIONARY
    if (is_dict != (dict_sizes > 0)).any():
        raise r.error("dictionary size given for a channel that is not a dictionary (or missing)")
    stored = np.array([group_count(n_samples, int(h), int(p)) for h, p in zip(holds, phases, strict=True)])
    dict_tables = s.read(int(is_dict.sum()), FIXED_TABLE, "dictionary tables")
    dicts = np.flatnonzero(is_dict)
    coded = np.flatnonzero((modes != MODE_RAW) & (codings == CODING_TOKENS))
    # The dictionaries, then the token-coded channels' residuals: consecutive reads, one kernel call.
    counts = np.concatenate([dict_sizes[dicts], stored[coded]]).astype(np.int64)
    read = s.read_many(counts, np.concatenate([dict_tables, tables[coded]]), "dictionaries and channel residuals")
    dict_total = int(dict_sizes[dicts].sum())
    if len(dicts):
        deltas = np.split(read[:dict_total], np.cumsum(dict_sizes[dicts])[:-1])
        for i, d in zip(dicts, deltas, strict=True):
            channels[i].dictionary = integrate(d, 1)
    split = np.split(read[dict_total:], np.cumsum(stored[coded])[:-1]) if len(coded) else []
    rows = dict(zip(coded, split, strict=True))
    s.finish("channel symbols")
    for i in range(n_ch):
        if modes[i] == MODE_RAW:
            channels[i].raw = _read_zstd(r, _F64, n_samples)
        elif codings[i] == CODING_ZSTD:
            rows[i] = _read_zstd(r, _I32, int(stored[i]))
        elif codings[i] == CODING_PCODEC:
            channels[i].ints = _read_pcodec(r, modes[i], int(stored[i]))
    r.expect_end("channel block")
    _integrate_rows(channels, rows, orders, stored)
    for i in np.flatnonzero(holds > 1):
        channels[i].ints = channels[i].ints[groups(n_samples, int(holds[i]), int(phases[i]))]
    for i in dicts:
        ch = channels[i]
        if ch.ints.size and (ch.ints.min() < 0 or ch.ints.max() >= len(ch.dictionary)):
            raise r.error("dictionary index out of range")
    return channels


def _integrate_rows(channels: list[Channel], rows: dict, orders: np.ndarray, stored: np.ndarray) -> None:
    """Each channel's integers from its residuals in ``rows``: the channels of one prediction order
    and one length integrated at once (usually all of a recording's)."""
    index = np.array(sorted(rows), dtype=np.int64)
    for order in ORDERS:
        for length in np.unique(stored[index]) if index.size else ():
            picked = index[(orders[index] == order) & (stored[index] == length)]
            if not picked.size:
                continue
            ints = integrate(np.stack([rows[i] for i in picked]).reshape(len(picked), int(length)), order)
            for i, row in zip(picked, ints, strict=True):
                channels[i].ints = row


def _read_headers(r: ByteReader, n_ch: int) -> list[Channel]:
    """The channels' headers (mode, scale, gen, offset): one array read when they are all well
    formed, else one by one, which raises at the first bad field as the format's order has it."""
    size = n_ch * _HEADER.itemsize
    if size <= r.remaining():
        start = r.offset
        head = np.frombuffer(r.take(size, "channel headers"), dtype=_HEADER)
        if np.isin(head["mode"], MODES).all() and np.isfinite(head["scale"]).all() and np.isfinite(head["gen"]).all():
            return [Channel(int(m), float(sc), float(g), int(o)) for m, sc, g, o in head.tolist()]
        r = ByteReader(head.tobytes(), start, r.chunk)  # the same bytes, to say which field is bad
    return [_read_header(r) for _ in range(n_ch)]


def _read_header(r: ByteReader) -> Channel:
    mode = r.u8("channel mode")
    if mode not in MODES:
        raise r.error(f"unknown channel mode {mode}")
    return Channel(mode, r.finite("channel scale"), r.finite("channel gen scale"), r.i64("channel offset"))


def _read_pcodec(r: ByteReader, mode: int, n: int) -> np.ndarray:
    """A pcodec-coded channel's integers: exactly ``n`` int32 (mode 0) or float32 values (mode 1)."""
    size = r.varint("compressed channel size", r.remaining())
    offset = r.offset
    blob = bytes(r.take(size, "channel data"))
    try:
        import pcodec.standalone
    except ImportError as exc:
        raise UnsupportedError("this file's analog or point channels need pcodec: pip install 'pcodec>=1.1'") from exc

    words = np.empty(n, dtype=np.int32 if mode == MODE_LATTICE else np.float32)  # (pcodec writes into it: bounded)
    try:
        progress = pcodec.standalone.simple_decompress_into(blob, words)
        complete = progress.n_processed == n and progress.finished
    except BaseException as exc:  # RuntimeError, TypeError, or a Rust panic (pyo3's PanicException)
        if isinstance(exc, (KeyboardInterrupt, SystemExit, GeneratorExit)):
            raise
        raise r.error(f"pcodec channel data at byte {offset}: {exc}") from exc
    if not complete:
        raise r.error(f"pcodec channel data at byte {offset} does not hold exactly {n} values")
    return words.astype(np.int64) if mode == MODE_LATTICE else float32_to_ordered(words)


def _read_zstd(r: ByteReader, dtype: np.dtype, n: int) -> np.ndarray:
    size = r.varint("compressed channel size", r.remaining())
    offset = r.offset
    blob = decompress_exact(
        bytes(r.take(size, "channel data")), n * dtype.itemsize, "channel data", offset=offset, chunk=r.chunk
    )
    return _unshuffle(blob, dtype, n)
