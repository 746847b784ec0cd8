"""The codec's compiled loops (numba), for the work that does not vectorise.

- :func:`decode_read`: the rANS decoder of symbol blocks (spec §3.3-§3.5), a whole
  read (a few hundred table runs of zero flags, tokens and extra bits) per call:
  through constriction's ``AnsCoder``, whose streams the format specifies, each
  run cost one Python round trip, more than the decoding itself. The kernel
  knows nothing of the format beyond §3.3-§3.5: the caller passes the frequency
  tables (:func:`bstcodec.coding.entropy.coding_tables`); every index it forms is in
  range by construction (table indices are checked, x < 2**24 indexes the
  lookup, the cumulative table ends at 2**24 > x, the stack pointer only falls
  while positive, extra bits are checked against the stream's end), so hostile
  words cannot make it read or write out of bounds.
- :func:`decode_bands`: the same decoder for values in rows whose tables change by
  band only (a segment's coefficients, §9), which visits each (table, band) column's
  rows and keeps only the non-zero values' positions: no per-value work on the zeros,
  most of a long segment's coefficients.
- :func:`decode_streams` and :func:`decode_band_streams`: :func:`decode_read` or
  :func:`decode_bands` in each of several streams (a file's segments), in one call;
  :func:`decode_reads`: several consecutive reads of one stream (a channel block's
  channels), in one call.
- :func:`encode_runs`: its inverse, the rANS encoder (pushing in reverse decoding
  order), which writes the words constriction's ``AnsCoder`` writes
  (tests/test_kernels.py checks both against it).
- :func:`group_by_table`: a group's values in the format's order (by table, stable)
  and each table's count, by a counting sort (:class:`bstcodec.coding.entropy.SymbolWriter`).
- The model's loops (the runs' layout and DCT, the copy search, the basis quantisation, the step
  search, the components' gains, the distances of two recordings) are in
  :mod:`bstcodec.model.kernels`, compiled by :func:`bstcodec.coding.jit.compiled` too.
- :func:`offset_costs`: the coded size of every (key, offset) of the table
  model's coordinate descent (:mod:`bstcodec.coding.tablemodel`), in one pass.
- :func:`log_bins`: the counts and energies of the budget solver's log-energy histograms
  (:class:`bstcodec.model.budget.EnergyHistogram`), in two passes.
- :func:`unique_counts`: the distinct (cell, token) codes the table model is fitted on,
  with their counts, by a radix sort.
- :func:`text_decode`: the text model of packed strings (spec §3.6, :mod:`bstcodec.coding.text`,
  which holds the same decoder in plain Python), byte by byte.

Importing this module imports numba (a fraction of a second, :mod:`.jit`): the codec imports
it only where a kernel runs.
"""

from __future__ import annotations

import numpy as np

# The stream's constants and the reads' statuses, defined once beside the plain-Python decoder
# (which must not import numba): probabilities out of 2**PRECISION_BITS, the state refilled below
# 2**WORD_BITS, reads of fewer than MAX_READ values, READ_ERRORS what a refused read says.
from .interpreted import (  # noqa: F401 - (READ_ERRORS and the statuses: the callers' names)
    MAX_READ,
    PRECISION_BITS,
    READ_BAD_LAYOUT,
    READ_BAD_TABLE,
    READ_BITS_PAST_END,
    READ_ERRORS,
    READ_OK,
    READ_TOO_LONG,
    WORD_BITS,
)
from .jit import compiled

#: :func:`decode_bands` visits the rows of each band when its bands have this many rows on average,
#: else decodes as :func:`decode_read` with a table per value (listing the columns costs more than it saves).
BANDED_MIN_ROWS = 8
#: The symbol lookup has one entry per 2**(PRECISION_BITS - LOOKUP_BITS) cumulative-frequency values.
LOOKUP_BITS = 12
#: :func:`unique_counts` sorts by digits of this many bits, or counts directly in a table of
#: 2**bits entries when that is at most DIRECT_COUNT_SPACE_PER_CODE entries per code.
RADIX_BITS = 11
DIRECT_COUNT_SPACE_PER_CODE = 2


