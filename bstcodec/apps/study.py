"""``bstc study``: the experiments of the paper on your own recordings, with figures.

For each recording (paper §3, with the codec's 3D RMSE over the valid samples):

1. Basis pairs (paper Figs. 1-3): the RMSE of PCA-PCA, PCA-DCT, DCT-PCA and
   DCT-DCT (shape-temporal) for every Ks, Kt in 1..20 (``grid.csv``, ``grid.png``).
2. α sweep (paper Fig. 5): for N in {2^2, 2^5, 2^10, 2^15, 2^20} (those <= F·3P),
   the RMSE over the Ks range of §3.3 against α = Ks / (Ks + Kt), for PCA-PCA and
   PCA-DCT, with α_opt (``sweep.csv``, ``sweep.png``).
3. 20-80 vs optimal (paper Fig. 4): RMSE of PCA-DCT relative to PCA-PCA.
4. Beyond the paper: the bytes each configuration costs with its bases
   (``bytes.csv``, ``bytes.png``), and the real ``.bst`` size of PCA-DCT at α_opt.
5. ``summary.json`` / ``summary.md``, per recording and aggregated.

The figures need matplotlib (the ``plot`` extra of pyproject.toml); without it the
tables (CSV, JSON, Markdown) are written alone and a warning says how to get the figures.

The model is the codec's: S (F x 3P, markers with a valid sample, gaps filled by
linear interpolation, :func:`bstcodec.model.bilinear.analyse` with ``smooth=False``, so that
the study does not move with the codec's own fill) minus its mean shape, bases fitted on the centred
data, reconstruction Θ C Bᵀ + mean with C = Θᵀ S B (eq. 7). The RMSE is exact over
the valid samples only: the all-entries error from Parseval (tail sums, so tiny errors
stay precise) minus the error at the filled samples, from one quadratic expansion for
the whole grid and evaluated at those samples only for the sweep.
Both PCA bases come from the thin SVD of the centred S (F x 3P) through its 3P x 3P
scatter matrix (the dual of the F x F trajectory problem): no F x F matrix is
ever formed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import numpy as np

from ..errors import BstError, DataLossWarning, InputError, OutputError, UsageError
from ..model import bases
from ..model.bilinear import analyse
from ..model.budget import PAPER_ALPHA
from ..motion import XYZ, Motion

#: Basis pairs of the study, spelled shape-temporal as in ``grid.csv``. The DCT shape
#: basis runs over S's columns as in eq. 1: x, y, z interleaved per marker.
PAIRS = ("pca-pca", "pca-dct", "dct-pca", "dct-dct")
#: Robustness check only (not in ``grid.csv``): DCT shape basis over the coordinates
#: blocked by axis (all x, then all y, then all z), where a translation is smooth.
BLOCKED_PAIRS = ("dctb-pca", "dctb-dct")
#: Pairs of the α sweep (paper §3.3 drops the DCT shape basis).
SWEEP_PAIRS = ("pca-pca", "pca-dct")
#: Largest Ks and Kt of the basis-pair grid (paper §3.2).
GRID_MAX = 20
#: Coefficient counts N of the α sweep (paper §3.3; 2^30 and 2^50 exceed any F·3P here).
SWEEP_EXPONENTS = (2, 5, 10, 15, 20)
SWEEP_NS = tuple(2**e for e in SWEEP_EXPONENTS)
#: The 20-80 rule: share of shape vectors (the codec's paper-model default).
ALPHA_2080 = PAPER_ALPHA
#: The paper's claims: PCA-PCA optimum, and the interval of the PCA-DCT optimum.
PAPER_PCA_PCA_ALPHA = 0.5
PAPER_PCA_DCT_RANGE = (0.1, 0.3)
#: Tolerance on |α_opt - 0.5| for "PCA-PCA optimum at 0.5" (α is quantised by integer Ks, Kt).
PCA_PCA_ALPHA_TOL = 0.05
#: Singular values below this fraction of the largest are round-off of the D x D
#: eigenproblem (energies are exact to ~1e-16 of the largest): the rank cut.
RANK_RTOL = 1e-6
#: Relative RMSE difference under which sweep configurations tie for the optimum.
TIE_RTOL = 1e-12
#: Relative RMSE difference under which two basis pairs count as equally good.
COMPARE_RTOL = 1e-9
#: Configurations within this relative RMSE of the optimum are "near optimal".
NEAR_OPTIMAL_RTOL = 0.05
#: RMSE (mm) below which a model reproduces the data exactly (ratios to it are undefined).
EXACT_RMSE_MM = 1e-6
#: Smallest RMSE drawn on the logarithmic axes (1 µm); exact models sit on it.
DISPLAY_FLOOR_MM = 1e-3
#: Exponents k of the extra N = 2^k at which the bytes view evaluates PCA-DCT with the 20-80 rule.
BYTES_VIEW_EXPONENTS = range(2, 31)
#: Bytes per stored number in the plain byte model (IEEE float32).
FLOAT32_BYTES = 4
#: RMSE targets tried for the real coder, as multiples of the model's truncation RMSE.
CODEC_RMSE_FACTORS = (1.1, 1.5, 2.0)
#: Values per block when evaluating errors at the filled samples (bounds memory to ~8 MB).
BLOCK_VALUES = 1 << 20
#: Fewest frames a study needs (one centred frame is all zeros).
MIN_FRAMES = 2
#: Significant digits of the floats in ``summary.json`` and the CSV files.
JSON_DIGITS = 6
CSV_DIGITS = 9
#: Figure resolution.
FIGURE_DPI = 110

GRID_FILE, GRID_FIGURE = "grid.csv", "grid.png"
SWEEP_FILE, SWEEP_FIGURE = "sweep.csv", "sweep.png"
BYTES_FILE, BYTES_FIGURE = "bytes.csv", "bytes.png"
SUMMARY_JSON, SUMMARY_MD = "summary.json", "summary.md"
ALPHA_FIGURE, FIG4_FIGURE = "alpha_opt.png", "fig4.png"
RECORDING_FILES = (GRID_FILE, GRID_FIGURE, SWEEP_FILE, SWEEP_FIGURE, BYTES_FILE, BYTES_FIGURE, SUMMARY_JSON)
REPORT_FILES = (SUMMARY_JSON, SUMMARY_MD, ALPHA_FIGURE, FIG4_FIGURE)
#: The figures among those files: drawn only when matplotlib is installed (the tables are written without it).
FIGURE_FILES = frozenset((GRID_FIGURE, SWEEP_FIGURE, BYTES_FIGURE, ALPHA_FIGURE, FIG4_FIGURE))
#: The pip extra that installs matplotlib (pyproject.toml's ``plot``), named in the hint when it is missing.
FIGURES_EXTRA = "bstcodec[plot]"
NO_FIGURES_HINT = f"no figures: they need matplotlib (pip install '{FIGURES_EXTRA}'); the tables are written"


# --------------------------------------------------------------------------- data


@dataclass
class Prepared:
    """A recording ready for the study: centred S, its thin SVD and its filled samples.

    Attributes
    ----------
    xc
        (F, D) gap-filled coordinates minus the mean shape, D = 3Pm, columns
        x, y, z interleaved per marker (paper eq. 1).
    valid
        (F, Pm) validity of each modelled sample.
    u, s, v
        Thin SVD of ``xc`` cut at its numerical rank r: ``xc ≈ u diag(s) vᵀ``,
        from the dual: ``v`` (D x r), the PCA shape basis, are the eigenvectors
        of the D x D scatter xcᵀ xc (:func:`bstcodec.model.bases.pca`, as the codec);
        ``u = xc v / s`` (F x r) are the eigenvectors of the F x F matrix xc xcᵀ
        with non-zero energy, the PCA trajectory basis.
    cut
        Energy of the singular values below the rank cut (round-off level).
    """

    xc: np.ndarray
    valid: np.ndarray
    u: np.ndarray
    s: np.ndarray
    v: np.ndarray
    cut: float = 0.0

    @property
    def n_frames(self) -> int:
        return self.xc.shape[0]

    @property
    def dim(self) -> int:
        return self.xc.shape[1]

    @property
    def n_markers(self) -> int:
        return self.valid.shape[1]

    @property
    def rank(self) -> int:
        return self.s.size

    @property
    def n_valid(self) -> int:
        return int(self.valid.sum())

    @property
    def gap_free(self) -> bool:
        return bool(self.valid.all())

    @cached_property
    def gaps(self) -> list[tuple[int, np.ndarray, np.ndarray]]:
        """Per marker with filled samples: (marker, frames, (n, 3) centred filled coordinates)."""
        x3 = self.xc.reshape(self.n_frames, self.n_markers, XYZ)
        out = []
        for p in np.flatnonzero(~self.valid.all(axis=0)):
            frames = np.flatnonzero(~self.valid[:, p])
            out.append((int(p), frames, x3[frames, p]))
        return out

    def rmse(self, sq_error: np.ndarray | float) -> np.ndarray:
        """3D RMSE (mm) over the valid samples from a sum of squared errors."""
        return np.sqrt(np.maximum(sq_error, 0.0) / max(self.n_valid, 1))


def prepare(points: np.ndarray) -> Prepared:
    """Gap-fill, centre and decompose a recording's (F, P, 3) points in mm.

    Raises
    ------
    InputError
        No marker has a valid sample, or fewer than ``MIN_FRAMES`` frames.
    """
    a = analyse(points, smooth=False)  # a fixed fill: the study does not move with the codec's
    if a.dim == 0 or a.n_valid == 0:
        raise InputError("no marker has a valid sample")
    if a.n_frames < MIN_FRAMES:
        raise InputError(f"the study needs at least {MIN_FRAMES} frames, the recording has {a.n_frames}")
    xc = a.centred
    energy, vectors = a.pca  # the codec's shape PCA: eigh of the D x D scatter matrix
    s = np.sqrt(energy)
    rank = int(np.count_nonzero(s > RANK_RTOL * s[0])) if s.size and s[0] > 0 else 0
    v = vectors[:, :rank]
    u = (xc @ v) / s[:rank]  # dual: the trajectory PCA without the F x F matrix
    return Prepared(xc=xc, valid=a.valid, u=u, s=s[:rank], v=v, cut=float(np.sum(energy[rank:])))


def split_pair(pair: str) -> tuple[str, str]:
    """('pca'|'dct' shape, 'pca'|'dct' temporal) of a pair name such as ``pca-dct``."""
    shape, temporal = pair.split("-")
    return shape, temporal


# --------------------------------------------------------------------------- bases and coefficients


def coefficient_table(prep: Prepared, pair: str) -> np.ndarray:
    """All non-zero bilinear coefficients C = Θᵀ S B (eq. 7) of a pair, T x S.

    Rows are trajectory vectors (F for the DCT, r for PCA), columns shape
    vectors (r for PCA, D for the DCT); coefficients on PCA vectors beyond the
    rank are zero and omitted. The DCT is applied by FFT (Θᵀ y = ``dct(y)``).
    """
    shape, temporal = split_pair(pair)
    if shape == "pca" and temporal == "pca":
        return np.diag(prep.s)  # Uᵀ S V = Σ: PCA-PCA is the truncated SVD
    if shape == "pca":
        y = prep.u * prep.s  # S B
    elif shape == "dctb":
        y = bases.dct(prep.xc[:, blocked_order(prep.n_markers)], axis=1)
    else:
        y = bases.dct(prep.xc, axis=1)
    return bases.dct(y, axis=0) if temporal == "dct" else prep.u.T @ y


def blocked_order(n_markers: int) -> np.ndarray:
    """Interleaved column (3p + c) at each blocked position (c·P + p)."""
    return np.arange(n_markers * XYZ).reshape(n_markers, XYZ).T.ravel()


def _pad_columns(m: np.ndarray, k: int) -> np.ndarray:
    out = np.zeros((m.shape[0], k))
    n = min(k, m.shape[1])
    out[:, :n] = m[:, :n]
    return out


def shape_basis(prep: Prepared, kind: str, k: int) -> np.ndarray:
    """First ``k`` shape vectors (D x k); PCA vectors beyond the rank are zero columns."""
    if kind == "pca":
        return _pad_columns(prep.v, k)
    if kind == "dctb":
        return bases.dct_matrix(prep.dim, k)[np.argsort(blocked_order(prep.n_markers))]
    return bases.dct_matrix(prep.dim, k)


def trajectory_basis(prep: Prepared, kind: str, k: int) -> np.ndarray:
    """First ``k`` trajectory vectors (F x k); PCA vectors beyond the rank are zero columns."""
    return _pad_columns(prep.u, k) if kind == "pca" else bases.dct_matrix(prep.n_frames, k)


def trajectories(prep: Prepared, kind: str, block: np.ndarray) -> np.ndarray:
    """Θ_Kt @ block (F x columns) for the first ``block.shape[0]`` trajectory vectors."""
    if kind == "dct":
        return bases.idct(block, prep.n_frames, axis=0)
    return prep.u[:, : block.shape[0]] @ block


def reconstruct(prep: Prepared, pair: str, table: np.ndarray, ks: int, kt: int) -> np.ndarray:
    """Centred reconstruction Θ_Kt C_{Kt,Ks} B_Ksᵀ (F x D) from a coefficient table."""
    shape, temporal = split_pair(pair)
    kt, ks = min(kt, table.shape[0]), min(ks, table.shape[1])
    return trajectories(prep, temporal, table[:kt, :ks] @ shape_basis(prep, shape, ks).T)


# --------------------------------------------------------------------------- errors


def outside_energy(table: np.ndarray) -> np.ndarray:
    """(T+1) x (S+1) Parseval table: energy of the coefficients outside the first Kt x Ks block.

    Built from tail sums of squares, never as total minus kept, so that an
    error is as precise as itself even when it is tiny next to the data.
    """
    e = table * table
    row_tail = np.concatenate([np.cumsum(e.sum(axis=1)[::-1])[::-1], [0.0]])  # Σ_{u >= Kt}
    col_tail = np.zeros((e.shape[0], e.shape[1] + 1))
    col_tail[:, :-1] = np.cumsum(e[:, ::-1], axis=1)[:, ::-1]  # Σ_{j >= Ks} per row
    inside_rows = np.zeros((e.shape[0] + 1, e.shape[1] + 1))
    inside_rows[1:] = np.cumsum(col_tail, axis=0)  # Σ_{u < Kt} Σ_{j >= Ks}
    return row_tail[:, None] + inside_rows


def all_entries_errors(prep: Prepared, pair: str, table: np.ndarray) -> np.ndarray:
    """(T+1) x (S+1) squared errors over ALL entries (filled ones included), by Parseval."""
    residual = prep.cut if "pca" in split_pair(pair) else 0.0  # energy beyond the PCA's rank cut
    return residual + outside_energy(table)


def _chunks(n: int, values_per_item: int):
    """Slices of ``range(n)`` holding about ``BLOCK_VALUES`` values each."""
    size = max(1, BLOCK_VALUES // max(values_per_item, 1))
    for start in range(0, n, size):
        yield slice(start, min(start + size, n))


def filled_errors(prep: Prepared, pair: str, table: np.ndarray, ks: int, kt: int) -> float:
    """Squared error of one configuration at the filled samples, evaluated there directly."""
    shape, temporal = split_pair(pair)
    kt, ks = min(kt, table.shape[0]), min(ks, table.shape[1])
    w = trajectories(prep, temporal, table[:kt, :ks])  # (F, Ks) low-passed shape coefficients
    b = shape_basis(prep, shape, ks).reshape(prep.n_markers, XYZ, ks)
    total = 0.0
    for p, frames, x in prep.gaps:
        diff = x - w[frames] @ b[p].T
        total += float(np.einsum("mc,mc->", diff, diff))
    return total


def filled_grid_errors(prep: Prepared, table: np.ndarray, pair: str, kt: int, ks: int) -> np.ndarray:
    """(kt, ks) squared errors at the filled samples of every truncation up to Kt x Ks.

    With W the filled-sample mask and R = Θ_Kt C B_Ksᵀ:
    Σ W (S - R)² = Σ W S² - 2 Σ_{u<Kt, j<Ks} C_uj G_uj + Σ C_uj C_u'j' M_{uu'jj'},
    G = Θᵀ (W∘S) B and M_{uu'jj'} = Σ_f Σ_p W_fp θ_u(f) θ_u'(f) Σ_c b_j(p,c) b_j'(p,c),
    so one pass over the frames and 4-D cumulative sums give all Kt x Ks at once.
    """
    shape, temporal = split_pair(pair)
    c = np.zeros((kt, ks))
    n_t, n_s = min(kt, table.shape[0]), min(ks, table.shape[1])
    c[:n_t, :n_s] = table[:n_t, :n_s]
    theta = trajectory_basis(prep, temporal, kt)
    basis = shape_basis(prep, shape, ks)
    w = (~prep.valid).astype(np.float64)
    wx = np.repeat(w, XYZ, axis=1) * prep.xc
    base = float(np.einsum("ij,ij->", wx, prep.xc))
    cross = np.cumsum(np.cumsum(c * (theta.T @ (wx @ basis)), axis=0), axis=1)
    theta_w = np.zeros((kt * kt, prep.n_markers))
    for rows in _chunks(prep.n_frames, kt * kt):
        theta_w += (theta[rows, :, None] * theta[rows, None, :]).reshape(-1, kt * kt).T @ w[rows]
    b2 = (basis[:, :, None] * basis[:, None, :]).reshape(prep.n_markers, XYZ, ks * ks).sum(axis=1)
    m = (theta_w @ b2).reshape(kt, kt, ks, ks).transpose(0, 2, 1, 3)  # [u, j, u', j']
    t = c[:, :, None, None] * c[None, None, :, :] * m
    for axis in range(t.ndim):
        np.cumsum(t, axis=axis, out=t)
    i, j = np.arange(kt)[:, None], np.arange(ks)[None, :]
    return base - 2.0 * cross + t[i, j, i, j]


def grid_errors(prep: Prepared, pair: str, table: np.ndarray) -> np.ndarray:
    """Valid-sample squared errors for Kt, Ks in 1..GRID_MAX (capped at F and D); [Kt-1, Ks-1]."""
    kt, ks = min(GRID_MAX, prep.n_frames), min(GRID_MAX, prep.dim)
    full = all_entries_errors(prep, pair, table)
    rows, cols = np.minimum(np.arange(1, kt + 1), table.shape[0]), np.minimum(np.arange(1, ks + 1), table.shape[1])
    errors = full[rows[:, None], cols[None, :]]
    if not prep.gap_free:
        errors = errors - filled_grid_errors(prep, table, pair, kt, ks)
    return errors


def rank_errors(prep: Prepared, m_max: int) -> np.ndarray:
    """Valid-sample squared errors of the rank-m truncated SVD, m = 0..m_max.

    PCA-PCA with Ks shape and Kt trajectory vectors is exactly this model with
    m = min(Ks, Kt), since Uᵀ S V = Σ is diagonal.
    """
    m_max = min(m_max, prep.rank)
    tail = np.concatenate([np.cumsum(prep.s[::-1] ** 2)[::-1], [0.0]])[: m_max + 1]
    errors = prep.cut + tail
    if prep.gap_free:
        return errors
    us = prep.u[:, :m_max] * prep.s[:m_max]
    v = prep.v[:, :m_max].reshape(prep.n_markers, XYZ, m_max)
    filled = np.zeros(m_max + 1)
    for p, frames, x in prep.gaps:
        for rows in _chunks(frames.size, XYZ * m_max):
            recon = np.cumsum(us[frames[rows], None, :] * v[p][None], axis=2)  # (n, 3, m): rank 1..m_max
            diff = x[rows, :, None] - recon
            filled[0] += float(np.einsum("nc,nc->", x[rows], x[rows]))
            filled[1:] += np.einsum("nck,nck->k", diff, diff)
    return errors - filled


def config_errors(
    prep: Prepared, pair: str, table: np.ndarray, ks: np.ndarray, kt: np.ndarray, ranked: np.ndarray | None = None
) -> np.ndarray:
    """Valid-sample squared errors of the configurations (ks[i], kt[i]) of a pair.

    The all-entries error from Parseval minus the error at the filled samples.
    ``ranked`` may hold :func:`rank_errors` up to the rank (PCA-PCA needs nothing else).
    """
    kt_eff = np.minimum(kt, table.shape[0])
    ks_eff = np.minimum(ks, table.shape[1])
    if pair == "pca-pca":
        m = np.minimum(ks_eff, kt_eff)
        ranked = rank_errors(prep, int(m.max())) if ranked is None else ranked
        return ranked[m]
    errors = all_entries_errors(prep, pair, table)[kt_eff, ks_eff]
    if prep.gap_free:
        return errors
    cache: dict[tuple[int, int], float] = {}
    for i, key in enumerate(zip(ks_eff.tolist(), kt_eff.tolist(), strict=True)):
        if key not in cache:
            cache[key] = filled_errors(prep, pair, table, *key)
        errors[i] -= cache[key]
    return errors


# --------------------------------------------------------------------------- α sweep


def round_half_up(x: np.ndarray | float) -> np.ndarray:
    """Round to the nearest integer, halves up (MATLAB's ``round`` for positive x)."""
    return np.floor(np.asarray(x, dtype=np.float64) + 0.5).astype(np.int64)


def ks_range(n: int, f: int, d: int) -> tuple[int, int]:
    """(Ks_min, Ks_max) of §3.3 for N coefficients, F frames and 3P = d."""
    ks_min = math.ceil(n / f) if n > f else 1
    return ks_min, min(n, d)


def sweep_configs(n: int, f: int, d: int) -> tuple[np.ndarray, np.ndarray]:
    """Ks = Ks_min..Ks_max and Kt = round(N / Ks) (paper §3.3)."""
    ks_min, ks_max = ks_range(n, f, d)
    ks = np.arange(ks_min, ks_max + 1, dtype=np.int64)
    return ks, round_half_up(n / ks)


def rule_config(n: int, f: int, d: int, alpha: float) -> tuple[int, int]:
    """(Ks, Kt) of eq. 11 for a share ``alpha``, Ks clipped into the §3.3 range."""
    ks_min, ks_max = ks_range(n, f, d)
    ks = int(np.clip(round_half_up(math.sqrt(n * alpha / (1 - alpha))), ks_min, ks_max))
    return ks, int(round_half_up(n / ks))


def sweep_ns(f: int, d: int) -> list[int]:
    """The N of the sweep that the recording can hold (N <= F·3P)."""
    return [n for n in SWEEP_NS if n <= f * d]


@dataclass
class Sweep:
    """RMSE of one pair over the Ks range of one N."""

    n: int
    ks: np.ndarray
    kt: np.ndarray
    rmse: np.ndarray

    @property
    def alpha(self) -> np.ndarray:
        return self.ks / (self.ks + self.kt)

    def optimum(self) -> dict:
        """α_opt (mean α of the configurations tied at the minimum) and its neighbourhood."""
        best = float(self.rmse.min())
        ties = np.flatnonzero(self.rmse <= best * (1 + TIE_RTOL))
        near = self.alpha[self.rmse <= best * (1 + NEAR_OPTIMAL_RTOL)]
        first = int(ties[0])
        return {
            "alpha": float(self.alpha[ties].mean()),
            "ks": int(self.ks[first]),
            "kt": int(self.kt[first]),
            "rmse_mm": best,
            "n_tied": int(ties.size),
            "near_optimal_alpha": [float(near.min()), float(near.max())],
        }

    def at(self, ks: int) -> dict:
        """The configuration with this Ks."""
        i = int(np.flatnonzero(self.ks == ks)[0])
        return {"ks": int(ks), "kt": int(self.kt[i]), "alpha": float(self.alpha[i]), "rmse_mm": float(self.rmse[i])}


# --------------------------------------------------------------------------- bytes


def stored_numbers(pair: str, ks: int, kt: int, f: int, d: int) -> tuple[int, int]:
    """(coefficients, basis and mean numbers) a file of this configuration stores.

    A PCA shape basis is 3P x Ks numbers, a PCA trajectory basis F x Kt, a DCT
    basis nothing (the decoder rebuilds it); the mean shape is 3P numbers.
    """
    shape, temporal = split_pair(pair)
    basis = d + (d * ks if shape == "pca" else 0) + (f * kt if temporal == "pca" else 0)
    return ks * kt, basis


def float32_bytes(pair: str, ks: int, kt: int, f: int, d: int) -> int:
    """Bytes of the configuration with every stored number a float32."""
    coefs, basis = stored_numbers(pair, ks, kt, f, d)
    return FLOAT32_BYTES * (coefs + basis)


def codec_bytes(motion: Motion, ks: int, kt: int, model_rmse: float) -> dict:
    """Size of a real ``.bst`` of the points (paper model, PCA-DCT Ks x Kt) near the model's RMSE.

    The coder quantises, so the target is a little above the truncation RMSE;
    the first factor of ``CODEC_RMSE_FACTORS`` the coder can meet is used.
    Returns ``{"bytes", "target_rmse_mm", "rmse_mm", "factor"}``, or
    ``{"error": message}`` when the coder meets none of the targets.
    """
    from ..codec import decode, encode, error_of

    motion = dataclasses.replace(motion, extras=None)  # the points' file: analogs and parameters are not the model's
    message = ""
    for factor in CODEC_RMSE_FACTORS:
        target = max(model_rmse, EXACT_RMSE_MM) * factor
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DataLossWarning)
                data = encode(motion, model="paper", ks=ks, kt=kt, rmse=target)
        except BstError as exc:
            message = f"{type(exc).__name__}: {exc}"
            continue
        achieved, _ = error_of(motion, decode(data))
        return {"bytes": len(data), "target_rmse_mm": target, "rmse_mm": achieved, "factor": factor}
    return {"error": message}


