"""The compiled loops (bstcodec.coding.kernels, bstcodec.model.kernels) against what they replace.

The rANS coder against constriction's ``AnsCoder``, whose streams the format
specifies (spec §3.3): constriction is a test dependency only, the reference.
"""

from __future__ import annotations

import functools

import constriction
import numpy as np
import pytest
import scipy.fft
from hypothesis import given
from hypothesis import strategies as st

import bstcodec
from bstcodec.coding import entropy, kernels
from bstcodec.format.binary import ByteReader
from bstcodec.model import copies
from bstcodec.model import kernels as model_kernels
from bstcodec.model.quantisation import quantise, quantise_basis

seeds = st.integers(0, 2**31 - 1)


def _categorical(freq: np.ndarray):
    """constriction's model with exactly the integer frequencies ``freq`` (summing to 2**PRECISION_BITS).

    Its fast quantisation gives each symbol 1 + its share of 2**24 - n: passing
    ``freq - 1`` reproduces ``freq`` exactly (checked below for every table).
    """
    return constriction.stream.model.Categorical((freq - 1).astype(np.float64), perfect=False)


@functools.cache
def zero_model(table: int):
    """The zero-flag model of ``table`` (symbol 0: the value is 0)."""
    return _categorical(entropy.zero_frequencies()[table])


@functools.cache
def nonzero_model(table: int):
    """The model of ``table``'s non-zero tokens (symbol s is token s + 1)."""
    return _categorical(entropy.nonzero_frequencies()[table])


def _cumulative_of(model, n_symbols: int) -> np.ndarray:
    """The cumulative frequencies constriction uses: pushing symbol s on an empty coder leaves head = c[s]."""
    out = np.zeros(n_symbols, dtype=np.int64)
    for s in range(n_symbols):
        coder = constriction.stream.stack.AnsCoder()
        coder.encode_reverse(np.array([s], dtype=np.int32), model)
        words = coder.get_compressed()
        out[s] = int(words[0]) if len(words) else 0
    return out


def test_constriction_models_have_the_specified_integer_frequencies():
    """§3.2: the zero-flag and non-zero distributions the coder uses are exactly the spec's integers."""
    total = 1 << entropy.PRECISION_BITS
    f = entropy.frequencies()
    zero, nonzero = entropy.zero_frequencies(), entropy.nonzero_frequencies()
    assert (zero.sum(axis=1) == total).all() and (nonzero.sum(axis=1) == total).all()
    assert nonzero.min() >= 1 and (zero[:, 0] == f[:, 0]).all()
    for t in range(entropy.N_TABLES):
        assert (_cumulative_of(zero_model(t), 2) == [0, zero[t, 0]]).all()
        want = np.concatenate([[0], np.cumsum(nonzero[t])[:-1]])
        assert (_cumulative_of(nonzero_model(t), entropy.N_TOKENS - 1) == want).all()


def _reference_read(words, raw, count, tables):
    """§3.5 with constriction's coder and a plain bit reader: the values, the coder empty after, bits used.

    None if the extra bits run past the end of ``raw``.
    """
    coder = constriction.stream.stack.AnsCoder(words)
    tables = np.broadcast_to(tables, (count,))
    order = np.argsort(tables, kind="stable")
    where, tokens = [], []
    for t in np.unique(tables):
        positions = order[tables[order] == t]
        flags = coder.decode(zero_model(int(t)), len(positions)).astype(bool)
        where.append(positions[flags])
        tokens.append(coder.decode(nonzero_model(int(t)), int(flags.sum())) + 1)
    bits = np.unpackbits(raw)
    values, pos = np.zeros(count, dtype=np.int64), 0
    for i, tok in zip(np.concatenate(where), np.concatenate(tokens), strict=True):
        width = int(entropy.EXTRA_BITS[tok])
        if pos + width > len(bits):
            return None
        extra = int("".join(map(str, bits[pos : pos + width])) or "0", 2)
        pos += width
        values[i] = int(entropy._SIGNED_BASE[tok]) + int(entropy._TOKEN_SIGN[tok]) * extra
    return values, coder.is_empty(), pos


#: A value no read decodes (below every token's range): what the kernel must overwrite.
UNWRITTEN = -(1 << 62)