def initial_state(words: np.ndarray) -> np.ndarray:
    """[head, stack size] of a stream of 32-bit ``words`` (spec §3.3, step 1)."""
    n = len(words)
    if n >= 2:
        return np.array([(int(words[-1]) << WORD_BITS) | int(words[-2]), n - 2], dtype=np.uint64)
    return np.array([int(words[0]) if n else 0, 0], dtype=np.uint64)


@compiled
def _run_tokens(words, head, stack, freq, cum, lookup, t, tokens, first, stop):  # pragma: no cover
    """Decode the tokens ``tokens[first:stop]`` of one run of table ``t``; returns the state (head, stack size)."""
    mask = np.uint64((1 << PRECISION_BITS) - 1)
    shift = np.uint64(PRECISION_BITS)
    low = np.uint64(1 << WORD_BITS)
    word_shift = np.uint64(WORD_BITS)
    lookup_shift = np.uint64(PRECISION_BITS - LOOKUP_BITS)
    for j in range(first, stop):
        x = head & mask
        s = np.int64(lookup[t, x >> lookup_shift])
        while cum[t, s + 1] <= x:
            s += 1
        head = (head >> shift) * freq[t, s] + (x - cum[t, s])
        tokens[j] = s + 1
        if head < low and stack > 0:
            stack -= 1
            head = (head << word_shift) | np.uint64(words[stack])
    return head, stack


@compiled
def _token_values(tokens, n, raw, bits, token_value, token_sign, token_bits, decoded):  # pragma: no cover
    """The values of the first ``n`` ``tokens`` into ``decoded[1:]``, their extra bits read most
    significant first (§3.4); advances ``bits``. False if the bits run past the end of ``raw``."""
    pos = bits[0]
    end = bits[1]
    # The bits not yet used of the bytes read so far: the low `held` bits of `window`.
    held = (8 - (pos & 7)) & 7
    window = np.uint64(raw[pos >> 3] & (0xFF >> (pos & 7))) if held else np.uint64(0)
    next_byte = (pos + 7) >> 3
    for j in range(n):
        tok = tokens[j]
        value = token_value[tok]
        width = token_bits[tok]
        if width:
            if pos + width > end:
                return False
            while held < width:  # then fewer than width + 8 bits are held (width <= 29: they fit in 64)
                window = (window << np.uint64(8)) | np.uint64(raw[next_byte])
                next_byte += 1
                held += 8
            held -= width
            value += token_sign[tok] * np.int64((window >> np.uint64(held)) & np.uint64((1 << width) - 1))
            pos += width
        decoded[j + 1] = value
    bits[0] = pos
    return True


