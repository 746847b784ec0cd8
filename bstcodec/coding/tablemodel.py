"""The probability model of the coefficients: which token table codes each one.

Coefficient (u, k) of segment s (length L) is coded with table

    clip(P[k, gp(b)] + B[b] + G[s, gg(b)], 0, N_TABLES - 1),   b = band(u, L)

where ``band`` groups DCT rows by normalised frequency u / L (half-octave bands,
DC alone), ``gp(b) = b * NP // N_BANDS`` and ``gg(b) = b * NG // N_BANDS`` merge
bands into NP and NG groups. P is the level of each PCA component, B the shape
of the spectrum, G the loudness of each segment: an additive model in the log
domain (table t has Laplace scale 2**(t/4) up to a constant).

``coef_tables`` is the format (decoder and encoder); ``fit`` is an encoder's
choice of P, B and G, by coordinate descent on the exact coded size.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .entropy import FIXED_TABLE, N_TABLES, N_TOKENS, cost_table, magnitude_class, tokens_of

#: Row u > 0 of a segment of length L is in band 1 + magnitude_class((u << BAND_RESOLUTION_BITS) // L).
BAND_RESOLUTION_BITS = 10
N_BANDS = 1 + int(magnitude_class(np.array([(1 << BAND_RESOLUTION_BITS) - 1]))[0]) + 1
#: P is predicted from the previous component, starting from this table.
P_START = FIXED_TABLE
#: Offsets tried per coordinate-descent step for G, and for P and B.
GAIN_OFFSETS = np.arange(-8, 9)
LEVEL_OFFSETS = np.arange(-4, 5)
#: Coordinate-descent rounds over (G, B, P).
FIT_ROUNDS = 2


@dataclass
class TableModel:
    """P (Ks x NP) and B (N_BANDS); the segment gains G live with the segments."""

    n_p: int
    n_g: int
    p: np.ndarray
    b: np.ndarray


#: 1 + magnitude_class(x) for x < 2**BAND_RESOLUTION_BITS (u < length, so (u << bits) // length is one of these).
BAND_OF_RATIO = 1 + magnitude_class(np.arange(1 << BAND_RESOLUTION_BITS))
#: The first of those ratios in each band 1 .. N_BANDS - 1, and 2**BAND_RESOLUTION_BITS for the end.
_FIRST_RATIO = np.append(np.searchsorted(BAND_OF_RATIO, np.arange(1, N_BANDS)), 1 << BAND_RESOLUTION_BITS)


def band_of(u: np.ndarray, length: np.ndarray | int) -> np.ndarray:
    """Band of DCT index ``u`` < ``length`` of a transform of ``length`` samples: 0 for u = 0, else by u / length."""
    u = np.asarray(u, dtype=np.int64)
    out = BAND_OF_RATIO[(u << BAND_RESOLUTION_BITS) // length]
    out[u == 0] = 0
    return out


def group(b: np.ndarray, n: int) -> np.ndarray:
    """Band group of bands ``b`` when N_BANDS bands are merged into ``n`` groups."""
    return (b * n) // N_BANDS


def coef_tables(model: TableModel, gains: np.ndarray, kt: int, length: int) -> np.ndarray:
    """(kt, Ks) table indices of one segment's coefficients (uint8)."""
    return segment_tables(model, np.asarray(gains)[None], np.array([kt]), np.array([length]))


def band_tables(model: TableModel, gains: np.ndarray) -> np.ndarray:
    """(segments x N_BANDS x Ks) table indices: the table of every (segment, band, component), uint8.

    Segment s has gains ``gains[s]``; the tables of a row depend on its segment and band only.
    (Summed in int16, a quarter of int64's memory: P, B and G are a few hundred at most.)
    """
    every = np.arange(N_BANDS)
    levels = model.p.astype(np.int16)[:, group(every, model.n_p)].T  # band x component
    loudness = model.b[None, :] + np.asarray(gains)[:, group(every, model.n_g)]  # segment x band
    per_band = levels[None, :, :] + loudness.astype(np.int16)[:, :, None]
    return np.clip(per_band, 0, N_TABLES - 1, out=per_band).astype(np.uint8)