# --------------------------------------------------------------------------- one recording


@dataclass
class RecordingStudy:
    """Everything the study computes for one recording."""

    name: str
    path: str
    n_frames: int
    n_markers: int
    n_modelled: int
    rate: float
    missing: float
    rank: int
    dim: int
    grid: dict[str, np.ndarray]
    sweeps: dict[str, list[Sweep]]
    extra_configs: dict[str, list[tuple[int, int, float]]]
    codec: dict[int, dict]
    timings: dict[str, float] = field(default_factory=dict)
    all_entries_gap: float = 0.0
    blocked_grid: dict[str, np.ndarray] = field(default_factory=dict)

    def sweep(self, pair: str, n: int) -> Sweep:
        return next(s for s in self.sweeps[pair] if s.n == n)

    @property
    def ns(self) -> list[int]:
        return [s.n for s in self.sweeps[SWEEP_PAIRS[0]]]


def study_recording(motion: Motion, name: str, path: str, with_codec: bool = True) -> RecordingStudy:
    """Run experiments 1-4 on one recording."""
    clock = _Clock()
    prep = prepare(motion.points)
    f, d = prep.n_frames, prep.dim
    tables = {pair: coefficient_table(prep, pair) for pair in PAIRS}
    clock.lap("prepare")
    grid = {pair: prep.rmse(grid_errors(prep, pair, tables[pair])) for pair in PAIRS}
    blocked = {pair: prep.rmse(grid_errors(prep, pair, coefficient_table(prep, pair))) for pair in BLOCKED_PAIRS}
    gap = _all_entries_gap(prep, tables, grid)
    clock.lap("grid")
    ranked = rank_errors(prep, prep.rank)
    sweeps: dict[str, list[Sweep]] = {pair: [] for pair in SWEEP_PAIRS}
    for n in sweep_ns(f, d):
        ks, kt = sweep_configs(n, f, d)
        for pair in SWEEP_PAIRS:
            errors = config_errors(prep, pair, tables[pair], ks, kt, ranked)
            sweeps[pair].append(Sweep(n, ks, kt, prep.rmse(errors)))
    m = np.arange(1, prep.rank + 1)
    extra = {"pca-pca": list(zip(m.tolist(), m.tolist(), prep.rmse(ranked[1:]).tolist(), strict=True))}
    ks, kt = np.array([rule_config(2**k, f, d, ALPHA_2080) for k in BYTES_VIEW_EXPONENTS if 2**k <= f * d]).T
    rule = prep.rmse(config_errors(prep, "pca-dct", tables["pca-dct"], ks, kt))
    extra["pca-dct"] = list(zip(ks.tolist(), kt.tolist(), rule.tolist(), strict=True))
    clock.lap("sweep")
    codec: dict[int, dict] = {}
    if with_codec:
        for s in sweeps["pca-dct"]:
            opt = s.optimum()
            codec[s.n] = codec_bytes(motion, opt["ks"], opt["kt"], opt["rmse_mm"])
    clock.lap("codec")
    return RecordingStudy(
        name=name,
        path=path,
        n_frames=f,
        n_markers=motion.n_markers,
        n_modelled=d // XYZ,
        rate=motion.rate,
        missing=1.0 - prep.n_valid / prep.valid.size,
        rank=prep.rank,
        dim=d,
        grid=grid,
        sweeps=sweeps,
        extra_configs=extra,
        codec=codec,
        timings=clock.laps,
        all_entries_gap=gap,
        blocked_grid=blocked,
    )


