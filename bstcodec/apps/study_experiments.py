"""The experiments of ``bstc study`` (:mod:`bstcodec.apps.study`) on one recording: the numbers, no files.

Basis pairs over the Ks x Kt grid (paper Figs. 1-3), the α sweep (Fig. 5), the stored numbers and
real ``.bst`` sizes of a configuration; :func:`study_recording` runs them all into a
:class:`RecordingStudy`. The report (:mod:`.study_report`) and the figures (:mod:`.study_figures`)
read that object.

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
import math
import time
import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import BstError, DataLossWarning, InputError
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
#: Singular values below this fraction of the largest are round-off of the D x D
#: eigenproblem (energies are exact to ~1e-16 of the largest): the rank cut.
RANK_RTOL = 1e-6
#: Relative RMSE difference under which sweep configurations tie for the optimum.
TIE_RTOL = 1e-12
#: Configurations within this relative RMSE of the optimum are "near optimal".
NEAR_OPTIMAL_RTOL = 0.05
#: RMSE (mm) below which a model reproduces the data exactly (ratios to it are undefined).
EXACT_RMSE_MM = 1e-6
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