@compiled
def decode_read(words, state, raw, bits, count, tables, coding, values):  # pragma: no cover
    """Decode one read of ``count`` values into ``values`` (every entry is written); spec §3.5.

    ``tables`` holds one table index per value, or one for all; ``coding`` is
    :func:`bstcodec.coding.entropy.coding_tables`. ``state`` ([head, stack size]) and ``bits``
    ([next bit, bits in ``raw``]) are advanced in place. Returns READ_OK, READ_BAD_TABLE (an
    index outside the tables; nothing decoded), READ_TOO_LONG (``count`` >= MAX_READ) or
    READ_BITS_PAST_END (the extra bits run past the end of ``raw``).

    The values are decoded in the format's order (by table, stable) without sorting them:
    each table's run records, per value, 1 + its rank among the run's non-zero values (0 for
    a zero); one last pass in value order takes the next entry of its table's run.
    (Compiled: coverage cannot see it.)
    """
    zero_freq, freq, cum, lookup, token_value, token_sign, token_bits = coding
    n_tables = zero_freq.shape[0]
    if count >= MAX_READ:
        return READ_TOO_LONG
    runs = np.zeros(n_tables, dtype=np.int64)
    single = tables.size == 1
    if single:
        if tables[0] < 0 or tables[0] >= n_tables:
            return READ_BAD_TABLE
        runs[tables[0]] = count
    else:
        for i in range(count):  # step 1: the length of each table's run
            t = tables[i]
            if t < 0 or t >= n_tables:
                return READ_BAD_TABLE
            runs[t] += 1
    mask = np.uint64((1 << PRECISION_BITS) - 1)
    shift = np.uint64(PRECISION_BITS)
    low = np.uint64(1 << WORD_BITS)
    word_shift = np.uint64(WORD_BITS)
    head = state[0]
    stack = np.int64(state[1])
    rank = np.empty(count, dtype=np.int32)  # decoding order: 1 + index among the non-zero values, or 0
    tokens = np.empty(count, dtype=np.int32)  # the non-zero values' tokens, decoding order
    start = 0
    found = 0
    for t in range(n_tables):  # step 2: per run, its zero flags, then its non-zero tokens
        if runs[t] == 0:
            continue
        f0 = zero_freq[t, 0]
        f1 = zero_freq[t, 1]
        first = found
        for j in range(start, start + runs[t]):
            x = head & mask
            nonzero = x >= f0
            head = (head >> shift) * (f1 if nonzero else f0) + (x - (f0 if nonzero else np.uint64(0)))
            found += nonzero
            rank[j] = found if nonzero else 0
            if head < low and stack > 0:
                stack -= 1
                head = (head << word_shift) | np.uint64(words[stack])
        head, stack = _run_tokens(words, head, stack, freq, cum, lookup, t, tokens, first, found)
        start += runs[t]
    state[0] = head
    state[1] = np.uint64(stack)
    decoded = np.empty(found + 1, dtype=np.int64)  # 0, then the non-zero values in decoding order
    decoded[0] = 0
    if not _token_values(tokens, found, raw, bits, token_value, token_sign, token_bits, decoded):  # step 3
        return READ_BITS_PAST_END
    if single:
        for i in range(count):
            values[i] = decoded[rank[i]]
    else:
        next_of = np.zeros(n_tables, dtype=np.int64)  # where each table's run starts, then its cursor
        total = 0
        for t in range(n_tables):
            next_of[t] = total
            total += runs[t]
        for i in range(count):  # step 4: value order; value i is the next of its table's run
            t = tables[i]
            values[i] = decoded[rank[next_of[t]]]
            next_of[t] += 1
    return READ_OK