def test_kernel_refuses_a_read_too_long_for_its_ranks():
    """count >= MAX_READ is refused before anything is allocated."""
    state, bits = kernels.initial_state(np.zeros(2, dtype=np.uint32)), np.zeros(2, dtype=np.int64)
    tables, values = np.zeros(1, dtype=np.uint8), np.zeros(1, dtype=np.int64)
    raw = np.zeros(0, dtype=np.uint8)
    status = kernels.decode_read(
        np.zeros(2, dtype=np.uint32), state, raw, bits, kernels.MAX_READ, tables, entropy.coding_tables(), values
    )
    assert status == kernels.READ_TOO_LONG


def _kernel_read(words, raw, count, tables):
    state, bits = kernels.initial_state(words), np.array([0, 8 * len(raw)], dtype=np.int64)
    values = np.full(count, UNWRITTEN, dtype=np.int64)  # the kernel must write every entry
    tables = np.ascontiguousarray(tables, dtype=np.uint8).ravel()
    status = kernels.decode_read(words, state, raw, bits, count, tables, entropy.coding_tables(), values)
    if status != kernels.READ_OK:
        return None
    return values, not state.any(), int(bits[0])


@given(
    seed=seeds,
    count=st.integers(1, 2000),
    n_words=st.integers(1, 300),
    n_raw=st.integers(0, 200),
    one_table=st.booleans(),
)
def test_kernel_decodes_any_stream_as_the_reference_does(seed, count, n_words, n_raw, one_table):
    """Arbitrary (hostile) words and extra bits: the same values, final emptiness and bits used."""
    rng = np.random.default_rng(seed)
    words = rng.integers(0, 2**32, n_words, dtype=np.uint64).astype(np.uint32)
    words[-1] |= 1  # a stream never ends in a zero word (the reader refuses it before decoding)
    raw = rng.integers(0, 256, n_raw).astype(np.uint8)
    tables = rng.integers(0, entropy.N_TABLES, 1 if one_table else count).astype(np.uint8)
    got, want = _kernel_read(words, raw, count, tables), _reference_read(words, raw, count, tables)
    assert (got is None) == (want is None)
    if got is not None:
        assert np.array_equal(got[0], want[0]) and got[1:] == want[1:]


def _band_layout(rng, n_bands: int, width: int, long_bands: bool):
    """Random band rows (from 0, some bands empty; long bands: decoded band by band) and tables
    for them (now and then one out of range)."""
    low, high = (kernels.BANDED_MIN_ROWS, 3 * kernels.BANDED_MIN_ROWS) if long_bands else (1, kernels.BANDED_MIN_ROWS)
    sizes = rng.integers(low, high, n_bands)
    sizes[rng.random(n_bands) < 0.3] = 0
    rows = np.concatenate([[0], np.cumsum(sizes)]).astype(np.int64)
    tables = rng.integers(0, entropy.N_TABLES, (n_bands, width))
    if rng.random() < 0.1:
        tables[rng.integers(n_bands), rng.integers(max(width, 1)) if width else 0 :] = entropy.N_TABLES
    return rows, tables.astype(np.uint8)


@given(
    seed=seeds,
    n_bands=st.integers(1, 12),
    width=st.integers(0, 40),
    n_words=st.integers(1, 300),
    n_raw=st.integers(0, 200),
    long_bands=st.booleans(),
)
def test_banded_read_is_the_read_with_a_table_per_value(seed, n_bands, width, n_words, n_raw, long_bands):
    """decode_bands (by band, or by value when the bands are short) decodes arbitrary (hostile)
    words and extra bits as decode_read does with each value's table: the same values, state,
    bits used and refusals."""
    rng = np.random.default_rng(seed)
    words = rng.integers(0, 2**32, n_words, dtype=np.uint64).astype(np.uint32)
    words[-1] |= 1
    raw = rng.integers(0, 256, n_raw).astype(np.uint8)
    rows, tables = _band_layout(rng, n_bands, width, long_bands)
    count = int(rows[-1]) * width
    per_value = np.repeat(tables, np.diff(rows), axis=0).ravel()
    out = []
    for decode, layout in ((kernels.decode_bands, (rows, tables)), (kernels.decode_read, (count, per_value))):
        state, bits = kernels.initial_state(words), np.array([0, 8 * len(raw)], dtype=np.int64)
        values = np.full(count, UNWRITTEN, dtype=np.int64)
        status = decode(words, state, raw, bits, *layout, entropy.coding_tables(), values)
        out.append((status, values if status == kernels.READ_OK else None, state, bits))
    (status, values, state, bits), (want_status, want, want_state, want_bits) = out
    assert status == want_status
    if status == kernels.READ_OK:
        assert np.array_equal(values, want) and np.array_equal(state, want_state) and np.array_equal(bits, want_bits)


