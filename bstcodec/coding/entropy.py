"""Entropy coding of integer streams: tokens, frozen tables, rANS.

Every integer the format stores goes through one mechanism (``spec/bst-format.md``,
section "Symbol blocks"):

1. an integer q (|q| < 2**31) becomes a *token* (0..138) and up to 29 *extra
   bits*: small magnitudes have a token each, larger ones a half-octave class;
2. each value is coded with one of 96 frozen token tables (two-sided geometric
   distributions of increasing scale, ``data/token_weights.csv``); the encoder
   picks the table per group of values and stores its index;
3. a token is coded as a *zero flag* (binary, with the table's probability of
   0) and, when non-zero, as a token of the table's non-zero part: a binary
   decision is about 3x cheaper to decode than one among 139 tokens, and most
   coefficients are 0;
4. flags and tokens go through one rANS stream per symbol block (64-bit state,
   32-bit words, 24-bit probabilities: the streams of constriction's ``AnsCoder``,
   coded by the compiled loops of :mod:`bstcodec.coding.kernels`, or for a small file's reads
   by :mod:`bstcodec.coding.interpreted`), extra bits through a plain MSB-first bit stream.

The module is longer than most (about 650 lines) because it is one idea seen from both sides:
the tokens and tables, the writer that codes with them and the reader that decodes them, whose
layouts must agree value for value; split, each half would import the other's private layout.
"""

from __future__ import annotations

import contextlib
import contextvars
import functools
import sys
from pathlib import Path

import numpy as np

from ..format.binary import ByteReader, ByteWriter

#: Magnitudes up to this value have their own token.
DIRECT_MAX = 15
#: First and last octave k of the class tokens: class values lie in [2**k, 2**(k+1)).
CLASS_FIRST_OCTAVE = 4
CLASS_LAST_OCTAVE = 30
#: Each octave is split in two classes (its lower and upper half).
CLASSES_PER_OCTAVE = 2
N_CLASSES = CLASSES_PER_OCTAVE * (CLASS_LAST_OCTAVE - CLASS_FIRST_OCTAVE + 1)
FIRST_CLASS_TOKEN = 1 + 2 * DIRECT_MAX
N_TOKENS = FIRST_CLASS_TOKEN + 2 * N_CLASSES
#: Largest magnitude a symbol can carry.
MAX_MAGNITUDE = 2 ** (CLASS_LAST_OCTAVE + 1) - 1

#: Probabilities are integers out of 2**PRECISION_BITS (as in constriction's default ANS).
PRECISION_BITS = 24
N_TABLES = 96
TABLES_PER_OCTAVE = 4
#: Table t has Laplace scale 2 ** ((t - SCALE_OFFSET) / TABLES_PER_OCTAVE) quantiser steps.
SCALE_OFFSET = 24
#: A broad table (scale 64) used for header-like values in symbol blocks.
FIXED_TABLE = SCALE_OFFSET + 6 * TABLES_PER_OCTAVE

TABLE_FILE = Path(__file__).resolve().parents[1] / "data" / "token_weights.csv"

_WORD_BYTES = 4
_BITS_PER_BYTE = 8