@compiled
def decode_bands(words, state, raw, bits, rows, tables, coding, values):  # pragma: no cover
    """:func:`decode_read` of values in rows whose tables change by band only: a segment's coefficients (§9).

    Value (r, k) is ``values[r * width + k]`` (``width = tables.shape[1]``); the rows
    ``rows[b]`` .. ``rows[b + 1] - 1`` (band b) code column k with table ``tables[b, k]``.
    Returns what :func:`decode_read` returns, or READ_BAD_LAYOUT (``rows`` not from 0
    upwards, or ``values`` shorter than they say: nothing decoded).

    The same order, without per-value work on the zeros: the columns of each (table,
    band with rows) are listed by a counting sort; each table's run visits, band after
    band, the rows of its columns; only the non-zero values' positions are kept, and
    the zeros are one fill. Faster than :func:`decode_read` on the long, mostly zero
    reads of coefficients; slower on short or dense ones. The zero-flag step is written out
    here as in :func:`decode_read`: shared as a numba ``inline="always"`` function, both
    kernels measured 1.1-1.6x slower. (Compiled: coverage cannot see it.)
    """
    zero_freq, freq, cum, lookup, token_value, token_sign, token_bits = coding
    n_tables = zero_freq.shape[0]
    n_bands, width = tables.shape
    if rows.size != n_bands + 1 or rows[0] != 0:
        return READ_BAD_LAYOUT
    for b in range(n_bands):
        if rows[b + 1] < rows[b]:
            return READ_BAD_LAYOUT
    count = rows[n_bands] * width
    if count >= MAX_READ:
        return READ_TOO_LONG
    if values.size < count:
        return READ_BAD_LAYOUT
    used = np.empty(n_bands, dtype=np.int64)  # step 1: the bands with rows, and the tables they use
    n_used = 0
    for b in range(n_bands):
        if rows[b + 1] > rows[b]:
            used[n_used] = b
            n_used += 1
    if count < BANDED_MIN_ROWS * n_used * width:  # short bands: the general read, one table per value
        per_value = np.empty(count, dtype=np.uint8)
        for b in range(n_bands):
            for r in range(rows[b], rows[b + 1]):
                per_value[r * width : (r + 1) * width] = tables[b]
        return decode_read(words, state, raw, bits, count, per_value, coding, values)
    t_low, t_high = n_tables, -1
    for u in range(n_used):
        for k in range(width):
            t = np.int64(tables[used[u], k])
            if t >= n_tables:
                return READ_BAD_TABLE
            t_low = min(t_low, t)
            t_high = max(t_high, t)
    n_keys = max(t_high - t_low + 1, 0) * n_used  # the columns of each (table, used band): a counting sort
    start = np.zeros(n_keys + 1, dtype=np.int64)
    for u in range(n_used):
        for k in range(width):
            start[(tables[used[u], k] - t_low) * n_used + u + 1] += 1
    for key in range(n_keys):
        start[key + 1] += start[key]
    columns = np.empty(start[n_keys], dtype=np.int64)
    cursor = start[:n_keys].copy()
    for u in range(n_used):
        for k in range(width):
            key = (tables[used[u], k] - t_low) * n_used + u
            columns[cursor[key]] = k
            cursor[key] += 1
    mask = np.uint64((1 << PRECISION_BITS) - 1)
    shift = np.uint64(PRECISION_BITS)
    low = np.uint64(1 << WORD_BITS)
    word_shift = np.uint64(WORD_BITS)
    head = state[0]
    stack = np.int64(state[1])
    where = np.empty(count, dtype=np.int32)  # decoding order: the positions of the non-zero values
    tokens = np.empty(count, dtype=np.int32)  # and their tokens
    found = 0
    for t in range(t_low, t_high + 1):  # step 2: per table's run, its zero flags, then its non-zero tokens
        keys = (t - t_low) * n_used
        if start[keys] == start[keys + n_used]:
            continue
        f0 = zero_freq[t, 0]
        f1 = zero_freq[t, 1]
        first = found
        for u in range(n_used):  # the run: band after band, the rows of the band's columns
            e0, e1 = start[keys + u], start[keys + u + 1]
            b = used[u]
            for r in range(rows[b] if e1 > e0 else 0, rows[b + 1] if e1 > e0 else 0):
                offset = r * width
                for i in range(e0, e1):
                    x = head & mask
                    nonzero = x >= f0
                    head = (head >> shift) * (f1 if nonzero else f0) + (x - (f0 if nonzero else np.uint64(0)))
                    where[found] = offset + columns[i]
                    found += nonzero
                    if head < low and stack > 0:
                        stack -= 1
                        head = (head << word_shift) | np.uint64(words[stack])
        head, stack = _run_tokens(words, head, stack, freq, cum, lookup, t, tokens, first, found)
    state[0] = head
    state[1] = np.uint64(stack)
    decoded = np.empty(found + 1, dtype=np.int64)  # 0, then the non-zero values in decoding order
    decoded[0] = 0
    if not _token_values(tokens, found, raw, bits, token_value, token_sign, token_bits, decoded):  # step 3
        return READ_BITS_PAST_END
    values[:count] = 0
    for j in range(found):
        values[where[j]] = decoded[j + 1]
    return READ_OK


@compiled
def decode_reads(words, state, raw, bits, counts, tables, coding, values, value_start):  # pragma: no cover
    """:func:`decode_read` of consecutive reads of one stream, one after the other.

    Read j decodes ``counts[j]`` values, all coded with table ``tables[j]``, into
    ``values[value_start[j]:]``, advancing ``state`` and ``bits``. Returns the status of the
    first refused read and its index (READ_OK and -1 when none).
    """
    for j in range(counts.size):
        status = decode_read(
            words, state, raw, bits, counts[j], tables[j : j + 1], coding,
            values[value_start[j] : value_start[j] + counts[j]],
        )  # fmt: skip
        if status != READ_OK:
            return status, j
    return READ_OK, -1


@compiled
def decode_streams(
    words, word_start, state, raw, raw_start, bits, counts, tables, table_start, coding, values, value_start
):  # pragma: no cover
    """:func:`decode_read` in each of several streams, one after the other.

    Stream s reads ``counts[s]`` values, coded with ``tables[table_start[s]:table_start[s + 1]]``,
    into ``values[value_start[s]:]``, from its words ``words[word_start[s]:word_start[s + 1]]``
    and extra bits (``raw_start`` likewise), advancing row s of ``state`` and ``bits``.
    Returns the status of the first refused read and its stream (READ_OK and -1 when none).
    """
    for s in range(counts.size):
        status = decode_read(
            words[word_start[s] : word_start[s + 1]],
            state[s],
            raw[raw_start[s] : raw_start[s + 1]],
            bits[s],
            counts[s],
            tables[table_start[s] : table_start[s + 1]],
            coding,
            values[value_start[s] : value_start[s] + counts[s]],
        )
        if status != READ_OK:
            return status, s
    return READ_OK, -1


