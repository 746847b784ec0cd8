"""Scalar quantisers and the rules that derive the steps of the model's parts."""

from __future__ import annotations

import numpy as np

from ..coding.entropy import MAX_MAGNITUDE, token_costs
from ..errors import BudgetError
from ..format.values import MAX_STEP_EXPONENT

#: Rounding offset of a plain round-to-nearest quantiser.
ROUND_NEAREST = 0.5
#: Quantised magnitudes stay below MAX_MAGNITUDE / 2 when steps come from representable_step, rounding
#: included, so that the difference of two of them (SHAP stores the mean's) is still a symbol.
STEP_HEADROOM = MAX_MAGNITUDE // 2 - 1


def quantise(x: np.ndarray, step: float, rounding: float = ROUND_NEAREST) -> np.ndarray:
    """Uniform quantiser with a dead zone: sign(x) * floor(|x| / step + rounding).

    ``rounding`` = 0.5 rounds to nearest; smaller values widen the zero bin and
    pull magnitudes down (cheaper, slightly larger error). Reconstruction is
    ``q * step``.
    """
    scaled = np.abs(x) / step + rounding
    if scaled.size and not np.all(scaled <= MAX_MAGNITUDE):
        raise BudgetError("quantiser step too small for the data range (use a larger error budget)")
    return (np.sign(x) * np.floor(scaled)).astype(np.int64)


def rdo_levels(c: np.ndarray, step: float, tables: np.ndarray, weight: float) -> tuple[np.ndarray, float]:
    """Rate–distortion quantiser: each value takes the level l among 0, floor(|c| / step) and
    floor(|c| / step) + 1 (sign of c) that minimises (|c| / step - l)² + weight * bits(l), its bits
    under its table (``tables``, the shape of ``c``; the first of equal costs, in that order).
    Reconstruction is ``q * step``. Returns the levels and their squared error, sum (|c| - |q| step)².

    A dead-zone quantiser zeroes below one fixed threshold; this one zeroes a value where a
    non-zero level is dear (a table that expects zeros) and keeps it where it is cheap.
    """
    from .kernels import rdo_levels as levels_of

    flat = np.ascontiguousarray(c, dtype=np.float64).ravel()
    if flat.size and not float(np.abs(flat).max()) / step + 1 <= MAX_MAGNITUDE:
        raise BudgetError("quantiser step too small for the data range (use a larger error budget)")
    out = np.empty(flat.size, dtype=np.int64)
    t = np.ascontiguousarray(tables, dtype=np.int64).ravel()
    error = levels_of(flat, float(step), t, float(weight), token_costs(), out)
    return out.reshape(np.shape(c)), error * step * step


def representable_step(values: np.ndarray, step: float) -> float:
    """``step``, enlarged if needed so that every quantised value fits in a symbol, as the file stores it
    (:func:`stored_step`)."""
    peak = float(np.abs(values).max(initial=0.0))
    return stored_step(max(step, peak / STEP_HEADROOM))


#: The largest step a file stores (spec §6, §8: steps are float32).
MAX_STORED_STEP = float(np.finfo(np.float32).max)


def stored_step(step: float) -> float:
    """``step`` as the file stores it: the nearest float32 at or above it (at most MAX_STORED_STEP)."""
    single = np.float32(min(step, MAX_STORED_STEP))
    if float(single) < step and single < np.float32(MAX_STORED_STEP):
        single = np.nextafter(single, np.float32(np.inf))
    return float(single)


def pow2_exponents(ideal: np.ndarray, base: float) -> np.ndarray:
    """Integer e with ``ldexp(base, e)`` nearest (in log scale) to each ideal step."""
    with np.errstate(divide="ignore"):
        e = np.round(np.log2(np.asarray(ideal, dtype=np.float64) / base))
    e = np.where(np.isfinite(e), e, MAX_STEP_EXPONENT)
    return np.clip(e, -MAX_STEP_EXPONENT, MAX_STEP_EXPONENT).astype(np.int64)


def basis_exponents(energy: np.ndarray, coef_step: float, factor: float, dim: int) -> np.ndarray:
    """Step exponents of the Ks basis columns, relative to ``coef_step``.

    A step δ on the D - k Householder coordinates of column k adds about
    energy_k (D - Ks) δ² / 12 of squared error (the part of the error leaving the
    basis span) for D - k entries; equating its rate–distortion slope with the
    coefficients' (Δ² / 12 per coefficient) gives
    δ_k = factor * Δ / sqrt(energy_k) * sqrt((D - k) / (D - Ks)), rounded to a
    power of two times Δ.
    """
    ks = len(energy)
    sigma = np.sqrt(np.maximum(energy, np.finfo(float).tiny))
    spread = np.sqrt((dim - np.arange(ks)) / max(dim - ks, 1))
    ideal = factor * coef_step / sigma * spread
    # Unit-vector entries are <= 1: keep every step >= 1 / STEP_HEADROOM.
    return np.maximum(pow2_exponents(ideal, coef_step), pow2_exponents(1 / STEP_HEADROOM, coef_step))


def quantise_basis(vectors: np.ndarray, steps: np.ndarray) -> tuple[list[np.ndarray], np.ndarray]:
    """Quantise orthonormal columns as Householder coordinates (see :func:`bases.householder_basis`).

    Column j is expressed in the orthogonal complement of the already *decoded*
    columns, so that quantisation errors do not accumulate: its coordinates are
    those of ``vectors[:, j]`` after the reflections of columns 0..j-1, which are
    applied to the columns still to quantise only (never to a D x D matrix).

    Returns
    -------
    coords, basis
        The integer coordinates of each column (D - j of them) and the decoded basis.
    """
    from .bases import householder_basis
    from .kernels import householder_coordinates

    dim, ks = vectors.shape
    sizes = dim - np.arange(ks)
    flat = np.empty(int(sizes.sum()), dtype=np.int64)
    vectors = np.ascontiguousarray(vectors, dtype=np.float64)
    if not householder_coordinates(vectors, np.asarray(steps, dtype=np.float64), float(MAX_MAGNITUDE), flat):
        raise BudgetError("quantiser step too small for the data range (use a larger error budget)")
    coords = np.split(flat, np.cumsum(sizes)[:-1]) if ks else []
    return coords, householder_basis(coords, dim)