def token_ranges() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return, per token, the magnitude range [lo, hi) it stands for and its sign (+1/-1/0)."""
    lo = np.zeros(N_TOKENS, dtype=np.float64)
    hi = np.ones(N_TOKENS, dtype=np.float64)
    sign = np.zeros(N_TOKENS, dtype=np.int64)
    m = np.arange(1, DIRECT_MAX + 1)
    for s, offset in ((1, -1), (-1, 0)):
        lo[2 * m + offset] = m
        hi[2 * m + offset] = m + 1
        sign[2 * m + offset] = s
    c = np.arange(N_CLASSES)
    k = CLASS_FIRST_OCTAVE + c // CLASSES_PER_OCTAVE
    start = 2.0**k + (c % CLASSES_PER_OCTAVE) * 2.0 ** (k - 1)
    for s, offset in ((1, 0), (-1, 1)):
        tok = FIRST_CLASS_TOKEN + 2 * c + offset
        lo[tok] = start
        hi[tok] = start + 2.0 ** (k - 1)
        sign[tok] = s
    return lo, hi, sign


def _extra_bits_per_token() -> np.ndarray:
    widths = np.zeros(N_TOKENS, dtype=np.int64)
    c = np.arange(N_CLASSES)
    k = CLASS_FIRST_OCTAVE + c // CLASSES_PER_OCTAVE
    widths[FIRST_CLASS_TOKEN + 2 * c] = k - 1
    widths[FIRST_CLASS_TOKEN + 2 * c + 1] = k - 1
    return widths


EXTRA_BITS = _extra_bits_per_token()
_CLASS_BASE = token_ranges()[0].astype(np.int64)
_TOKEN_SIGN = token_ranges()[2]
#: Value of each token with zero extra bits (sign included).
_SIGNED_BASE = _TOKEN_SIGN * _CLASS_BASE
#: Integers q with |q| < TOKEN_LOOKUP are tokenized by a lookup in _TOKEN_OF[q + TOKEN_LOOKUP].
TOKEN_LOOKUP = 1 << 12


def magnitude_class(m: np.ndarray) -> np.ndarray:
    """Class of non-negative integers: m itself up to DIRECT_MAX, then two per octave.

    For m >= 2**CLASS_FIRST_OCTAVE with k = floor(log2 m) and h the bit below the
    leading one, the class is DIRECT_MAX + 1 + 2 * (k - CLASS_FIRST_OCTAVE) + h.
    """
    m = np.asarray(m, dtype=np.int64)
    cls = m.copy()
    big = m > DIRECT_MAX
    if big.any():
        mb = m[big]
        k = np.frexp(mb.astype(np.float64))[1].astype(np.int64) - 1
        half = (mb >> (k - 1)) & 1
        cls[big] = DIRECT_MAX + 1 + CLASSES_PER_OCTAVE * (k - CLASS_FIRST_OCTAVE) + half
    return cls


def _token_lookup() -> np.ndarray:
    q = np.arange(-TOKEN_LOOKUP + 1, TOKEN_LOOKUP)
    tokens = 2 * magnitude_class(np.abs(q)) - 1 + (q < 0)
    tokens[q == 0] = 0
    return np.concatenate([[0], tokens])  # index 0 (q = -TOKEN_LOOKUP) is never used


_TOKEN_OF = _token_lookup()


def tokenize(values: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Split integers into tokens and the extra-bit values of their classes.

    The token of q is 0 for q = 0, else 2 * magnitude_class(|q|) - 1 + (q < 0).
    """
    q = np.asarray(values, dtype=np.int64)
    tokens = tokens_of(q)
    return tokens, np.abs(q) - _CLASS_BASE[tokens]


def tokens_of(values: np.ndarray) -> np.ndarray:
    """The tokens of :func:`tokenize` alone."""
    q = np.asarray(values, dtype=np.int64)
    if not q.size:
        return np.zeros(q.shape, dtype=np.int64)
    lowest, highest = int(q.min()), int(q.max())
    if max(-lowest, highest) > MAX_MAGNITUDE:
        raise ValueError(f"symbol magnitude {max(-lowest, highest)} exceeds {MAX_MAGNITUDE}")
    tokens = np.take(_TOKEN_OF, q + TOKEN_LOOKUP, mode="clip")  # a table lookup; |q| >= TOKEN_LOOKUP clip
    if highest >= TOKEN_LOOKUP or lowest <= -TOKEN_LOOKUP:  # the class formula for the few large ones
        big = np.flatnonzero((q >= TOKEN_LOOKUP) | (q <= -TOKEN_LOOKUP))
        tokens[big] = 2 * magnitude_class(np.abs(q[big])) - 1 + (q[big] < 0)
    return tokens