def _all_entries_gap(prep: Prepared, tables: dict[str, np.ndarray], grid: dict[str, np.ndarray]) -> float:
    """Largest relative difference on the grid between the RMSE over all entries (Parseval) and over valid ones."""
    worst = 0.0
    for pair, rmse in grid.items():
        kt, ks = rmse.shape
        full = all_entries_errors(prep, pair, tables[pair])
        rows = np.minimum(np.arange(1, kt + 1), tables[pair].shape[0])
        cols = np.minimum(np.arange(1, ks + 1), tables[pair].shape[1])
        all_rmse = np.sqrt(full[rows[:, None], cols[None, :]] * XYZ / prep.xc.size)
        ok = rmse > EXACT_RMSE_MM
        if ok.any():
            worst = max(worst, float(np.max(np.abs(all_rmse[ok] / rmse[ok] - 1.0))))
    return worst


class _Clock:
    """Wall-clock laps (seconds) of the study's stages."""

    def __init__(self) -> None:
        self.laps: dict[str, float] = {}
        self._last = time.perf_counter()

    def lap(self, name: str) -> None:
        now = time.perf_counter()
        self.laps[name] = self.laps.get(name, 0.0) + now - self._last
        self._last = now


# --------------------------------------------------------------------------- summaries


def _round(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(f"{x:.{JSON_DIGITS}g}")


def _ratio(a: float, b: float) -> float | None:
    return a / b if b > EXACT_RMSE_MM else None


def _mean(values: list[float | None]) -> float | None:
    vals = [v for v in values if v is not None]
    return float(np.mean(vals)) if vals else None


def fig4_ratios(study: RecordingStudy) -> dict:
    """Per N: PCA-DCT RMSE relative to PCA-PCA at α_opt, with the 20-80 rule, and 20-80 vs α_opt."""
    out: dict = {}
    for n in study.ns:
        pp, pd = study.sweep("pca-pca", n), study.sweep("pca-dct", n)
        ref = pp.optimum()["rmse_mm"]
        opt = pd.optimum()["rmse_mm"]
        rule = pd.at(rule_config(n, study.n_frames, study.dim, ALPHA_2080)[0])["rmse_mm"]
        out[str(n)] = {"opt": _ratio(opt, ref), "20-80": _ratio(rule, ref), "20-80_vs_opt": _ratio(rule, opt)}
    out["mean"] = {k: _mean([v[k] for v in out.values()]) for k in ("opt", "20-80", "20-80_vs_opt")}
    return out


def _geomean_ratio(a: np.ndarray, b: np.ndarray) -> float:
    """Geometric mean of a / b over a grid (exact entries clipped at ``EXACT_RMSE_MM``)."""
    return float(np.exp(np.mean(np.log(np.maximum(a, EXACT_RMSE_MM) / np.maximum(b, EXACT_RMSE_MM)))))


def paper_checks(study: RecordingStudy) -> dict:
    """Numbers behind the paper's claims for one recording."""
    g = study.grid
    kt, ks = g["pca-pca"].shape
    k = min(kt, ks)
    sym = g["pca-pca"][:k, :k]
    asym = float(np.max(np.abs(sym - sym.T) / np.maximum(sym, EXACT_RMSE_MM)))
    dct_shape = {t: _geomean_ratio(g[f"dct-{t}"], g[f"pca-{t}"]) for t in ("pca", "dct")}
    blocked = {t: _geomean_ratio(study.blocked_grid[f"dctb-{t}"], g[f"pca-{t}"]) for t in ("pca", "dct")}
    tied = 1.0 + COMPARE_RTOL  # equal models (e.g. Kt = 1: the DC vector alone) differ only by rounding
    pca_wins = float(
        np.mean(
            np.concatenate(
                [(g["pca-pca"] <= g["dct-pca"] * tied).ravel(), (g["pca-dct"] <= g["dct-dct"] * tied).ravel()]
            )
        )
    )
    alpha_pd = {str(s.n): s.optimum()["alpha"] for s in study.sweeps["pca-dct"]}
    alpha_pp = {str(s.n): s.optimum()["alpha"] for s in study.sweeps["pca-pca"]}
    lo, hi = PAPER_PCA_DCT_RANGE
    return {
        "pca_pca_grid_max_asymmetry": asym,
        "pca_pca_alpha_at_half": {n: abs(a - PAPER_PCA_PCA_ALPHA) <= PCA_PCA_ALPHA_TOL for n, a in alpha_pp.items()},
        "pca_dct_alpha_in_paper_range": {n: lo < a < hi for n, a in alpha_pd.items()},
        "dct_shape_rmse_ratio_geomean": dct_shape,
        "dct_blocked_shape_rmse_ratio_geomean": blocked,
        "pca_shape_better_fraction": pca_wins,
        "max_rel_diff_all_entries_vs_valid_rmse": study.all_entries_gap,
    }


def bytes_views(study: RecordingStudy) -> dict:
    """Per N, PCA-PCA and PCA-DCT at their α_opt: RMSE, coefficients and bytes."""
    f, d = study.n_frames, study.dim
    out: dict = {}
    for n in study.ns:
        row = {}
        for pair in SWEEP_PAIRS:
            opt = study.sweep(pair, n).optimum()
            coefs, basis = stored_numbers(pair, opt["ks"], opt["kt"], f, d)
            row[pair] = {
                "ks": opt["ks"],
                "kt": opt["kt"],
                "rmse_mm": opt["rmse_mm"],
                "coefficients": coefs,
                "basis_numbers": basis,
                "bytes_float32": float32_bytes(pair, opt["ks"], opt["kt"], f, d),
            }
        if n in study.codec:
            row["pca-dct"]["codec"] = study.codec[n]
        out[str(n)] = row
    return out


def _jsonable(x):
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (bool, np.bool_)):
        return bool(x)
    if isinstance(x, (int, np.integer)):
        return int(x)
    if isinstance(x, (float, np.floating)):
        return _round(float(x))
    return x