def test_banded_read_refuses_a_layout_that_does_not_fit():
    """Band rows that do not start at 0 or fall, or values too short for them: refused, nothing written."""
    words, raw = np.array([5, 1], dtype=np.uint32), np.zeros(0, dtype=np.uint8)
    tables = np.zeros((2, 3), dtype=np.uint8)
    for rows, n_values in (([1, 2, 3], 9), ([0, 2, 1], 9), ([0, 1, 2], 5), ([0, 1], 9)):
        state, bits = kernels.initial_state(words), np.zeros(2, dtype=np.int64)
        values = np.full(n_values, UNWRITTEN, dtype=np.int64)
        rows = np.array(rows, dtype=np.int64)
        status = kernels.decode_bands(words, state, raw, bits, rows, tables, entropy.coding_tables(), values)
        assert status == kernels.READ_BAD_LAYOUT and (values == UNWRITTEN).all()
        assert np.array_equal(state, kernels.initial_state(words))


@given(seed=seeds, n_blocks=st.integers(1, 5), width=st.integers(1, 30), long_bands=st.booleans())
def test_blocks_read_by_bands_as_with_a_table_per_value(seed, n_blocks, width, long_bands):
    """SymbolReader.read_bands over one or several blocks returns what the writer wrote with each
    value's table, as read_each does; a layout of the wrong shape is a ValueError."""
    rng = np.random.default_rng(seed)
    layouts = [_band_layout(rng, 6, width, long_bands) for _ in range(n_blocks)]
    layouts = [(rows, np.minimum(tables, entropy.N_TABLES - 1)) for rows, tables in layouts]
    blocks, wanted = [], []
    for rows, tables in layouts:
        per_value = np.repeat(tables, np.diff(rows), axis=0).ravel()
        values = np.round(rng.laplace(0.0, 2.0, per_value.size) * (rng.random(per_value.size) < 0.3)).astype(np.int64)
        writer = entropy.SymbolWriter()
        writer.add(values, per_value)
        blocks.append(writer.getvalue())
        wanted.append(values)
    data = b"".join(blocks)
    offsets = np.cumsum([0] + [len(b) for b in blocks])
    readers = [ByteReader(data[a:b], int(a)) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    with entropy.symbol_budget(len(data) + (1 << 20)):
        reader = entropy.SymbolReader(readers)
        with pytest.raises(ValueError):
            reader.read_bands(np.stack([r for r, _ in layouts])[:, 1:], np.stack([t for _, t in layouts]))
        got = reader.read_bands(np.stack([r for r, _ in layouts]), np.stack([t for _, t in layouts]))
        reader.finish()
    assert np.array_equal(got, np.concatenate(wanted))


@given(seed=seeds, count=st.integers(1, 5000), scale=st.floats(0.01, 1e4))
def test_symbol_reader_returns_what_the_writer_wrote(seed, count, scale):
    """A symbol block written with constriction reads back exactly, in two reads, and ends empty."""
    rng = np.random.default_rng(seed)
    values = np.round(rng.laplace(0.0, scale, count)).astype(np.int64)
    tables = rng.integers(0, entropy.N_TABLES, count)
    writer = entropy.SymbolWriter()
    writer.add(values, tables)
    writer.add(values[::-1].copy(), entropy.FIXED_TABLE)
    data = writer.getvalue()
    with entropy.symbol_budget(len(data) + (1 << 20)):
        reader = entropy.SymbolReader(ByteReader(data))
        assert np.array_equal(reader.read(count, tables), values)
        assert np.array_equal(reader.read(count, entropy.FIXED_TABLE), values[::-1])
        reader.finish()


@given(seed=seeds, n_blocks=st.integers(1, 6), corrupt=st.booleans())
def test_blocks_read_side_by_side_as_each_alone(seed, n_blocks, corrupt):
    """read_each over several blocks returns each block's values, read alone; a block that is not
    consumed exactly is refused at its own offset."""
    rng = np.random.default_rng(seed)
    blocks, groups = [], []
    for _ in range(n_blocks):
        n = [1, int(rng.integers(0, 4)), int(rng.integers(0, 300))]
        vals = [np.round(rng.laplace(0.0, float(rng.uniform(0.1, 100)), k)).astype(np.int64) for k in n]
        tabs = [entropy.FIXED_TABLE, 40, rng.integers(0, entropy.N_TABLES, n[2])]
        writer = entropy.SymbolWriter()
        for v, t in zip(vals, tabs, strict=True):
            writer.add(v, t)
        blocks.append(writer.getvalue())
        groups.append((n, vals, tabs))
    if corrupt:  # one more group written than is read: its block ends unused
        writer = entropy.SymbolWriter()
        for v, t in zip(groups[-1][1], groups[-1][2], strict=True):
            writer.add(v, t)
        writer.add(np.arange(1, 9), entropy.FIXED_TABLE)
        blocks[-1] = writer.getvalue()
    data = b"".join(blocks)
    offsets = np.cumsum([0] + [len(b) for b in blocks])
    readers = [ByteReader(data[a:b], int(a)) for a, b in zip(offsets[:-1], offsets[1:], strict=True)]
    with entropy.symbol_budget(len(data) + (1 << 20)):
        reader = entropy.SymbolReader(readers)
        for g in range(3):
            counts = np.array([n[g] for n, _, _ in groups])
            tables = groups[0][2][g] if g < 2 else np.concatenate([tabs[2] for _, _, tabs in groups])
            got = reader.read_each(counts, tables)
            assert np.array_equal(got, np.concatenate([vals[g] for _, vals, _ in groups]))
        if not corrupt:
            reader.finish()
            return
        with pytest.raises(bstcodec.FormatError) as err:
            reader.finish()
        assert err.value.offset == int(offsets[-1])  # the end of the last block's reader


@given(seed=seeds, n_reads=st.integers(0, 8), bad=st.booleans())
def test_consecutive_reads_in_one_call_as_one_by_one(seed, n_reads, bad):
    """read_many (one kernel call) returns what read() of each group in turn returns, and leaves the
    block where they would; a table index out of range is refused."""
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 200, n_reads)
    tables = rng.integers(0, entropy.N_TABLES, n_reads)
    writer = entropy.SymbolWriter()
    groups = []
    for n, t in zip(counts, tables, strict=True):
        groups.append(np.round(rng.laplace(0.0, float(rng.uniform(0.1, 300)), n)).astype(np.int64))
        writer.add(groups[-1], int(t))
    writer.add(np.arange(5), entropy.FIXED_TABLE)
    data = writer.getvalue()
    with entropy.symbol_budget(len(data) + (1 << 20)):
        reader = entropy.SymbolReader(ByteReader(data))
        if bad and n_reads:
            with pytest.raises(bstcodec.FormatError, match="table index out of range"):
                reader.read_many(counts, np.where(np.arange(n_reads) == n_reads - 1, entropy.N_TABLES, tables))
            return
        got = reader.read_many(counts, tables)
        assert np.array_equal(got, np.concatenate([np.zeros(0, np.int64), *groups]))
        assert np.array_equal(reader.read(5, entropy.FIXED_TABLE), np.arange(5))
        reader.finish()