def detokenize(tokens: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """Inverse of :func:`tokenize`."""
    return _TOKEN_SIGN[tokens] * (_CLASS_BASE[tokens] + extra)


@functools.cache
def weights() -> np.ndarray:
    """The (N_TABLES, N_TOKENS) integer weights; frequency = weight + 1."""
    table = np.loadtxt(TABLE_FILE, delimiter=",", dtype=np.int64)
    assert table.shape == (N_TABLES, N_TOKENS)
    assert (table.sum(axis=1) == 2**PRECISION_BITS - N_TOKENS).all()
    return table


def frequencies() -> np.ndarray:
    """(N_TABLES, N_TOKENS) token frequencies out of 2**PRECISION_BITS: weight + 1."""
    return weights() + 1


@functools.cache
def zero_frequencies() -> np.ndarray:
    """(N_TABLES, 2) frequencies of the zero flag: [token 0, any other token]."""
    f0 = frequencies()[:, 0]
    return np.stack([f0, (1 << PRECISION_BITS) - f0], axis=1)


@functools.cache
def nonzero_frequencies() -> np.ndarray:
    """(N_TABLES, N_TOKENS - 1) frequencies of tokens 1.. given a non-zero value.

    ``g[s] = (f[s] << 24) // (2**24 - f[0])``, the rounding deficit added to token 1
    (the most likely non-zero token), so that each row sums to 2**24.
    """
    f = frequencies()
    rest = (1 << PRECISION_BITS) - f[:, :1]
    g = (f[:, 1:] << PRECISION_BITS) // rest
    g[:, 0] += (1 << PRECISION_BITS) - g.sum(axis=1)
    return g


@functools.cache
def cost_table() -> np.ndarray:
    """Ideal cost in bits of each token under each table: its flag, its non-zero token, its extra bits."""
    flag = PRECISION_BITS - np.log2(zero_frequencies().astype(np.float64))
    cost = np.empty((N_TABLES, N_TOKENS))
    cost[:, 0] = flag[:, 0]
    cost[:, 1:] = flag[:, 1:] + PRECISION_BITS - np.log2(nonzero_frequencies().astype(np.float64))
    return cost + EXTRA_BITS[None, :]


@functools.cache
def token_costs() -> np.ndarray:
    """:func:`cost_table` transposed, C-contiguous (N_TOKENS, N_TABLES): a value's bits under neighbouring
    tables lie side by side, as the compiled loops that price one value under several tables read them."""
    return np.ascontiguousarray(cost_table().T)


@functools.cache
def coding_tables() -> tuple[np.ndarray, ...]:
    """What the rANS kernels code with (:func:`bstcodec.coding.kernels.decode_read`; the first three for
    :func:`bstcodec.coding.kernels.encode_runs`).

    The zero-flag frequencies (N_TABLES, 2), the non-zero token frequencies g
    (N_TABLES, N_TOKENS - 1) and their cumulative sums (N_TABLES, N_TOKENS), all
    uint64; per table, for each 2**(PRECISION_BITS - LOOKUP_BITS) cumulative values,
    the first non-zero token whose range reaches them (uint8); per token, its value
    without extra bits, its sign and its number of extra bits (int64).
    """
    from .kernels import LOOKUP_BITS

    zero = zero_frequencies().astype(np.uint64)
    freq = nonzero_frequencies().astype(np.uint64)
    cum = np.zeros((N_TABLES, freq.shape[1] + 1), dtype=np.uint64)
    np.cumsum(freq, axis=1, out=cum[:, 1:])
    starts = np.arange(1 << LOOKUP_BITS, dtype=np.uint64) << np.uint64(PRECISION_BITS - LOOKUP_BITS)
    lookup = np.stack([np.searchsorted(cum[t, 1:], starts, side="right") for t in range(N_TABLES)])
    return zero, freq, cum, lookup.astype(np.uint8), _SIGNED_BASE, _TOKEN_SIGN, EXTRA_BITS


def cost_bits(values: np.ndarray, tables: np.ndarray | int) -> float:
    """Ideal coded size in bits of ``values`` under the given tables."""
    return float(cost_table()[tables, tokens_of(values)].sum())


def best_tables(values: np.ndarray, groups: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray]:
    """Pick the cheapest table for each group of values.

    Parameters
    ----------
    values
        Integers to code.
    groups
        Group index (0..n_groups-1) of each value.
    n_groups
        Number of groups.

    Returns
    -------
    tables, bits
        Best table per group (``FIXED_TABLE`` for empty groups) and its cost in bits.
    """
    tokens = tokens_of(values)
    hist = np.bincount(np.asarray(groups, dtype=np.int64) * N_TOKENS + tokens, minlength=n_groups * N_TOKENS)
    cost = hist.reshape(n_groups, N_TOKENS).astype(np.float64) @ cost_table().T
    tables = np.argmin(cost, axis=1)
    tables[hist.reshape(n_groups, N_TOKENS).sum(axis=1) == 0] = FIXED_TABLE
    return tables, cost[np.arange(n_groups), tables]


def best_table(values: np.ndarray) -> int:
    """Cheapest single table for all of ``values``."""
    return int(best_tables(values, np.zeros(len(values), dtype=np.int64), 1)[0][0])


#: Fields are packed this many at a time (bounds the temporary arrays).
_FIELD_BATCH = 1 << 16


def _pack_bits(values: np.ndarray, widths: np.ndarray) -> bytes:
    """MSB-first concatenation of ``values[i]`` on ``widths[i]`` bits, zero-padded to a byte."""
    nz = widths > 0
    values, widths = values[nz], widths[nz]
    total = int(widths.sum())
    if total == 0:
        return b""
    bits = np.empty(total, dtype=np.uint8)
    pos = 0
    for a in range(0, len(widths), _FIELD_BATCH):
        v, w = values[a : a + _FIELD_BATCH], widths[a : a + _FIELD_BATCH]
        n = int(w.sum())
        field = np.repeat(np.arange(len(w)), w)
        within = np.arange(n) - (np.cumsum(w) - w)[field]
        bits[pos : pos + n] = (v[field] >> (w[field] - 1 - within)) & 1
        pos += n
    return np.packbits(bits).tobytes()


def stream_bytes(words: np.ndarray) -> bytes:
    """A symbol block's rANS words as it stores them (§3): ``varint n_bytes`` and their bytes, the last
    word's high zero bytes left out (the last word is not 0)."""
    from .interpreted import stream_of_words

    stream = stream_of_words(words)
    out = ByteWriter()
    out.varint(len(stream))
    out.raw(stream)
    return out.getvalue()


class SymbolWriter:
    """Collects groups of integers and serialises them as one symbol block.

    Values are decoded in the order groups were added; inside a group, by
    ascending table index, then by position (stable).
    """

    def __init__(self) -> None:
        self._run_tables: list[np.ndarray] = []  # per group: the table of each run, ascending
        self._run_sizes: list[np.ndarray] = []
        self._tokens: list[np.ndarray] = []  # per group: its tokens in decoding order
        self._extra: list[tuple[np.ndarray, np.ndarray]] = []

    def add(self, values: np.ndarray, tables: np.ndarray | int) -> None:
        """Append a group: ``values[i]`` is coded with ``tables[i]`` (or one table for all)."""
        values = np.asarray(values, dtype=np.int64).ravel()
        tables = np.asarray(tables).ravel()
        if tables.dtype != np.uint8:  # the coefficients' tables come as bytes: checked without a copy
            tables = tables.astype(np.int64)
        if tables.size not in (1, values.size):
            raise ValueError("expected one table index, or one per value")
        if values.size == 0:
            return
        lowest, highest = int(tables.min()), int(tables.max())
        if lowest < 0 or highest >= N_TABLES:
            raise ValueError("table index out of range")
        if lowest == highest:  # one run: nothing to reorder
            sorted_values = values
            counts = np.zeros(N_TABLES, dtype=np.int64)
            counts[lowest] = values.size
        else:
            from .kernels import group_by_table

            sorted_values, counts = group_by_table(values, tables.astype(np.uint8, copy=False), N_TABLES)
        tokens = tokens_of(sorted_values)
        used = np.flatnonzero(counts)
        self._run_tables.append(used)
        self._run_sizes.append(counts[used])
        self._tokens.append(tokens)
        classed = np.flatnonzero(tokens >= FIRST_CLASS_TOKEN)  # only class tokens have extra bits
        t = tokens[classed]
        self._extra.append((np.abs(sorted_values[classed]) - _CLASS_BASE[t], EXTRA_BITS[t]))

    def getvalue(self) -> bytes:
        """Return ``varint n_bytes | the rANS words (u32) as bytes, the last one's high zero bytes dropped |
        varint n_raw | raw bytes``."""
        from .kernels import encode_runs

        if self._tokens:
            run_tables = np.concatenate(self._run_tables).astype(np.int64)
            run_starts = np.concatenate([[0], np.cumsum(np.concatenate(self._run_sizes))]).astype(np.int64)
            tokens = np.concatenate(self._tokens).astype(np.int64)
            zero, freq, cum = coding_tables()[:3]
            words = encode_runs(run_tables, run_starts, tokens, zero, freq, cum).astype("<u4")
            raw = _pack_bits(np.concatenate([e for e, _ in self._extra]), np.concatenate([w for _, w in self._extra]))
        else:
            words, raw = np.zeros(0, dtype="<u4"), b""
        out = ByteWriter()
        out.raw(stream_bytes(words))
        out.varint(len(raw))
        out.raw(raw)
        return out.getvalue()


#: The symbols (and channel samples) a decode may read: per byte of the file, plus an allowance.
SYMBOLS_PER_FILE_BYTE = 1 << 10
SYMBOLS_ALLOWANCE = 1 << 20
_budget: contextvars.ContextVar[list[int] | None] = contextvars.ContextVar("symbol_budget", default=None)


@contextlib.contextmanager
def symbol_budget(file_size: int):
    """Inside the block, reads may decode at most SYMBOLS_PER_FILE_BYTE x file_size + SYMBOLS_ALLOWANCE values.

    A rANS stream can code millions of near-certain symbols in a few bytes, so
    declared counts alone do not bound the work a hostile file asks for.
    """
    if _budget.get() is not None:  # an outer decode already holds the budget
        yield
        return
    token = _budget.set([SYMBOLS_PER_FILE_BYTE * file_size + SYMBOLS_ALLOWANCE])
    try:
        yield
    finally:
        _budget.reset(token)


def charge(count: int, reader: ByteReader, what: str) -> None:
    """Spend ``count`` values of the current budget, or refuse the file."""
    left = _budget.get()
    if left is None:
        return
    if count > left[0]:
        raise reader.error(f"{what}: {count} values exceed what a file of this size can hold")
    left[0] -= count


#: The decoder every read uses: "python" (:func:`interpreted`), "compiled" (:func:`compiled`), or
#: None: chosen per read (:meth:`SymbolReader._pick`).
_decoder: contextvars.ContextVar[str | None] = contextvars.ContextVar("decoder", default=None)
#: The compiled decoder's module: once imported (numba loaded), every read uses it.
_COMPILED = f"{__package__}.kernels"
#: Reads are decoded in plain Python while numba is not loaded, until they total this many values in
#: the process: about what plain Python decodes in the time numba takes to import and load its decoder.
INTERPRETED_VALUES = 400_000
#: The values decoded in plain Python so far by :meth:`SymbolReader._pick`'s choice (a list: shared).
_interpreted_spent = [0]


@contextlib.contextmanager
def interpreted():
    """Inside the block, :class:`SymbolReader` decodes in plain Python (:mod:`bstcodec.coding.interpreted`)
    instead of the compiled kernels, except a segment's coefficients (:meth:`SymbolReader.read_bands`):
    for a command that reads only a file's head (``bstc info``), which then neither imports numba nor
    loads the kernels from their cache, half a second of a short command."""
    token = _decoder.set("python")
    try:
        yield
    finally:
        _decoder.reset(token)


@contextlib.contextmanager
def compiled():
    """Inside the block, every read of :class:`SymbolReader` uses the compiled kernels (for tests
    and timings that compare the two decoders)."""
    token = _decoder.set("compiled")
    try:
        yield
    finally:
        _decoder.reset(token)


@functools.cache
def interpreted_tables() -> tuple[list, ...]:
    """What :mod:`bstcodec.coding.interpreted` decodes with: :func:`coding_tables` as Python lists
    (the zero-flag frequencies, the non-zero tokens' frequencies and cumulative sums, per token its
    value without extra bits, its sign and its number of extra bits), without the kernels' lookup."""
    freq = nonzero_frequencies()
    cum = np.zeros((N_TABLES, freq.shape[1] + 1), dtype=np.int64)
    np.cumsum(freq, axis=1, out=cum[:, 1:])
    return (
        zero_frequencies().tolist(),
        freq.tolist(),
        cum.tolist(),
        _SIGNED_BASE.tolist(),
        _TOKEN_SIGN.tolist(),
        EXTRA_BITS.tolist(),
    )


class BudgetShare:
    """A copy of the current symbol budget, for reads in another thread (:class:`bstcodec.threads.Background`).

    Those reads spend the copy (:meth:`run`), so what they refuse does not depend on the other
    thread's progress; back on the owning thread, :meth:`settle` charges what they spent.
    """

    def __init__(self) -> None:
        left = _budget.get()
        self._start = None if left is None else left[0]
        self._left = None if left is None else [left[0]]

    def run(self, fn, *args):
        """``fn(*args)`` with this share as the budget."""
        token = _budget.set(self._left)
        try:
            return fn(*args)
        finally:
            _budget.reset(token)

    def settle(self, reader: ByteReader, what: str) -> None:
        """Charge what the share's reads spent to the current budget (or refuse the file)."""
        if self._left is not None:
            charge(self._start - self._left[0], reader, what)


def _read_words(r: ByteReader, whole_words: bool) -> np.ndarray:
    """The rANS words of a symbol block (§3): ``varint n_bytes`` and the words' bytes, the last word's
    high zero bytes left out (none of it 0), or with ``whole_words`` ``varint n_words`` and the words."""
    if whole_words:
        n_words = r.varint("rANS word count", r.remaining() // _WORD_BYTES)
        w = np.frombuffer(r.take(n_words * _WORD_BYTES, "rANS words"), dtype="<u4")
        if n_words and w[-1] == 0:
            raise r.error("rANS stream ends in a zero word")
        return w
    from .interpreted import words_of_stream

    n_bytes = r.varint("rANS byte count", r.remaining())
    stream = r.take(n_bytes, "rANS words")
    if n_bytes and stream[-1] == 0:
        raise r.error("rANS stream ends in a zero byte")
    return words_of_stream(stream)


class SymbolReader:
    """Reads symbol blocks written by :class:`SymbolWriter`: one, or several side by side.

    Call :meth:`read` (one block) or :meth:`read_each` (a group in every block, in one kernel
    call: a file's segments; :meth:`read_bands` for their coefficients) for each group in the
    order they were written, then :meth:`finish`, which checks that every block was consumed exactly.
    """

    def __init__(self, reader: ByteReader | list[ByteReader], whole_words: bool = False):
        """``whole_words``: the blocks store whole u32 words (``varint n_words``), as before format 8.0."""
        from . import interpreted as kernels  # (its initial states and error codes are the kernels')

        #: The decoder chosen for every read (:data:`_decoder`), or None: :meth:`_pick` chooses.
        self._forced = _decoder.get()
        self._kernels = kernels
        self._readers = [reader] if isinstance(reader, ByteReader) else list(reader)
        words, raws = [], []
        for r in self._readers:
            words.append(_read_words(r, whole_words))
            raws.append(np.frombuffer(r.take(r.varint("extra-bit byte count", r.remaining()), "extra bits"), np.uint8))
        # Copies in native order, writable, one block after the other: what the kernels are compiled
        # for; per block [head, stack size] and [next bit, bits in the block] (one block: one row).
        if len(words) == 1:
            self._words, self._raw = words[0].astype(np.uint32), raws[0].copy()
            self._state = kernels.initial_state(self._words)
            self._bits = np.array([0, _BITS_PER_BYTE * len(self._raw)], dtype=np.int64)
            return
        self._words = np.concatenate(words).astype(np.uint32)
        self._raw = np.concatenate(raws)
        self._word_start = _starts([len(w) for w in words])  # where each block's words and bytes start
        self._raw_start = _starts([len(r) for r in raws])
        self._state = np.stack([kernels.initial_state(w) for w in words]).reshape(-1, 2)
        self._bits = np.stack([np.zeros(len(raws), dtype=np.int64), _BITS_PER_BYTE * np.diff(self._raw_start)], 1)

    def read(self, count: int, tables: np.ndarray | int, what: str = "symbols") -> np.ndarray:
        """Decode ``count`` integers coded with ``tables`` (one per value, or one for all) from the one block."""
        if count == 0:
            return np.zeros(0, dtype=np.int64)
        if len(self._readers) != 1:
            raise ValueError(f"{what}: read() decodes one block; read_each() several")
        charge(count, self._readers[0], what)
        tables = self._table_bytes(tables, what)
        if tables.size not in (1, count):
            raise ValueError(f"{what}: expected one table index, or one per value")
        values = np.empty(count, dtype=np.int64)  # the kernel writes every entry
        k, coding = self._pick(count)
        status = k.decode_read(self._words, self._state, self._raw, self._bits, count, tables, coding, values)
        if status != k.READ_OK:
            raise self._readers[0].error(f"{what}: {k.READ_ERRORS[status]}")
        return values

    def read_bands(self, rows: np.ndarray, tables: np.ndarray, what: str = "symbols") -> np.ndarray:
        """Decode rows of ``tables.shape[-1]`` integers from each block, one block after the other.

        Block b's rows ``rows[b, i]`` .. ``rows[b, i + 1] - 1`` (band i; ``rows[b, 0]`` is 0)
        code column k with table ``tables[b, i, k]``: a segment's coefficients, whose tables
        depend on the DCT band and the component only (:func:`bstcodec.coding.kernels.decode_bands`).
        Returns the values of every block, row after row, concatenated, as int32 (a value's
        magnitude is at most MAX_MAGNITUDE < 2**31): half the memory traffic of int64 on the
        millions of coefficients of a long segment.
        """
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        tables = np.ascontiguousarray(tables, dtype=np.uint8)
        n = len(self._readers)
        if tables.ndim != 3 or tables.shape[0] != n or rows.shape != (n, tables.shape[1] + 1):
            raise ValueError(f"{what}: expected per block a table per (band, column) and one more row than bands")
        counts = rows[:, -1] * tables.shape[2]
        total = int(counts.sum())
        charge(total, self._readers[0], what)
        values = np.empty(total, dtype=np.int32)  # the kernel writes every entry
        k, coding = self._pick(total, bands=True)

        block = 0
        if n == 1:  # one block: without the per-block bookkeeping
            state, bits = self._state, self._bits
            status = k.decode_bands(self._words, state, self._raw, bits, rows[0], tables[0], coding, values)
        else:
            state, bits = self._state.reshape(-1, 2), self._bits.reshape(-1, 2)  # views: one row per block
            status, block = k.decode_band_streams(
                self._words, self._word_start, state, self._raw, self._raw_start, bits,
                rows, tables, coding, values, _starts(counts),
            )  # fmt: skip
        if status != k.READ_OK:
            raise self._readers[block].error(f"{what}: {k.READ_ERRORS[status]}")
        return values

    def read_many(self, counts: np.ndarray, tables: np.ndarray, what: str = "symbols") -> np.ndarray:
        """Decode consecutive reads from the one block in one kernel call, the same as one
        :meth:`read` each: read j has ``counts[j]`` values, all coded with table ``tables[j]``.
        Returns their values, concatenated."""
        counts = np.asarray(counts, dtype=np.int64)
        if len(self._readers) != 1:
            raise ValueError(f"{what}: read_many() decodes one block; read_each() several")
        if counts.ndim != 1 or np.shape(tables) != counts.shape or (counts < 0).any():
            raise ValueError(f"{what}: expected one count and one table index per read")
        charge(int(counts.sum()), self._readers[0], what)
        tables = self._table_bytes(np.asarray(tables), what)
        value_start = _starts(counts)
        values = np.empty(int(value_start[-1]), dtype=np.int64)
        k, coding = self._pick(int(value_start[-1]))
        status, _ = k.decode_reads(
            self._words, self._state, self._raw, self._bits, counts, tables, coding, values, value_start
        )
        if status != k.READ_OK:
            raise self._readers[0].error(f"{what}: {k.READ_ERRORS[status]}")
        return values

    def read_each(self, counts: np.ndarray, tables: np.ndarray | int, what: str = "symbols") -> np.ndarray:
        """Decode ``counts[b]`` integers from each block b, one block after the other.

        ``tables`` holds one table index per value, or one for all. Returns the values of
        every block, concatenated.
        """
        counts = np.asarray(counts, dtype=np.int64)
        if counts.shape != (len(self._readers),) or (counts < 0).any():
            raise ValueError(f"{what}: expected one count per block")
        if len(counts) == 1:  # one block: the plain read, without the per-block bookkeeping
            return self.read(int(counts[0]), tables, what)
        total = int(counts.sum())
        charge(total, self._readers[0], what)
        tables = self._table_bytes(tables, what)
        value_start = _starts(counts)
        if tables.size == 1:
            tables, table_start = np.repeat(tables, len(counts)), np.arange(len(counts) + 1)
        elif tables.size == total:
            table_start = value_start
        else:
            raise ValueError(f"{what}: expected one table index, or one per value")
        values = np.empty(total, dtype=np.int64)
        k, coding = self._pick(total)
        state, bits = self._state.reshape(-1, 2), self._bits.reshape(-1, 2)  # views: one row per block
        status, block = k.decode_streams(
            self._words, self._word_start, state, self._raw, self._raw_start, bits,
            counts, tables, table_start, coding, values, value_start,
        )  # fmt: skip
        if status != k.READ_OK:
            raise self._readers[block].error(f"{what}: {k.READ_ERRORS[status]}")
        return values

    def _pick(self, count: int, bands: bool = False):
        """(decoder module, its coding tables) for a read of ``count`` values: plain Python
        (:mod:`.interpreted`) while numba is not loaded and the process's plain-Python reads stay
        within INTERPRETED_VALUES (in :func:`interpreted`: every read but coefficients beyond that),
        else the compiled kernels.

        Both write the same values and states, so that reads of one block may use either. Importing
        numba and loading a kernel from its cache takes about half a second: a short command's
        decode of a small file is done before that in plain Python (issue 25).
        """
        if self._forced == "python":
            python = count <= INTERPRETED_VALUES or not bands
        else:
            spent = _interpreted_spent[0] + count
            python = self._forced is None and spent <= INTERPRETED_VALUES and _COMPILED not in sys.modules
            if python:
                _interpreted_spent[0] = spent  # (a race between threads only shifts when numba loads)
        if python:
            return self._kernels, interpreted_tables()
        from . import kernels  # imported here, not at module level: numba is imported only where it pays

        return kernels, coding_tables()

    def _table_bytes(self, tables: np.ndarray | int, what: str) -> np.ndarray:
        """``tables`` as contiguous uint8, what the kernels are fastest on (they check them again)."""
        if isinstance(tables, int) and 0 <= tables < N_TABLES:  # one table for all: the common case
            return np.full(1, tables, dtype=np.uint8)
        tables = np.ascontiguousarray(tables).ravel()
        if tables.dtype.kind not in "iu":
            raise ValueError(f"{what}: table indices must be integers")
        if tables.dtype != np.uint8:
            if tables.size and (tables.min() < 0 or tables.max() >= N_TABLES):
                k = self._kernels
                raise self._readers[0].error(f"{what}: {k.READ_ERRORS[k.READ_BAD_TABLE]}")
            tables = tables.astype(np.uint8)
        return tables

    def finish(self, what: str = "symbol block") -> None:
        """Check that every word and every extra bit of every block was used."""
        states, bits = self._state.reshape(-1, 2).tolist(), self._bits.reshape(-1, 2).tolist()
        for b, ((head, stack), (bitpos, n_bits)) in enumerate(zip(states, bits, strict=True)):
            if head or stack:  # head 0 and the stack empty
                raise self._readers[b].error(f"{what}: rANS stream not exhausted (corrupt data)")
            used_bytes = -(-bitpos // _BITS_PER_BYTE)
            partial = bitpos % _BITS_PER_BYTE
            first = self._raw_start[b] if len(states) > 1 else 0
            last = int(self._raw[first + used_bytes - 1]) if partial else 0
            if used_bytes * _BITS_PER_BYTE != n_bits or last & ((1 << (_BITS_PER_BYTE - partial)) - 1):
                raise self._readers[b].error(f"{what}: extra-bit stream has unused or non-zero padding bits")


def _starts(sizes) -> np.ndarray:
    """Where each of consecutive pieces of ``sizes`` starts, and the end (int64)."""
    out = np.zeros(len(sizes) + 1, dtype=np.int64)
    np.cumsum(sizes, out=out[1:])
    return out