def recording_summary(study: RecordingStudy) -> dict:
    """The ``summary.json`` of one recording."""
    optima = {pair: {str(s.n): s.optimum() for s in study.sweeps[pair]} for pair in SWEEP_PAIRS}
    rules = {
        pair: {str(s.n): s.at(rule_config(s.n, study.n_frames, study.dim, ALPHA_2080)[0]) for s in study.sweeps[pair]}
        for pair in SWEEP_PAIRS
    }
    g = study.grid
    return _jsonable(
        {
            "recording": study.name,
            "path": study.path,
            "frames": study.n_frames,
            "markers": study.n_markers,
            "modelled_markers": study.n_modelled,
            "rate_hz": study.rate,
            "missing_fraction": study.missing,
            "rank": study.rank,
            "alpha_opt": {pair: {n: o["alpha"] for n, o in optima[pair].items()} for pair in SWEEP_PAIRS},
            "optimum": optima,
            "rule_20_80": rules,
            "fig4": fig4_ratios(study),
            "grid": {
                pair: {
                    "rmse_1x1_mm": float(v[0, 0]),
                    "rmse_max_mm": float(v[-1, -1]),
                    "ks_max": v.shape[1],
                    "kt_max": v.shape[0],
                }
                for pair, v in g.items()
            },
            "bytes": bytes_views(study),
            "checks": paper_checks(study),
            "timings_s": study.timings,
        }
    )


