"""The rANS decoder of :mod:`bstcodec.coding.kernels` in plain Python, for reads of few symbols.

``bstc info`` reads a file's mask, shape, segment heads and copies: a few thousand symbols at
most; a small file's coefficients are a few hundred thousand, mostly zeros. Plain Python decodes
them in a fraction of a second, where importing numba and loading the compiled decoder from its
cache costs about half a second (issue 25). The functions here take the arguments of the kernels
of the same names and write the same values and states (tests/test_interpreted.py checks them
against the kernels), so that :class:`bstcodec.coding.entropy.SymbolReader` runs either, read by
read (:meth:`bstcodec.coding.entropy.SymbolReader._pick`). The ``coding`` tables are
:func:`bstcodec.coding.entropy.interpreted_tables` (Python lists).

A segment's coefficients (:func:`decode_bands`) are read here as :func:`decode_read` with one
table per value, which they are; the compiled kernel's shortcut past the zeros is its own.
"""

from __future__ import annotations

from bisect import bisect_right

import numpy as np

#: Probabilities are integers out of 2**PRECISION_BITS; the state is refilled below 2**WORD_BITS
#: (the compiled kernels of :mod:`bstcodec.coding.kernels` take these, and the statuses, from here).
PRECISION_BITS = 24
WORD_BITS = 32
#: What :func:`decode_read` returns.
READ_OK, READ_BAD_TABLE, READ_BITS_PAST_END, READ_TOO_LONG, READ_BAD_LAYOUT = 0, 1, 2, 3, 4
#: A read holds fewer values than this (its ranks and positions are int32).
MAX_READ = 1 << 31
#: What a refused read says, by status.
READ_ERRORS = {
    READ_BAD_TABLE: "table index out of range",
    READ_TOO_LONG: f"a read of {MAX_READ} values or more",
    READ_BITS_PAST_END: "extra bits run past the end of the block",
    READ_BAD_LAYOUT: "band rows not from 0 upwards, or tables or values that do not fit them (the caller's error)",
}

_MASK = (1 << PRECISION_BITS) - 1
_LOW = 1 << WORD_BITS


def stream_of_words(words: np.ndarray) -> bytes:
    """rANS words as a symbol block stores them (spec §3, 8.0): little-endian, the last word's high zero
    bytes left out (the last word is not 0)."""
    return np.asarray(words, dtype="<u4").tobytes().rstrip(b"\0")