def test_lookup_finds_every_token_boundary():
    """The first token of each lookup bucket is the one whose cumulative range holds the bucket's start."""
    _, freq, cum, lookup = entropy.coding_tables()[:4]
    step = 1 << (kernels.PRECISION_BITS - kernels.LOOKUP_BITS)
    starts = np.arange(lookup.shape[1], dtype=np.uint64) * np.uint64(step)
    for t in range(entropy.N_TABLES):
        s = lookup[t].astype(np.int64)
        assert ((cum[t, s] <= starts) & (starts < cum[t, s + 1])).all()
        assert (cum[t, 1:] - cum[t, :-1] == freq[t]).all() and cum[t, -1] == 1 << kernels.PRECISION_BITS


@given(seed=seeds, n_runs=st.integers(1, 8), scale=st.floats(0.01, 1e4))
def test_kernel_encodes_the_words_constriction_encodes(seed, n_runs, scale):
    """Runs of flags and tokens pushed in reverse decoding order: the same words, bit for bit."""
    rng = np.random.default_rng(seed)
    starts = np.concatenate([[0], np.cumsum(rng.integers(0, 300, n_runs))]).astype(np.int64)
    tables = rng.integers(0, entropy.N_TABLES, n_runs).astype(np.int64)
    tokens = entropy.tokens_of(np.round(rng.laplace(0.0, scale, starts[-1])).astype(np.int64))
    coder = constriction.stream.stack.AnsCoder()
    for r in range(n_runs - 1, -1, -1):
        run, t = tokens[starts[r] : starts[r + 1]], int(tables[r])
        coder.encode_reverse((run[run != 0] - 1).astype(np.int32), nonzero_model(t))
        coder.encode_reverse((run != 0).astype(np.int32), zero_model(t))
    zero, freq, cum = entropy.coding_tables()[:3]
    got = kernels.encode_runs(tables, starts, tokens.astype(np.int64), zero, freq, cum)
    assert np.array_equal(got, np.asarray(coder.get_compressed(), dtype=np.uint32))


