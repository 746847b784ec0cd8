"""Scalar quantisers and the rules that derive the steps of the model's parts."""

from __future__ import annotations

import numpy as np

from .bitstream import MAX_STEP_EXPONENT
from .entropy import MAX_MAGNITUDE
from .errors import BudgetError

#: Rounding offset of a plain round-to-nearest quantiser.
ROUND_NEAREST = 0.5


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


def pow2_exponents(ideal: np.ndarray, base: float) -> np.ndarray:
    """Integer e with ``ldexp(base, e)`` nearest (in log scale) to each ideal step."""
    with np.errstate(divide="ignore"):
        e = np.round(np.log2(np.asarray(ideal, dtype=np.float64) / base))
    e = np.where(np.isfinite(e), e, MAX_STEP_EXPONENT)
    return np.clip(e, -MAX_STEP_EXPONENT, MAX_STEP_EXPONENT).astype(np.int64)


def basis_exponents(energy: np.ndarray, coef_step: float, factor: float) -> np.ndarray:
    """Step exponents of the basis columns, relative to ``coef_step``.

    An error δ in every entry of column k adds about energy_k * δ² to the squared
    reconstruction error, as a coefficient error of δ·sqrt(energy_k) would: so the
    step of column k is ``factor * coef_step / sqrt(energy_k)``, rounded to a power
    of two times ``coef_step``.
    """
    sigma = np.sqrt(np.maximum(energy, np.finfo(float).tiny))
    return pow2_exponents(factor * coef_step / sigma, coef_step)