def words_of_stream(stream: bytes) -> np.ndarray:
    """The words of ``stream`` (:func:`stream_of_words`), the last one's left-out bytes 0."""
    return np.frombuffer(bytes(stream) + bytes(-len(stream) % (WORD_BITS // 8)), dtype="<u4")


def initial_state(words: np.ndarray) -> np.ndarray:
    """[head, stack size] of a stream of 32-bit ``words`` (spec §3.3, step 1)."""
    n = len(words)
    if n >= 2:
        return np.array([(int(words[-1]) << WORD_BITS) | int(words[-2]), n - 2], dtype=np.uint64)
    return np.array([int(words[0]) if n else 0, 0], dtype=np.uint64)


def decode_read(words, state, raw, bits, count, tables, coding, values) -> int:
    """:func:`bstcodec.coding.kernels.decode_read`: one read of ``count`` values into ``values``."""
    zero, freq, cum, token_value, token_sign, token_bits = coding
    n_tables = len(zero)
    if count >= MAX_READ:
        return READ_TOO_LONG
    table_of = np.asarray(tables, dtype=np.int64).ravel()
    single = table_of.size == 1
    if table_of.size and (table_of.min() < 0 or table_of.max() >= n_tables):
        return READ_BAD_TABLE
    if single:
        runs = [0] * n_tables
        runs[int(table_of[0])] = count
    else:
        table_of = table_of[:count]
        runs = np.bincount(table_of, minlength=n_tables).tolist()
    head, stack = int(state[0]), int(state[1])
    word = words.tolist() if isinstance(words, np.ndarray) else words
    rank = []  # decoding order: 1 + index among the non-zero values, or 0
    tokens = []  # the non-zero values' tokens, decoding order
    mask, shift, low, word_bits = _MASK, PRECISION_BITS, _LOW, WORD_BITS  # (locals: the loops' hot names)
    add_rank, add_token = rank.append, tokens.append
    for t in range(n_tables):  # step 2: per run, its zero flags, then its non-zero tokens
        if not runs[t]:
            continue
        f0, f1 = zero[t]
        found = len(tokens)
        n_nonzero = 0
        for _ in range(runs[t]):
            x = head & mask
            if x >= f0:
                head = (head >> shift) * f1 + x - f0
                n_nonzero += 1
                add_rank(found + n_nonzero)
            else:
                head = (head >> shift) * f0 + x
                add_rank(0)
            if head < low and stack > 0:
                stack -= 1
                head = (head << word_bits) | word[stack]
        ft, ct = freq[t], cum[t]
        for _ in range(n_nonzero):
            x = head & mask
            s = bisect_right(ct, x) - 1
            head = (head >> shift) * ft[s] + x - ct[s]
            add_token(s + 1)
            if head < low and stack > 0:
                stack -= 1
                head = (head << word_bits) | word[stack]
    state[0], state[1] = head, stack
    raw = raw.tobytes() if isinstance(raw, np.ndarray) else raw
    decoded = _token_values(tokens, raw, bits, token_value, token_sign, token_bits)  # step 3
    if decoded is None:
        return READ_BITS_PAST_END
    by_rank = np.array(decoded, dtype=np.int64)[np.array(rank, dtype=np.int64)]  # decoding order
    if single:
        values[:count] = by_rank
        return READ_OK
    # step 4: value order. The runs come table after table, each in value order (a stable sort by
    # table), so value i is entry position[i] of the decoding order.
    position = np.empty(count, dtype=np.int64)
    position[np.argsort(table_of, kind="stable")] = np.arange(count)
    values[:count] = by_rank[position]
    return READ_OK


def _token_values(tokens, raw, bits, token_value, token_sign, token_bits) -> list[int] | None:
    """0, then the values of ``tokens``, their extra bits read most significant first (§3.4);
    advances ``bits``. None if the bits run past the end of ``raw``."""
    pos, end = int(bits[0]), int(bits[1])
    held = (8 - (pos & 7)) & 7
    window = raw[pos >> 3] & (0xFF >> (pos & 7)) if held else 0
    next_byte = (pos + 7) >> 3
    decoded = [0]
    for tok in tokens:
        value = token_value[tok]
        width = token_bits[tok]
        if width:
            if pos + width > end:
                return None
            while held < width:
                window = ((window << 8) | raw[next_byte]) & ((1 << 64) - 1)
                next_byte += 1
                held += 8
            held -= width
            value += token_sign[tok] * ((window >> held) & ((1 << width) - 1))
            pos += width
        decoded.append(value)
    bits[0] = pos
    return decoded


def decode_reads(words, state, raw, bits, counts, tables, coding, values, value_start) -> tuple[int, int]:
    """:func:`bstcodec.coding.kernels.decode_reads`: consecutive reads of one stream."""
    for j in range(len(counts)):
        start, n = int(value_start[j]), int(counts[j])
        status = decode_read(words, state, raw, bits, n, tables[j : j + 1], coding, values[start : start + n])
        if status != READ_OK:
            return status, j
    return READ_OK, -1


def decode_streams(
    words, word_start, state, raw, raw_start, bits, counts, tables, table_start, coding, values, value_start
) -> tuple[int, int]:
    """:func:`bstcodec.coding.kernels.decode_streams`: one read in each of several streams."""
    for b in range(len(counts)):
        w0, w1 = int(word_start[b]), int(word_start[b + 1])
        r0, r1 = int(raw_start[b]), int(raw_start[b + 1])
        t0, t1 = int(table_start[b]), int(table_start[b + 1])
        v0 = int(value_start[b])
        n = int(counts[b])
        status = decode_read(words[w0:w1], state[b], raw[r0:r1], bits[b], n, tables[t0:t1], coding, values[v0 : v0 + n])
        if status != READ_OK:
            return status, b
    return READ_OK, -1


def decode_bands(words, state, raw, bits, rows, tables, coding, values) -> int:
    """:func:`bstcodec.coding.kernels.decode_bands`: the same values as :func:`decode_read` with
    one table per value (column k of band b's rows: ``tables[b, k]``), which it is here."""
    rows = np.asarray(rows, dtype=np.int64)
    n_bands, width = tables.shape
    if rows.size != n_bands + 1 or rows[0] != 0 or (np.diff(rows) < 0).any():
        return READ_BAD_LAYOUT
    count = int(rows[-1]) * width
    if count >= MAX_READ:
        return READ_TOO_LONG
    if values.size < count:
        return READ_BAD_LAYOUT
    per_value = np.repeat(np.asarray(tables), np.diff(rows), axis=0).ravel()
    return decode_read(words, state, raw, bits, count, per_value, coding, values)


def decode_band_streams(
    words, word_start, state, raw, raw_start, bits, rows, tables, coding, values, value_start
) -> tuple[int, int]:
    """:func:`bstcodec.coding.kernels.decode_band_streams`: :func:`decode_bands` in each of several streams."""
    for b in range(len(rows)):
        w0, w1 = int(word_start[b]), int(word_start[b + 1])
        r0, r1 = int(raw_start[b]), int(raw_start[b + 1])
        v0, v1 = int(value_start[b]), int(value_start[b + 1])
        status = decode_bands(words[w0:w1], state[b], raw[r0:r1], bits[b], rows[b], tables[b], coding, values[v0:v1])
        if status != READ_OK:
            return status, b
    return READ_OK, -1