def _geomean_of(checks: list[dict], key: str) -> dict:
    return {t: float(np.exp(np.mean(np.log([c[key][t] for c in checks])))) for t in ("pca", "dct")}


def _stats(values: list) -> dict | None:
    """Mean, median, range and count of the defined values (None when there is none)."""
    vals = [v for v in values if v is not None]
    if not vals:
        return None
    return {
        "mean": float(np.mean(vals)),
        "median": float(np.median(vals)),
        "min": min(vals),
        "max": max(vals),
        "recordings": len(vals),
    }


FIG4_KEYS = ("opt", "20-80", "20-80_vs_opt")


def aggregate(summaries: list[dict]) -> dict:
    """Aggregate over recordings: α_opt statistics per N, mean Fig. 4 ratios, check counts."""
    stats = {
        pair: {
            str(n): st
            for n in SWEEP_NS
            if (st := _stats([s["alpha_opt"][pair].get(str(n)) for s in summaries])) is not None
        }
        for pair in SWEEP_PAIRS
    }
    fig4_stats: dict = {}
    for n in [*map(str, SWEEP_NS), "mean"]:
        rows = [s["fig4"][n] for s in summaries if n in s["fig4"]]
        if rows:
            fig4_stats[n] = {k: _stats([r[k] for r in rows]) for k in FIG4_KEYS}
    checks = [s["checks"] for s in summaries]
    in_range = [v for c in checks for v in c["pca_dct_alpha_in_paper_range"].values()]
    at_half = [v for c in checks for v in c["pca_pca_alpha_at_half"].values()]
    return _jsonable(
        {
            "recordings": len(summaries),
            "alpha_opt": {pair: {n: st["mean"] for n, st in by_n.items()} for pair, by_n in stats.items()},
            "alpha_opt_stats": stats,
            "fig4": {n: {k: st and st["mean"] for k, st in row.items()} for n, row in fig4_stats.items()},
            "fig4_stats": fig4_stats,
            "checks": {
                "pca_dct_alpha_in_paper_range": f"{sum(in_range)} of {len(in_range)}",
                "pca_pca_alpha_at_half": f"{sum(at_half)} of {len(at_half)}",
                "dct_shape_rmse_ratio_geomean": _geomean_of(checks, "dct_shape_rmse_ratio_geomean"),
                "dct_blocked_shape_rmse_ratio_geomean": _geomean_of(checks, "dct_blocked_shape_rmse_ratio_geomean"),
                "pca_shape_better_fraction_min": min(c["pca_shape_better_fraction"] for c in checks),
                "max_rel_diff_all_entries_vs_valid_rmse": max(
                    c["max_rel_diff_all_entries_vs_valid_rmse"] for c in checks
                ),
            },
            "timings_s": {"total": sum(s["timings_s"].get("total", 0.0) for s in summaries)},
        }
    )


# --------------------------------------------------------------------------- files


def _fmt(x: float) -> str:
    return f"{x:.{CSV_DIGITS}g}"


def grid_csv(study: RecordingStudy) -> str:
    lines = ["basis,Ks,Kt,rmse_mm"]
    for pair in PAIRS:
        rmse = study.grid[pair]
        for ks in range(1, rmse.shape[1] + 1):
            for kt in range(1, rmse.shape[0] + 1):
                lines.append(f"{pair},{ks},{kt},{_fmt(rmse[kt - 1, ks - 1])}")
    return "\n".join(lines) + "\n"