@compiled
def decode_band_streams(
    words, word_start, state, raw, raw_start, bits, rows, tables, coding, values, value_start
):  # pragma: no cover
    """:func:`decode_bands` in each of several streams of the same bands and width (a file's segments).

    Stream s reads the rows ``rows[s]`` (bands + 1) coded with ``tables[s]`` (bands x width)
    into ``values[value_start[s]:]``, from its words and extra bits as in :func:`decode_streams`.
    Returns the status of the first refused read and its stream (READ_OK and -1 when none).
    """
    width = tables.shape[2]
    for s in range(rows.shape[0]):
        status = decode_bands(
            words[word_start[s] : word_start[s + 1]],
            state[s],
            raw[raw_start[s] : raw_start[s + 1]],
            bits[s],
            rows[s],
            tables[s],
            coding,
            values[value_start[s] : value_start[s] + rows[s, rows.shape[1] - 1] * width],
        )
        if status != READ_OK:
            return status, s
    return READ_OK, -1


@compiled
def encode_runs(run_tables, run_starts, tokens, zero_freq, freq, cum):  # pragma: no cover
    """The rANS words of runs of tokens (spec §3.3, encoding; §3.5): run r codes ``tokens[run_starts[r]:
    run_starts[r + 1]]`` with table ``run_tables[r]``, its zero flags first, then its non-zero tokens.

    Returns the words, stack bottom first, then the head's low and high word, trailing zero words
    dropped. (Compiled: coverage cannot see it.)
    """
    shift = np.uint64(PRECISION_BITS)
    word_shift = np.uint64(WORD_BITS)
    word_mask = np.uint64((1 << WORD_BITS) - 1)
    full = np.uint64(2 * WORD_BITS - PRECISION_BITS)  # head >> full >= f: pushing would overflow 64 bits
    stack = np.empty(tokens.size + 2, dtype=np.uint32)  # at most one word per symbol
    n_words = 0
    head = np.uint64(0)
    for r in range(run_tables.size - 1, -1, -1):  # a stack: the last symbol decoded is pushed first
        t = run_tables[r]
        for i in range(run_starts[r + 1] - 1, run_starts[r] - 1, -1):  # the non-zero tokens, last first
            s = tokens[i] - 1
            if s < 0:
                continue
            f = freq[t, s]
            if (head >> full) >= f:
                stack[n_words] = np.uint32(head & word_mask)
                n_words += 1
                head >>= word_shift
            head = (head // f << shift) + cum[t, s] + head % f
        for i in range(run_starts[r + 1] - 1, run_starts[r] - 1, -1):  # then the zero flags, last first
            nonzero = tokens[i] != 0
            f = zero_freq[t, 1] if nonzero else zero_freq[t, 0]
            c = zero_freq[t, 0] if nonzero else np.uint64(0)
            if (head >> full) >= f:
                stack[n_words] = np.uint32(head & word_mask)
                n_words += 1
                head >>= word_shift
            head = (head // f << shift) + c + head % f
    stack[n_words] = np.uint32(head & word_mask)
    stack[n_words + 1] = np.uint32(head >> word_shift)
    n_words += 2
    while n_words > 0 and stack[n_words - 1] == 0:
        n_words -= 1
    return stack[:n_words].copy()


@compiled
def group_by_table(values, tables, n_tables):  # pragma: no cover
    """``values`` stably sorted by ``tables`` (each in [0, n_tables), checked by the caller), and the
    number of values of each table: ``values[np.argsort(tables, kind="stable")]`` and
    ``np.bincount(tables, minlength=n_tables)`` by one counting sort. (Compiled: coverage cannot see it.)
    """
    counts = np.zeros(n_tables, dtype=np.int64)
    for i in range(values.size):
        counts[tables[i]] += 1
    cursor = np.empty(n_tables, dtype=np.int64)
    total = 0
    for t in range(n_tables):
        cursor[t] = total
        total += counts[t]
    grouped = np.empty_like(values)
    for i in range(values.size):
        t = tables[i]
        grouped[cursor[t]] = values[i]
        cursor[t] += 1
    return grouped, counts


@compiled
def offset_costs(tok, count, level, key, n_keys, offsets, cost):  # pragma: no cover
    """(n_keys, len(offsets)) sums of ``count * cost[clip(level + offset), tok]`` per key.

    ``cost`` is (N_TABLES, N_TOKENS). The pairs are summed in their order, as
    ``np.bincount`` would. (Compiled: coverage cannot see it.)
    """
    n_tables = cost.shape[0]
    out = np.zeros((n_keys, offsets.size))
    for i in range(tok.size):
        row = out[key[i]]
        for j in range(offsets.size):
            t = min(max(level[i] + offsets[j], 0), n_tables - 1)
            row[j] += count[i] * cost[t, tok[i]]
    return out


@compiled
def log_bins(log2_e, e, per_octave):  # pragma: no cover
    """Count and sum of the positive ``e`` (at least one) in each bin floor(``log2_e`` x ``per_octave``),
    from the lowest bin to the highest: ``np.bincount`` of the bins less their minimum, without and with
    ``e`` as weights (the same sums, in the same order). (Compiled: coverage cannot see it.)
    """
    lowest = highest = np.int64(np.floor(log2_e[0] * per_octave))
    for i in range(e.size):
        b = np.int64(np.floor(log2_e[i] * per_octave))
        lowest = min(lowest, b)
        highest = max(highest, b)
    count = np.zeros(highest - lowest + 1)
    energy = np.zeros(highest - lowest + 1)
    for i in range(e.size):
        b = np.int64(np.floor(log2_e[i] * per_octave)) - lowest
        count[b] += 1.0
        energy[b] += e[i]
    return count, energy


@compiled
def unique_counts(codes, bits):  # pragma: no cover
    """The distinct values of the non-negative ``codes`` (all below 2**bits), ascending, and their counts.

    ``np.unique(codes, return_counts=True)`` by a least-significant-digit radix sort (RADIX_BITS per
    pass) instead of a comparison sort: linear in the codes; or, when the code space is small
    (DIRECT_COUNT_SPACE_PER_CODE), by counting each code in a table of the whole space, in one
    pass. (Compiled: coverage cannot see it.)
    """
    n = codes.size
    if bits < WORD_BITS and (1 << bits) <= DIRECT_COUNT_SPACE_PER_CODE * n:
        table = np.zeros(1 << bits, dtype=np.int64)
        inside = True
        for i in range(n):
            c = codes[i]
            if c < 0 or c >= table.size:  # not the codes promised: sort them instead
                inside = False
                break
            table[c] += 1
        if inside:
            found = np.flatnonzero(table)
            return found.astype(np.int64), table[found]
    a = codes.copy()
    b = np.empty_like(a)
    digits = 1 << RADIX_BITS
    mask = digits - 1
    shift = 0
    while shift < bits:
        start = np.zeros(digits + 1, dtype=np.int64)
        for i in range(n):
            start[((a[i] >> shift) & mask) + 1] += 1
        for d in range(digits):
            start[d + 1] += start[d]
        for i in range(n):  # stable: equal digits keep the previous passes' order
            d = (a[i] >> shift) & mask
            b[start[d]] = a[i]
            start[d] += 1
        a, b = b, a
        shift += RADIX_BITS
    values = np.empty(n, dtype=np.int64)
    counts = np.empty(n, dtype=np.int64)
    m = 0
    for i in range(n):
        if m > 0 and a[i] == values[m - 1]:
            counts[m - 1] += 1
        else:
            values[m] = a[i]
            counts[m] = 1
            m += 1
    return values[:m].copy(), counts[:m].copy()


#: Multiplier of the text model's context hash (Fibonacci hashing: 2**64 over the golden ratio).
_CONTEXT_HASH = 0x9E3779B97F4A7C15 - (1 << 64)


@compiled
def _context_slot(keys, out, i, k):  # pragma: no cover
    """The slot of the context of order ``k`` before position ``i`` of ``out`` in the open-addressing
    table ``keys`` (its own key, or the first free slot, -1, on its probe sequence), and its key."""
    key = np.int64(k)
    for j in range(k):
        key = (key << 8) | out[i - k + j]
    mask = keys.size - 1
    h = (key * np.int64(_CONTEXT_HASH)) & mask
    while keys[h] != -1 and keys[h] != key:
        h = (h + 1) & mask
    return h, key


@compiled
def text_decode(words, size, order, max_count, out):  # pragma: no cover
    """The text model of :mod:`bstcodec.coding.text` (spec §3.6): decode ``size`` bytes into ``out``
    from the rANS ``words`` (uint32); True when the stream then is exhausted. Contexts (at most
    ``order`` + 1 per byte) are found by open addressing on their order and bytes; their counts are
    dense rows of 256. (Compiled: coverage cannot see it.)"""
    one = np.int64(1) << PRECISION_BITS
    mask = np.uint64(one - 1)
    shift = np.uint64(PRECISION_BITS)
    low = np.uint64(1 << WORD_BITS)
    word_shift = np.uint64(WORD_BITS)
    n = words.size
    stack = max(n - 2, 0)
    if n >= 2:
        head = (np.uint64(words[n - 1]) << word_shift) | np.uint64(words[n - 2])
    else:
        head = np.uint64(words[0]) if n else np.uint64(0)
    n_rows = (order + 1) * size + 1
    slots = 1
    while slots < 2 * n_rows:
        slots *= 2
    keys = np.full(slots, -1, dtype=np.int64)
    rows = np.zeros(slots, dtype=np.int64)
    counts = np.zeros((n_rows, 256), dtype=np.int32)  # (at most max_count + 1: far below 2**31)
    totals = np.zeros(n_rows, dtype=np.int64)
    used = 0
    excluded = np.zeros(256, dtype=np.bool_)
    for i in range(size):
        depth = min(order, i)
        excluded[:] = False
        byte = -1
        for k in range(depth, -1, -1):
            h, key = _context_slot(keys, out, i, k)
            if keys[h] == -1:
                continue
            row = rows[h]
            total, offered = np.int64(0), np.int64(0)
            for b in range(256):
                if counts[row, b] > 0 and not excluded[b]:
                    total += counts[row, b]
                    offered += 1
            if offered == 0:
                continue
            t = total + offered
            x = np.int64(head & mask)
            cum = np.int64(0)
            f = np.int64(0)
            for b in range(256):
                if counts[row, b] > 0 and not excluded[b]:
                    f = (np.int64(counts[row, b]) << PRECISION_BITS) // t
                    if x < cum + f:
                        byte = b
                        break
                    cum += f
            if byte < 0:
                f = one - cum
                for b in range(256):
                    if counts[row, b] > 0:
                        excluded[b] = True
            head = (head >> shift) * np.uint64(f) + np.uint64(x - cum)
            if head < low and stack > 0:
                stack -= 1
                head = (head << word_shift) | np.uint64(words[stack])
            if byte >= 0:
                break
        if byte < 0:
            m = np.int64(0)
            for b in range(256):
                if not excluded[b]:
                    m += 1
            share = one // m
            x = np.int64(head & mask)
            j = min(x // share, m - 1)
            cum = j * share
            f = share if j < m - 1 else one - cum
            seen = np.int64(-1)
            for b in range(256):
                if not excluded[b]:
                    seen += 1
                    if seen == j:
                        byte = b
                        break
            head = (head >> shift) * np.uint64(f) + np.uint64(x - cum)
            if head < low and stack > 0:
                stack -= 1
                head = (head << word_shift) | np.uint64(words[stack])
        out[i] = byte
        for k in range(depth + 1):
            h, key = _context_slot(keys, out, i, k)
            if keys[h] == -1:
                keys[h] = key
                rows[h] = used
                used += 1
            row = rows[h]
            counts[row, byte] += 1
            totals[row] += 1
            if totals[row] > max_count:
                total = np.int64(0)
                for b in range(256):
                    counts[row, b] = (counts[row, b] + 1) // 2
                    total += counts[row, b]
                totals[row] = total
    return head == 0 and stack == 0