@given(seed=seeds, n=st.integers(1, 3000), n_keys=st.integers(1, 60))
def test_offset_costs_are_the_bincount_sums(seed, n, n_keys):
    """Per key and offset, the summed cost of the pairs' clipped tables, exactly as np.bincount sums them."""
    rng = np.random.default_rng(seed)
    tok = rng.integers(0, entropy.N_TOKENS, n)
    count = rng.integers(1, 50, n).astype(np.float64)
    level = rng.integers(-30, entropy.N_TABLES + 30, n)
    key = rng.integers(0, n_keys, n)
    offsets = np.arange(-8, 9)
    cost = entropy.cost_table()
    got = kernels.offset_costs(tok, count, level, key, n_keys, offsets, cost)
    for j, o in enumerate(offsets):
        t = np.clip(level + o, 0, entropy.N_TABLES - 1)
        assert np.array_equal(got[:, j], np.bincount(key, weights=count * cost[t, tok], minlength=n_keys))


def _reference_window_hashes(points: np.ndarray):
    """The windows of copies._window_hashes in plain numpy (the version the kernel replaced)."""
    g = np.diff(points, axis=0) * (1.0 / copies.HASH_GRID_MM)
    np.rint(g, out=g)
    np.clip(g, -copies.MAX_GRID_STEPS, copies.MAX_GRID_STEPS, out=g)
    moving = (np.abs(g) >= copies.ACTIVE_STEPS).any(axis=2)
    code = g[..., 0] + copies.FRAME_CODE_BASE * g[..., 1] + copies.FRAME_CODE_BASE**2 * g[..., 2]
    ok = ~np.isnan(code)
    code = np.where(ok, code, 0.0).astype(np.int64)
    n = code.shape[0] - copies.HASH_WINDOW + 1
    weights = np.random.default_rng(copies._HASH_SEED).integers(1, 2**62, size=copies.HASH_WINDOW + 1) | 1
    out = []
    picked = ((code * weights[0]) >> copies.HASH_SAMPLING_SHIFT) & (copies.HASH_SAMPLING - 1) == 0  # wrapping
    for f in range(max(n, 0)):
        for p in range(code.shape[1]):
            if not picked[f, p]:
                continue
            rows = slice(f, f + copies.HASH_WINDOW)
            if ok[rows, p].all() and moving[rows, p].any():
                out.append((f, p, int(np.sum(code[rows, p] * weights[1:]))))
    return out


@given(seed=seeds, n_frames=st.integers(1, 60), n_markers=st.integers(1, 4), missing=st.floats(0, 0.3))
def test_window_hashes_are_the_numpy_windows(seed, n_frames, n_markers, missing):
    """Sampled, unbroken, active windows and their wrapping hashes, as the numpy version finds them."""
    rng = np.random.default_rng(seed)
    points = np.cumsum(rng.normal(0, 3, (n_frames, n_markers, 3)), axis=0)
    points[rng.random((n_frames, n_markers)) < missing] = np.nan
    with np.errstate(invalid="ignore"):
        frame, marker, h = copies._window_hashes(points)
        want = _reference_window_hashes(points)
    assert list(zip(frame.tolist(), marker.tolist(), h.tolist(), strict=True)) == want