def sweep_csv(study: RecordingStudy) -> str:
    lines = ["basis,N,Ks,Kt,n_coefs,alpha,rmse_mm,optimal,rule_20_80"]
    for pair in SWEEP_PAIRS:
        for s in study.sweeps[pair]:
            opt_ks = s.optimum()["ks"]
            rule_ks = rule_config(s.n, study.n_frames, study.dim, ALPHA_2080)[0]
            for ks, kt, a, r in zip(s.ks.tolist(), s.kt.tolist(), s.alpha.tolist(), s.rmse.tolist(), strict=True):
                lines.append(
                    f"{pair},{s.n},{ks},{kt},{ks * kt},{_fmt(a)},{_fmt(r)},{int(ks == opt_ks)},{int(ks == rule_ks)}"
                )
    return "\n".join(lines) + "\n"


def configurations(study: RecordingStudy) -> dict[str, dict[tuple[int, int], float]]:
    """Every evaluated (Ks, Kt) -> RMSE per pair: the grid, the sweeps, PCA-PCA's Ks = Kt = m."""
    out: dict[str, dict[tuple[int, int], float]] = {pair: {} for pair in PAIRS}
    for pair, rmse in study.grid.items():
        for kt in range(rmse.shape[0]):
            for ks in range(rmse.shape[1]):
                out[pair][(ks + 1, kt + 1)] = float(rmse[kt, ks])
    for pair, sweeps in study.sweeps.items():
        for s in sweeps:
            out[pair].update(zip(zip(s.ks.tolist(), s.kt.tolist(), strict=True), s.rmse.tolist(), strict=True))
    for pair, extra in study.extra_configs.items():
        out[pair].update({(ks, kt): r for ks, kt, r in extra})
    return out


def bytes_csv(study: RecordingStudy) -> str:
    f, d = study.n_frames, study.dim
    codec_at = {}
    for n, c in study.codec.items():
        if "bytes" in c:
            opt = study.sweep("pca-dct", n).optimum()
            codec_at[(opt["ks"], opt["kt"])] = c
    lines = ["basis,Ks,Kt,n_coefs,basis_numbers,bytes_float32,rmse_mm,codec_bytes,codec_rmse_mm"]
    for pair, configs in configurations(study).items():
        for (ks, kt), rmse in sorted(configs.items()):
            coefs, basis = stored_numbers(pair, ks, kt, f, d)
            c = codec_at.get((ks, kt)) if pair == "pca-dct" else None
            tail = f"{c['bytes']},{_fmt(c['rmse_mm'])}" if c else ","
            lines.append(f"{pair},{ks},{kt},{coefs},{basis},{FLOAT32_BYTES * (coefs + basis)},{_fmt(rmse)},{tail}")
    return "\n".join(lines) + "\n"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    return ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)] + ["| " + " | ".join(r) + " |" for r in rows]


def _num(x: float | None, digits: int = 3) -> str:
    return "–" if x is None else f"{x:.{digits}g}"


def _alpha_rows(s: dict) -> list[list[str]]:
    rows = []
    for n in map(str, SWEEP_NS):
        if n not in s["alpha_opt"]["pca-dct"]:
            continue
        o_pp, o_pd = s["optimum"]["pca-pca"][n], s["optimum"]["pca-dct"][n]
        f4 = s["fig4"][n]
        rows.append(
            [
                n,
                f"{o_pp['alpha']:.3f} ({o_pp['ks']}x{o_pp['kt']})",
                _num(o_pp["rmse_mm"]),
                f"{o_pd['alpha']:.3f} ({o_pd['ks']}x{o_pd['kt']})",
                _num(o_pd["rmse_mm"]),
                f"{o_pd['near_optimal_alpha'][0]:.2f}–{o_pd['near_optimal_alpha'][1]:.2f}",
                _num(s["rule_20_80"]["pca-dct"][n]["rmse_mm"]),
                _num(f4["opt"]),
                _num(f4["20-80"]),
                _num(f4["20-80_vs_opt"]),
            ]
        )
    return rows


def _codec_cell(codec: dict | None) -> str:
    if codec is None:
        return "–"
    if "bytes" not in codec:
        return "coder failed"
    return f"{codec['bytes']} ({_num(codec['rmse_mm'])} mm)"


def _bytes_rows(s: dict) -> list[list[str]]:
    rows = []
    for n, row in s["bytes"].items():
        pp, pd = row["pca-pca"], row["pca-dct"]
        rows.append(
            [
                n,
                _num(pp["rmse_mm"]),
                str(pp["bytes_float32"]),
                _num(pd["rmse_mm"]),
                str(pd["bytes_float32"]),
                _codec_cell(pd.get("codec")),
            ]
        )
    return rows


def summary_md(summaries: list[dict], agg: dict, command: str) -> str:
    """The report's ``summary.md``: aggregate first, then one section per recording."""
    lines = [
        "# bstc study report",
        "",
        f"Command: `{command}`",
        "",
        "3D RMSE in mm over the valid samples; bases fitted on the mean-centred S, mean added back. "
        "Pairs are shape-temporal. α = Ks / (Ks + Kt).",
        "",
    ]
    lines += [
        f"## Aggregate over {agg['recordings']} recording(s)",
        "",
        "α_opt per N: mean (median, min–max, recordings). Fig. 4 ratios: mean (median) over recordings; "
        "PCA-PCA at its α_opt is the reference, undefined where PCA-PCA is exact.",
        "",
    ]
    rows = []
    for n in [str(n) for n in SWEEP_NS if str(n) in agg["alpha_opt_stats"]["pca-dct"]] + ["mean"]:
        cells = [n]
        for pair in SWEEP_PAIRS:
            st = agg["alpha_opt_stats"][pair].get(n)
            cells.append(
                f"{st['mean']:.3f} ({st['median']:.3f}, {st['min']:.3f}–{st['max']:.3f}, {st['recordings']})"
                if st
                else ""
            )
        f4 = agg["fig4_stats"].get(n, {})
        cells += [f"{_num(f4[k]['mean'])} ({_num(f4[k]['median'])})" if f4.get(k) else "–" for k in FIG4_KEYS]
        rows.append(cells)
    lines += _table(
        [
            "N",
            "α_opt PCA-PCA",
            "α_opt PCA-DCT",
            "PCA-DCT/PCA-PCA at α_opt",
            "PCA-DCT 20-80/PCA-PCA α_opt",
            "PCA-DCT 20-80/α_opt",
        ],
        rows,
    )
    c = agg["checks"]
    ratios = c["dct_shape_rmse_ratio_geomean"]
    blocked = c["dct_blocked_shape_rmse_ratio_geomean"]
    lines += [
        "",
        f"- PCA-DCT α_opt in the paper's (0.1, 0.3): {c['pca_dct_alpha_in_paper_range']} (recording, N) cases",
        f"- PCA-PCA α_opt within ±{PCA_PCA_ALPHA_TOL} of 0.5: {c['pca_pca_alpha_at_half']} cases",
        f"- DCT instead of PCA as shape basis multiplies the grid RMSE by {ratios['pca']:.3g}"
        f" (PCA trajectories) and {ratios['dct']:.3g} (DCT trajectories), geometric means over the grid;"
        f" with the coordinates blocked by axis (x..., y..., z...) {blocked['pca']:.3g} and {blocked['dct']:.3g}",
        f"- PCA shape at least as good as DCT shape in ≥ {100 * c['pca_shape_better_fraction_min']:.1f} % of the grid"
        " of every recording",
        f"- Largest relative difference between the all-entries (Parseval) and the valid-sample RMSE on a grid:"
        f" {100 * c['max_rel_diff_all_entries_vs_valid_rmse']:.1f} %",
        f"- Total time {agg['timings_s']['total']:.1f} s",
        "",
    ]
    for s in summaries:
        lines += [
            f"## {s['recording']}",
            "",
            f"{s['frames']} frames at {s['rate_hz']:g} Hz, {s['modelled_markers']} modelled markers of "
            f"{s['markers']}, {100 * s['missing_fraction']:.1f} % missing samples, rank {s['rank']}; "
            f"{s['timings_s']['total']:.2f} s.",
            "",
        ]
        lines += _table(
            [
                "N",
                "PCA-PCA α_opt (Ks x Kt)",
                "RMSE",
                "PCA-DCT α_opt (Ks x Kt)",
                "RMSE",
                "near-opt α",
                "RMSE 20-80",
                "Fig.4 opt",
                "Fig.4 20-80",
                "20-80/opt",
            ],
            _alpha_rows(s),
        )
        lines += ["", "Cost at α_opt (float32 bytes with bases; real .bst for PCA-DCT):", ""]
        lines += _table(
            ["N", "PCA-PCA RMSE", "PCA-PCA bytes", "PCA-DCT RMSE", "PCA-DCT bytes", ".bst bytes"], _bytes_rows(s)
        )
        g = s["grid"]
        lines += [
            "",
            "Grid RMSE at Ks = Kt = 1 and at the largest Ks, Kt: "
            + ", ".join(f"{p} {_num(g[p]['rmse_1x1_mm'])} → {_num(g[p]['rmse_max_mm'])}" for p in PAIRS),
            "",
        ]
    return "\n".join(lines)