def band_rows(kt: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Where each band's rows start among the first ``kt[s]`` DCT rows of segment s
    (``lengths[s]`` frames), then ``kt[s]``: (segments x N_BANDS + 1), int64.

    Bands grow with the row: band b > 0 starts at the first row u >= 1 whose
    ``(u << BAND_RESOLUTION_BITS) // length`` reaches the band's first ratio, i.e. at
    ``ceil(ratio * length / 2**BAND_RESOLUTION_BITS)``.
    """
    kt = np.asarray(kt, dtype=np.int64)[:, None]
    lengths = np.asarray(lengths, dtype=np.int64)[:, None]
    out = np.zeros((len(kt), N_BANDS + 1), dtype=np.int64)
    out[:, 1:] = np.minimum(np.maximum(-((-_FIRST_RATIO * lengths) >> BAND_RESOLUTION_BITS), 1), kt)
    return out


def segment_tables(model: TableModel, gains: np.ndarray, kt: np.ndarray, lengths: np.ndarray) -> np.ndarray:
    """Table indices of the coefficients of several segments, one after the other ((sum of kt) x Ks, uint8).

    Segment s has gains ``gains[s]``, ``kt[s]`` rows and ``lengths[s]`` frames: its rows take
    their (segment, band) row of :func:`band_tables`.
    """
    per_band = band_tables(model, gains)
    kt = np.asarray(kt, dtype=np.int64)
    if len(kt) == 1:  # one segment (most files, and coef_tables): its rows' bands directly
        return per_band[0, band_of(np.arange(kt[0]), int(np.asarray(lengths)[0]))]
    segment = np.repeat(np.arange(len(kt)), kt)
    row = np.arange(len(segment)) - np.repeat(np.cumsum(kt) - kt, kt)
    return per_band[segment, band_of(row, np.asarray(lengths, dtype=np.int64)[segment])]


def entry_tables(model: TableModel, gains: np.ndarray, col: np.ndarray, band: np.ndarray) -> np.ndarray:
    """Table of each coefficient of one segment given its component ``col`` and ``band`` (mask-adaptive runs).

    The formula of :func:`segment_tables`, per entry instead of per (row, column): the
    segment's (band, component) tables of :func:`band_tables`, taken at each entry.
    """
    per_band = band_tables(model, np.asarray(gains)[None])[0]
    return per_band.ravel()[band * per_band.shape[1] + col]


def fit(coefs: list, lengths: np.ndarray, ks: int, n_p: int, n_g: int) -> tuple[TableModel, np.ndarray]:
    """Choose P, B and G for quantised coefficients.

    ``coefs`` holds per segment a kt_s x Ks array, or (values, component, band)
    arrays (mask-adaptive runs).

    Coordinate descent on the exact coded size. Every term depends on the
    coefficient only through its cell (segment, component, band) and token, so
    the descent runs on the distinct (cell, token) pairs, weighted by count.

    Returns the model and the (n_segments, NG) gains.
    """
    n_seg = len(coefs)
    p = np.full((ks, n_p), P_START, dtype=np.int64)
    bb = np.zeros(N_BANDS, dtype=np.int64)
    gains = np.zeros((n_seg, n_g), dtype=np.int64)
    pairs = _cell_tokens(coefs, lengths, ks)
    if pairs is None or ks == 0:
        return TableModel(n_p, n_g, p, bb), gains
    tok, k, b, s, count = pairs
    key_p = k * n_p + group(b, n_p)
    key_g = s * n_g + group(b, n_g)
    hist = np.bincount(key_p * N_TOKENS + tok, weights=count, minlength=ks * n_p * N_TOKENS)
    p_flat = np.argmin(hist.reshape(ks * n_p, N_TOKENS) @ cost_table().T, axis=1)
    g_flat = gains.ravel()
    for _ in range(FIT_ROUNDS):
        g_flat = _best_offsets(tok, count, p_flat[key_p] + bb[b], key_g, n_seg * n_g, GAIN_OFFSETS, g_flat)
        bb = _best_offsets(tok, count, p_flat[key_p] + g_flat[key_g], b, N_BANDS, LEVEL_OFFSETS, bb)
        p_flat = _best_offsets(tok, count, bb[b] + g_flat[key_g], key_p, ks * n_p, LEVEL_OFFSETS, p_flat)
    used_p = np.bincount(key_p, minlength=ks * n_p) > 0
    p = _fill_unused_columns(p_flat.reshape(ks, n_p), used_p.reshape(ks, n_p))
    bb = np.where(np.bincount(b, minlength=N_BANDS) > 0, bb, 0)
    g_flat = np.where(np.bincount(key_g, minlength=n_seg * n_g) > 0, g_flat, 0)
    return TableModel(n_p, n_g, p, bb), g_flat.reshape(n_seg, n_g)


def fit_gains(coefs: list, lengths: np.ndarray, model: TableModel) -> np.ndarray:
    """The segment gains G (n_segments x NG) for fixed P and B (a block of a longer recording)."""
    n_seg, ks = len(coefs), model.p.shape[0]
    gains = np.zeros(n_seg * model.n_g, dtype=np.int64)
    pairs = _cell_tokens(coefs, lengths, ks)
    if pairs is None or ks == 0:
        return gains.reshape(n_seg, model.n_g)
    tok, k, b, s, count = pairs
    base = model.p[k, group(b, model.n_p)] + model.b[b]
    key = s * model.n_g + group(b, model.n_g)
    gains = _best_offsets(tok, count, base, key, n_seg * model.n_g, GAIN_OFFSETS, gains)
    gains = np.where(np.bincount(key, minlength=n_seg * model.n_g) > 0, gains, 0)
    return gains.reshape(n_seg, model.n_g)


def _cell_tokens(coefs, lengths, ks):
    """Distinct (token, component, band, segment) of the coefficients, with their counts."""
    codes = []
    for s, (q, length) in enumerate(zip(coefs, lengths, strict=True)):
        values, cell = _segment_cells(q, int(length), s, ks)
        if values.size:
            code = tokens_of(values)
            code += cell * N_TOKENS
            codes.append(code)
    if not codes:
        return None
    from .kernels import unique_counts

    space = len(coefs) * ks * N_BANDS * N_TOKENS
    joined = codes[0] if len(codes) == 1 else np.concatenate(codes)
    unique, count = unique_counts(joined.astype(np.int64, copy=False), max(space - 1, 0).bit_length())
    tok = unique % N_TOKENS
    cell = unique // N_TOKENS
    band = cell % N_BANDS
    comp = (cell // N_BANDS) % ks
    seg = cell // (N_BANDS * ks)
    return tok, comp, band, seg, count.astype(np.float64)


def _segment_cells(q, length: int, s: int, ks: int) -> tuple[np.ndarray, np.ndarray]:
    """Values of segment ``s`` and their cells (s * Ks + component) * N_BANDS + band.

    ``q`` is a Kt x Ks block (cells by broadcasting) or (values, component, band) arrays.
    """
    if isinstance(q, tuple):
        values, comp, band = q
        return values, (s * ks + comp) * N_BANDS + band
    cell = (s * ks + np.arange(ks))[None, :] * N_BANDS + band_of(np.arange(q.shape[0]), length)[:, None]
    return q.ravel(), cell.ravel()


def _best_offsets(tok, count, base, key, n_keys, offsets, current) -> np.ndarray:
    """For each key, the value (current + offset) minimising the cost given ``base`` (the first of equals)."""
    from .kernels import offset_costs

    costs = offset_costs(tok, count, base + current[key], key, n_keys, offsets, cost_table())
    return current + offsets[np.argmin(costs, axis=1)]


def _fill_unused_columns(p: np.ndarray, used: np.ndarray) -> np.ndarray:
    """Unused entries copy the previous component's value (a zero delta)."""
    out = p.copy()
    for k in range(p.shape[0]):
        prev = out[k - 1] if k else np.full(p.shape[1], P_START)
        out[k] = np.where(used[k], p[k], prev)
    return out