@given(seed=seeds, n=st.integers(1, 400), noise=st.sampled_from([0.0, 1e-4, 1e-2]))
def test_copy_stretches_are_the_numpy_stretches(seed, n, noise):
    """Runs near the median difference, re-centred on their rounded mean, as the numpy version cut them."""
    rng = np.random.default_rng(seed)
    d = np.repeat(rng.normal(0, 5, (4, 3)), -(-n // 4), axis=0)[:n] + rng.normal(0, noise, (n, 3))
    d[rng.random(n) < 0.05] = np.nan
    most = n // copies.MIN_FRAMES + 1
    starts, counts, offsets = (np.empty(most, np.int64), np.empty(most, np.int64), np.empty((most, 3), np.int64))
    args = (copies.TOLERANCE_MM**2, copies.MIN_FRAMES, copies.OFFSET_STEP_MM, copies.MAX_OFFSET)
    found = model_kernels.copy_stretches(d, *args, starts, counts, offsets)
    want = []
    finite = np.isfinite(d).all(axis=1)
    if finite.sum() >= copies.MIN_FRAMES:
        near = np.zeros(n + 2, dtype=np.int8)
        near[1:-1] = np.nan_to_num(((d - np.median(d[finite], axis=0)) ** 2).sum(axis=1), nan=np.inf) <= args[0]
        edges = np.flatnonzero(np.diff(near))
        for a, b in zip(edges[::2], edges[1::2], strict=True):
            if b - a < copies.MIN_FRAMES:
                continue
            offset = np.rint(d[a:b].mean(axis=0) / copies.OFFSET_STEP_MM)
            inner = np.zeros(b - a + 2, dtype=np.int8)
            inner[1:-1] = ((d[a:b] - offset * copies.OFFSET_STEP_MM) ** 2).sum(axis=1) <= args[0]
            cuts = np.flatnonzero(np.diff(inner))
            for c, e in zip(cuts[::2], cuts[1::2], strict=True):
                if e - c >= copies.MIN_FRAMES:
                    want.append((a + c, e - c, offset.tolist()))
    got = [(int(starts[i]), int(counts[i]), offsets[i].tolist()) for i in range(found)]
    assert got == want


def _reference_householder(vectors: np.ndarray, steps: np.ndarray) -> list[np.ndarray]:
    """quantise_basis's coordinates in numpy: each column's reflection applied to the columns left."""
    dim, ks = vectors.shape
    rest, coords = vectors.copy(), []
    for j in range(ks):
        x = rest[j:, j]
        norm = np.sqrt(x @ x)
        x = x / norm if norm > 0 else np.eye(dim - j)[0]
        q = quantise(x, steps[j])
        if not q.any():
            q[np.argmax(np.abs(x))] = 1 if x[np.argmax(np.abs(x))] >= 0 else -1
        coords.append(q)
        w = q / np.sqrt(float(q.astype(np.float64) @ q))
        w[0] -= 1.0
        if w @ w > 0:
            rest[j:, j + 1 :] -= np.outer(w * (2.0 / (w @ w)), w @ rest[j:, j + 1 :])
    return coords


@given(seed=seeds, dim=st.integers(1, 40), share=st.floats(0.05, 1.0), log_step=st.floats(-14, 1))
def test_householder_coordinates_are_the_numpy_ones(seed, dim, share, log_step):
    """The same integer coordinates as the numpy loop, and a decoded basis that is orthonormal."""
    rng = np.random.default_rng(seed)
    ks = max(1, int(dim * share))
    vectors = np.linalg.qr(rng.normal(size=(dim, dim)))[0][:, :ks]
    steps = 2.0 ** (log_step + rng.uniform(-1, 1, ks))
    coords, basis = quantise_basis(vectors, steps)
    want = _reference_householder(vectors, steps)
    assert all(np.array_equal(a, b) for a, b in zip(coords, want, strict=True))
    assert np.allclose(basis.T @ basis, np.eye(ks), atol=1e-12)


@given(seed=seeds, n=st.integers(0, 5000), step=st.floats(1e-3, 1e3), rounding=st.sampled_from([0.5, 0.3, 0.1]))
def test_quantisation_error_is_the_quantiser_error(seed, n, step, rounding):
    """The summed squared error of sign(c) floor(|c| / step + rounding) step, as quantise makes it."""
    c = np.random.default_rng(seed).laplace(0, 10, n)
    want = np.sum((c - quantise(c, step, rounding) * step) ** 2)
    assert np.isclose(model_kernels.quantisation_error(np.abs(c), step, rounding), want, rtol=1e-12, atol=0)


def test_kernels_compile_without_a_writable_cache(monkeypatch):
    """Where numba finds no writable cache folder (it raises at decoration), the loops compile uncached."""
    import numba

    real = numba.njit

    def no_cache(*args, **kwargs):
        if kwargs.get("cache"):
            raise RuntimeError("cannot cache function 'f': no locator available for file 'f.py'")
        return real(*args, **kwargs)

    monkeypatch.setattr(numba, "njit", no_cache)

    @kernels.compiled
    def twice(x):
        return 2 * x

    assert twice(21) == 42


@given(seed=seeds, n=st.integers(0, 3000), bits=st.integers(0, 40))
def test_unique_counts_is_numpy_unique(seed, n, bits):
    """Radix-sorted distinct codes and counts, as np.unique gives them, for any width."""
    rng = np.random.default_rng(seed)
    high = 1 << bits
    pool = rng.integers(0, high, size=max(1, n // 4)) if n else np.zeros(0, dtype=np.int64)
    codes = rng.choice(pool, size=n).astype(np.int64) if n else np.zeros(0, dtype=np.int64)
    values, counts = kernels.unique_counts(codes, bits)
    expected_values, expected_counts = np.unique(codes, return_counts=True)
    np.testing.assert_array_equal(values, expected_values)
    np.testing.assert_array_equal(counts, expected_counts)


@given(seed=seeds, n=st.integers(0, 3000), n_tables=st.integers(1, 96))
def test_group_by_table_is_a_stable_sort_and_a_count(seed, n, n_tables):
    """The values in the format's order (by table, stable) and the count per table, as numpy gives them."""
    rng = np.random.default_rng(seed)
    tables = rng.integers(0, n_tables, size=n).astype(np.uint8)
    values = rng.integers(-1000, 1000, size=n)
    grouped, counts = kernels.group_by_table(values, tables, n_tables)
    np.testing.assert_array_equal(grouped, values[np.argsort(tables, kind="stable")])
    np.testing.assert_array_equal(counts, np.bincount(tables, minlength=n_tables))


@given(seed=seeds, n=st.integers(0, 3000), bits=st.sampled_from([1, 8, 17, 40, 64]))
def test_radix_order_is_a_stable_argsort(seed, n, bits):
    """The order that sorts unsigned 64-bit keys, ties in their first order, as numpy's stable argsort gives it."""
    rng = np.random.default_rng(seed)
    keys = (
        rng.integers(0, 2**bits, size=n, dtype=np.uint64, endpoint=False)
        if bits < 64
        else rng.integers(0, 2**64 - 1, size=n, dtype=np.uint64, endpoint=True)
    )
    np.testing.assert_array_equal(model_kernels.radix_order(keys), np.argsort(keys, kind="stable"))


@given(seed=seeds, n=st.integers(1, 3000), spread=st.floats(0.0, 60.0))
def test_log_bins_are_numpys_bincounts(seed, n, spread):
    """Counts and energy sums per log-energy bin, bit for bit as np.bincount gives them."""
    rng = np.random.default_rng(seed)
    e = np.exp2(rng.uniform(-spread, spread, size=n))
    bins = np.floor(np.log2(e) * 8).astype(np.int64)
    bins -= bins.min()
    count, energy = kernels.log_bins(np.log2(e), e, 8)
    np.testing.assert_array_equal(count, np.bincount(bins).astype(np.float64))
    np.testing.assert_array_equal(energy, np.bincount(bins, weights=e))


@given(
    seed=seeds,
    frames=st.integers(0, 60),
    markers=st.integers(1, 9),
    layout=st.sampled_from(["C", "F", "frames-last"]),
    single=st.booleans(),
)
def test_squared_distances_are_numpys_bit_for_bit(seed, frames, markers, layout, single):
    """Squared 3D distances of any layout and precision, as numpy's elementwise formula gives them."""
    from bstcodec.motion import squared_distances, valid_mask

    rng = np.random.default_rng(seed)
    reference = rng.normal(0, 1000, size=(frames, markers, 3)).astype(np.float32 if single else np.float64)
    reference[rng.random((frames, markers)) < 0.2] = np.nan
    if layout == "F":
        reference = np.asfortranarray(reference)
    elif layout == "frames-last":  # a C3D reader's (4, P, F) buffer seen as (F, P, 3)
        reference = np.ascontiguousarray(reference.transpose(2, 1, 0)).transpose(2, 1, 0)
    decoded = reference + rng.normal(0, 2, size=reference.shape)
    mask = valid_mask(reference)
    diff = np.subtract(decoded, reference, dtype=np.float64)
    with np.errstate(invalid="ignore"):
        diff *= diff
        expected = (diff[..., 0] + diff[..., 1] + diff[..., 2])[mask]
    np.testing.assert_array_equal(squared_distances(reference, decoded, mask), expected)


@given(seed=seeds, lengths=st.lists(st.integers(1, 80), min_size=1, max_size=8), inverse=st.booleans())
def test_short_run_transforms_are_scipys(seed, lengths, inverse):
    """runs.analyse and runs.synthesize_into: direct sums (runs up to SHORT_RUN, 32) and pocketfft
    (longer runs), on runs of mixed lengths of one column: scipy's per run to float64 rounding, and
    each the other's inverse."""
    from bstcodec.model import runs

    rng = np.random.default_rng(seed)
    counts = rng.integers(1, 4, size=len(lengths))
    run_length = np.repeat(lengths, counts)
    values = rng.normal(0, 100, size=int(run_length.sum()))
    starts = np.concatenate([[0], np.cumsum(run_length)[:-1]])
    n = len(values)  # (coefficient i sits at frame i of the one column)
    lay = runs.Layout(np.zeros(n, dtype=np.int64), np.arange(n), np.zeros(n, dtype=np.int64), starts, run_length, [n])

    def forward(v: np.ndarray) -> np.ndarray:
        return runs.analyse(v[:, None], lay)

    def backward(v: np.ndarray) -> np.ndarray:
        x = np.zeros((n, 1))
        runs.synthesize_into(x, v, 1.0, lay)
        return x[:, 0]

    got = (backward if inverse else forward)(values)
    fn = scipy.fft.idct if inverse else scipy.fft.dct
    pieces = [fn(values[a : a + n], type=2, norm="ortho") for a, n in zip(starts, run_length, strict=True)]
    want = np.concatenate(pieces)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * max(1.0, np.abs(values).max()))
    np.testing.assert_allclose((forward if inverse else backward)(got), values, rtol=0, atol=1e-9)


@pytest.mark.parametrize("direct", [True, False], ids=["pocketfft", "scipy.fft"])
@given(seed=seeds, n=st.integers(1, 300), kept=st.integers(0, 300), columns=st.integers(1, 5))
def test_the_bases_transforms_are_scipy_fft_s_bit_for_bit(direct, seed, n, kept, columns):
    """bases.dct, idct (zero-padded), idct_in_place and dct_in_place on a strided view give
    scipy.fft's orthonormal DCT-II and its inverse bit for bit, whether they call pocketfft
    directly (which this scipy allows) or scipy.fft."""
    from unittest import mock

    from bstcodec.model import bases

    assert bases._pocketfft() is not None, "scipy.fft's pocketfft is gone or differs: transforms pay the dispatch"
    rng = np.random.default_rng(seed)
    x = rng.normal(0, 100, size=(n, columns))
    c = x[: min(kept, n)]
    inverse = scipy.fft.idct(x, type=2, norm="ortho", axis=0)
    with mock.patch.object(bases, "_pocketfft", bases._pocketfft if direct else lambda: None):
        assert np.array_equal(bases.dct(x), scipy.fft.dct(x, type=2, norm="ortho", axis=0))
        assert np.array_equal(bases.idct(c, n), scipy.fft.idct(c, type=2, n=n, norm="ortho", axis=0))
        wide = np.hstack([x, x[:, :1]])
        view = wide[:, :columns]  # (as the synthesis transforms its stack, the last column left alone)
        bases.idct_in_place(view, axis=0)
        assert np.array_equal(view, inverse) and np.array_equal(wide[:, columns], x[:, 0])
        bases.dct_in_place(view, axis=0)
        assert np.array_equal(view, scipy.fft.dct(inverse, type=2, norm="ortho", axis=0))
        with pytest.raises(ValueError, match="coefficients"):
            bases.idct(x, n - 1)