# --------------------------------------------------------------------------- figures


def _figure(width: float, height: float):
    import matplotlib

    matplotlib.use("Agg")
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=FIGURE_DPI, layout="constrained")


PAIR_TITLES = {"pca-pca": "a) PCA-PCA", "pca-dct": "b) PCA-DCT", "dct-pca": "c) DCT-PCA", "dct-dct": "d) DCT-DCT"}
PAIR_STYLES = {"pca-pca": ("C0", "-"), "pca-dct": ("C1", "--"), "dct-pca": ("C2", ":"), "dct-dct": ("C3", "-.")}


def grid_figure(study: RecordingStudy):
    """Paper Figs. 1-3: RMSE over Ks x Kt, one panel per pair, each with its own (log) colour scale."""
    from matplotlib.colors import LogNorm

    fig = _figure(10, 8)
    axes = fig.subplots(2, 2)
    for ax, pair in zip(axes.ravel(), PAIRS, strict=True):
        rmse = np.maximum(study.grid[pair], DISPLAY_FLOOR_MM)
        kt, ks = rmse.shape
        mesh = ax.pcolormesh(
            np.arange(1, ks + 1),
            np.arange(1, kt + 1),
            rmse,
            shading="nearest",
            norm=LogNorm(vmin=rmse.min(), vmax=max(rmse.max(), rmse.min() * (1 + 1e-9))),
        )
        fig.colorbar(mesh, ax=ax, label="RMSE (mm)")
        ax.set(
            title=f"{PAIR_TITLES[pair]}  ({rmse.min():.3g}–{rmse.max():.3g} mm)",
            xlabel="Ks (shape)",
            ylabel="Kt (trajectory)",
        )
    fig.suptitle(f"{study.name}: bilinear model RMSE by basis pair (shape-temporal)")
    return fig


def sweep_figure(study: RecordingStudy):
    """Paper Fig. 5: RMSE against α for each N, PCA-PCA solid, PCA-DCT dashed, α_opt marked."""
    ns = study.ns
    fig = _figure(3.2 * max(len(ns), 1), 3.6)
    axes = np.atleast_1d(fig.subplots(1, max(len(ns), 1)))
    for ax, n in zip(axes, ns, strict=True):
        ax.axvspan(*PAPER_PCA_DCT_RANGE, color="0.9", label="paper PCA-DCT α_opt")
        for pair in SWEEP_PAIRS:
            s = study.sweep(pair, n)
            colour, style = PAIR_STYLES[pair]
            ax.plot(
                s.alpha, np.maximum(s.rmse, DISPLAY_FLOOR_MM), style, color=colour, marker=".", ms=3, label=pair.upper()
            )
            opt = s.optimum()
            ax.axvline(opt["alpha"], color=colour, ls=":", lw=1)
            ax.plot(opt["alpha"], max(opt["rmse_mm"], DISPLAY_FLOOR_MM), "o", color=colour, mfc="none")
            rule = s.at(rule_config(n, study.n_frames, study.dim, ALPHA_2080)[0])
            ax.plot(rule["alpha"], max(rule["rmse_mm"], DISPLAY_FLOOR_MM), "x", color=colour)
        ax.set(yscale="log", xlim=(0, 1), xlabel="α = Ks/(Ks+Kt)", title=f"N = 2^{round(math.log2(n))}")
    axes[0].set_ylabel("RMSE (mm)")
    axes[0].legend(fontsize="small")
    fig.suptitle(f"{study.name}: α sweep (o α_opt, x 20-80)")
    return fig


def _pareto(points: list[tuple[float, float]]) -> tuple[np.ndarray, np.ndarray]:
    """Lower-left envelope of (cost, rmse): the least RMSE reachable at each cost."""
    p = np.array(sorted(points))
    keep = p[:, 1] < np.minimum.accumulate(np.r_[np.inf, p[:-1, 1]])
    return p[keep, 0], p[keep, 1]


def bytes_figure(study: RecordingStudy):
    """RMSE per coefficient beside RMSE per byte, best configurations of each pair."""
    f, d = study.n_frames, study.dim
    fig = _figure(11, 4.2)
    ax_n, ax_b = fig.subplots(1, 2, sharey=True)
    for pair, configs in configurations(study).items():
        colour, style = PAIR_STYLES[pair]
        rmse = [max(r, DISPLAY_FLOOR_MM) for r in configs.values()]
        costs = {
            ax_n: [ks * kt for ks, kt in configs],
            ax_b: [float32_bytes(pair, ks, kt, f, d) for ks, kt in configs],
        }
        for ax, cost in costs.items():
            ax.plot(
                *_pareto(list(zip(cost, rmse, strict=True))), style, color=colour, marker=".", ms=4, label=pair.upper()
            )
    codec = [(c["bytes"], c["rmse_mm"]) for c in study.codec.values() if "bytes" in c]
    if codec:
        ax_b.plot(*zip(*codec, strict=True), "*", color=PAIR_STYLES["pca-dct"][0], ms=9, label=".bst (PCA-DCT α_opt)")
    ax_b.axvline(FLOAT32_BYTES * f * d, color="0.5", lw=1, label="raw float32 data")
    ax_n.set(
        xscale="log",
        yscale="log",
        xlabel="coefficients N = Ks·Kt",
        ylabel="RMSE (mm)",
        title="per coefficient (paper's view)",
    )
    ax_b.set(xscale="log", xlabel="bytes (float32, bases included)", title="per byte")
    ax_b.legend(fontsize="small")
    fig.suptitle(f"{study.name}: least RMSE of each pair among the evaluated (Ks, Kt) (grid, sweeps, Ks = Kt, 20-80)")
    return fig


def alpha_figure(summaries: list[dict]):
    """α_opt against N for every recording, with the paper's claims."""
    fig = _figure(7, 4.2)
    ax = fig.subplots()
    ax.axhspan(*PAPER_PCA_DCT_RANGE, color="0.9", label="paper PCA-DCT (0.1, 0.3)")
    ax.axhline(PAPER_PCA_PCA_ALPHA, color="0.6", lw=1, label="paper PCA-PCA 0.5")
    ax.axhline(ALPHA_2080, color="0.6", ls="--", lw=1, label="20-80 rule")
    for k, pair in enumerate(SWEEP_PAIRS):
        colour, _ = PAIR_STYLES[pair]
        for i, s in enumerate(summaries):
            ns = [int(n) for n in s["alpha_opt"][pair]]
            jitter = (i - (len(summaries) - 1) / 2) * 0.04 + (k - 0.5) * 0.12
            ax.plot(
                np.log2(ns) + jitter,
                list(s["alpha_opt"][pair].values()),
                "o" if k else "s",
                color=colour,
                ms=4,
                alpha=0.7,
                label=pair.upper() if i == 0 else None,
            )
    ax.set(
        xticks=SWEEP_EXPONENTS,
        xticklabels=[f"2^{e}" for e in SWEEP_EXPONENTS],
        xlabel="N",
        ylabel="α_opt",
        ylim=(0, 1),
        title=f"α_opt over {len(summaries)} recording(s)",
    )
    ax.legend(fontsize="small", loc="upper right")
    return fig


def fig4_figure(summaries: list[dict], agg: dict):
    """Paper Fig. 4: PCA-DCT RMSE relative to PCA-PCA at α_opt and with 20-80, per N."""
    fig = _figure(7, 4.2)
    ax = fig.subplots()
    labels = [n for n in map(str, SWEEP_NS) if n in agg["fig4"]] + ["mean"]
    x = np.arange(len(labels))
    for k, (key, name) in enumerate((("opt", "α_opt"), ("20-80", "20-80"))):
        means = [agg["fig4"].get(n, {}).get(key) for n in labels]
        ax.bar(x + (k - 0.5) * 0.38, [m or 0.0 for m in means], 0.38, label=f"PCA-DCT at {name}", color=f"C{k + 1}")
        for s in summaries:
            vals = [s["fig4"].get(n, {}).get(key) for n in labels]
            ax.plot(x + (k - 0.5) * 0.38, [np.nan if v is None else v for v in vals], "k.", ms=3)
    ax.axhline(1.0, color="0.3", lw=1)
    ax.set(
        xticks=x,
        xticklabels=[f"2^{round(math.log2(int(n)))}" if n != "mean" else n for n in labels],
        yscale="log",
        ylabel="RMSE relative to PCA-PCA at α_opt",
        title=f"Fig. 4: mean over {len(summaries)} recording(s) (dots: each recording)",
    )
    ax.legend(fontsize="small")
    return fig


# --------------------------------------------------------------------------- command


def _names(inputs: list[str]) -> list[str]:
    """Report sub-folder of each input: its stem, made unique."""
    names: list[str] = []
    for path in inputs:
        stem = Path(path).stem or "recording"
        name, k = stem, 2
        while name in names:
            name, k = f"{stem}-{k}", k + 1
        names.append(name)
    return names


def figures_available() -> bool:
    """Whether matplotlib can be imported (the figures need it; the tables do not)."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        return False
    return True


def _planned(out: Path, names: list[str], figures: bool = True) -> list[Path]:
    planned = [out / f for f in REPORT_FILES] + [out / n / f for n in names for f in RECORDING_FILES]
    return planned if figures else [p for p in planned if p.name not in FIGURE_FILES]


def _check_outputs(out: Path, names: list[str], force: bool, figures: bool = True) -> None:
    if out.exists() and not out.is_dir():
        raise OutputError(f"{out}: exists and is not a directory")
    if not force:
        existing = [p for p in _planned(out, names, figures) if p.exists()]
        if existing:
            more = f" and {len(existing) - 1} more" if len(existing) > 1 else ""
            raise OutputError(f"{existing[0]}: already exists{more} (use -f/--force to overwrite)")


def _write_text(path: Path, text: str, force: bool) -> None:
    from ..io import safe_files

    with safe_files.atomic_output(str(path), force, suffix=path.suffix) as tmp:
        tmp.write_text(text, encoding="utf-8")


def _write_figure(path: Path, fig, force: bool) -> None:
    from ..io import safe_files

    with safe_files.atomic_output(str(path), force, suffix=path.suffix) as tmp:
        fig.savefig(tmp)


def _read(path: str) -> Motion:
    from ..io import read

    if not Path(path).is_file():
        raise InputError(f"{path}: no such file")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", DataLossWarning)  # the study stores nothing: analog data is irrelevant
        return read(path)


def _write_recording(folder: Path, study: RecordingStudy, summary: dict, force: bool, figures: bool = True) -> float:
    """Write a recording's files (its figures only when ``figures``); return the seconds spent on figures."""
    folder.mkdir(parents=True, exist_ok=True)
    _write_text(folder / GRID_FILE, grid_csv(study), force)
    _write_text(folder / SWEEP_FILE, sweep_csv(study), force)
    _write_text(folder / BYTES_FILE, bytes_csv(study), force)
    start = time.perf_counter()
    if figures:
        for name, make in ((GRID_FIGURE, grid_figure), (SWEEP_FIGURE, sweep_figure), (BYTES_FIGURE, bytes_figure)):
            _write_figure(folder / name, make(study), force)
    seconds = time.perf_counter() - start
    summary["timings_s"]["figures"] = _round(seconds)
    summary["timings_s"]["total"] = _round(sum(v for k, v in summary["timings_s"].items() if k != "total"))
    _write_text(folder / SUMMARY_JSON, json.dumps(summary, indent=2, ensure_ascii=False) + "\n", force)
    return seconds


def run_study(
    inputs: list[str],
    out: str | os.PathLike,
    *,
    force: bool = False,
    codec: bool = True,
    command: str = "bstc study",
    report=None,
    figures: bool | None = None,
) -> dict:
    """Run the whole study and write the report; return the top-level summary.

    Parameters
    ----------
    inputs
        Recordings (``.c3d`` or ``.bst``).
    out
        Report directory (created if missing).
    force
        Overwrite existing report files.
    codec
        Also measure real ``.bst`` sizes of PCA-DCT at α_opt (slower).
    command
        Command line recorded in ``summary.md``.
    report
        Optional callable receiving each recording's summary as it completes.
    figures
        Draw the figures (PNG); None: when matplotlib is installed, else the tables alone,
        with a warning (:data:`NO_FIGURES_HINT`) saying how to get them.
    """
    if not inputs:
        raise UsageError("give at least one recording")
    if figures is None:
        figures = figures_available()
        if not figures:
            warnings.warn(NO_FIGURES_HINT, UserWarning, stacklevel=2)
    out = Path(out)
    names = _names(inputs)
    _check_outputs(out, names, force, figures)
    summaries = []
    for path, name in zip(inputs, names, strict=True):
        start = time.perf_counter()
        motion = _read(path)
        read_s = time.perf_counter() - start
        try:
            study = study_recording(motion, name, str(path), with_codec=codec)
        except InputError as exc:
            raise InputError(f"{path}: {exc}") from exc
        study.timings = {"read": read_s, **study.timings}
        summary = recording_summary(study)
        _write_recording(out / name, study, summary, force, figures)
        summaries.append(summary)
        if report is not None:
            report(summary)
    agg = aggregate(summaries)
    top = {**agg, "per_recording": summaries}
    _write_text(out / SUMMARY_JSON, json.dumps(top, indent=2, ensure_ascii=False) + "\n", force)
    _write_text(out / SUMMARY_MD, summary_md(summaries, agg, command), force)
    if figures:
        _write_figure(out / ALPHA_FIGURE, alpha_figure(summaries), force)
        _write_figure(out / FIG4_FIGURE, fig4_figure(summaries, agg), force)
    return top


def _line(summary: dict, verbose: bool) -> str:
    pd = summary["alpha_opt"]["pca-dct"]
    pp = summary["alpha_opt"]["pca-pca"]
    text = (
        f"{summary['recording']}: {summary['frames']} frames x {summary['modelled_markers']} markers, "
        f"{summary['timings_s']['total']:.1f} s; α_opt PCA-DCT "
        + " ".join(f"{v:.2f}" for v in pd.values())
        + " | PCA-PCA "
        + " ".join(f"{v:.2f}" for v in pp.values())
    )
    if verbose:
        text += (
            f"  (N = {', '.join(pd)}; Fig. 4 mean: opt {_num(summary['fig4']['mean']['opt'])}, "
            f"20-80 {_num(summary['fig4']['mean']['20-80'])})"
        )
    return text


def run(args) -> int:
    """``bstc study`` entry point (see :func:`run_study`)."""
    import sys

    quiet, verbose = getattr(args, "quiet", False), getattr(args, "verbose", False)

    def report(summary: dict) -> None:
        if not quiet:
            print(_line(summary, verbose))

    command = "bstc study " + " ".join([*args.inputs, "--out", str(args.out)])
    top = run_study(
        list(args.inputs),
        args.out,
        force=args.force,
        codec=not getattr(args, "no_codec", False),
        command=command,
        report=report,
    )
    if not quiet:
        print(
            f"report: {Path(args.out) / SUMMARY_MD} ({top['recordings']} recording(s), "
            f"{top['timings_s']['total']:.1f} s)"
        )
    sys.stdout.flush()
    return 0
