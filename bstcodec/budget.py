"""Budget solvers: the smallest file under an RMSE, the best file under a size.

Model sizes come from Parseval tables (the squared error of dropping a block of
coefficients is their energy), the quantiser step from a bracketed secant search
on the decoder's real reconstruction error, so every answer is verified.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import bitstream, model
from .bitstream import SHAPE_IDENTITY, SHAPE_STORED, Coded, Header
from .encoder import Plan, build, reconstruct
from .errors import BudgetError, UsageError

#: The paper's default share of shape basis vectors ("20-80").
PAPER_ALPHA = 0.2
#: Shares of the error budget tried for model truncation in the paper model
#: (the rest goes to quantisation); the smallest file wins.
PAPER_TRUNCATION_SHARES = (0.3, 0.5, 0.7, 0.85)
#: The solver aims this fraction below the squared-error budget, so that writing
#: the decoded points as float32 cannot push the error over it.
TARGET_MARGIN = 1e-4
#: Secant iterations on the quantiser step, and the bracket ratio that ends them.
STEP_ITERATIONS = 10
STEP_TOLERANCE = 1.02
#: Fit, fill, refit: passes that replace the gaps by the decoded reconstruction.
FILL_PASSES = 2
#: Candidate DCT segment lengths of the default model (plus one global DCT).
SEGMENT_LENGTHS = (32, 64, 128, 256, 512, 1024, 2048)
#: Dead-zone rounding offsets tried by the default model.
ROUNDINGS = (0.5, 0.35)
#: Bisection steps of the byte-budget search over the RMSE target.
BYTES_ITERATIONS = 14
#: Smallest RMSE the lossy coder accepts relative to the data's spread.
MIN_RELATIVE_RMSE = 1e-9


@dataclass
class Result:
    """A solved encoding: what is stored and the error it achieves."""

    coded: Coded
    size: int
    sq_error: float


@dataclass(frozen=True)
class ModelChoice:
    """How the model size is chosen.

    ``kind`` is ``"auto"`` (segmented DCT, quantiser-chosen support) or
    ``"paper"`` (one global DCT, rectangular Ks x Kt block chosen by the 20-80
    rule with ``alpha``, by the optimal-alpha ``search``, or fixed ``ks``/``kt``).
    """

    kind: str = "auto"
    alpha: float = PAPER_ALPHA
    search: bool = False
    ks: int | None = None
    kt: int | None = None
    segment: int | None = None


def encoded_size(coded: Coded) -> int:
    return len(bitstream.write(coded))


class Solver:
    """Solves budgets for one recording."""

    def __init__(self, analysis: model.Analysis, header: Header, labels: list[str], choice: ModelChoice):
        self.analysis = analysis
        self.header = header
        self.labels = labels
        self.choice = choice
        spread = float(np.sqrt(np.mean((analysis.x - analysis.mean) ** 2) * 3)) if analysis.x.size else 0.0
        self.min_rmse = max(spread, 1.0) * MIN_RELATIVE_RMSE

    # ------------------------------------------------------------------ helpers

    def _evaluate(self, analysis: model.Analysis, plan: Plan) -> tuple[Coded, float, np.ndarray]:
        coded = build(analysis, plan, self.header, self.labels)
        recon = reconstruct(coded)
        return coded, analysis.squared_error(recon), recon

    def _fit_step(self, analysis: model.Analysis, plan: Plan, target: float, guess: float):
        """Largest step (within STEP_TOLERANCE) whose error is <= target; None if none is."""
        lo = hi = None  # (step, coded, err, recon) feasible / infeasible
        step = guess
        for _ in range(STEP_ITERATIONS):
            coded, err, recon = self._evaluate(analysis, plan.with_step(step))
            if err <= target:
                if lo is None or step > lo[0]:
                    lo = (step, coded, err, recon)
            elif hi is None or step < hi[0]:
                hi = (step, coded, err, recon)
            if lo is not None and hi is not None and hi[0] / lo[0] < STEP_TOLERANCE:
                break
            step = self._next_step(step, err, target, lo, hi)
        if lo is None:
            return None
        return lo

    @staticmethod
    def _next_step(step, err, target, lo, hi) -> float:
        # Error grows roughly like step**p with p between 1 and 2: aim with p = 1.5.
        ratio = (target / err) ** (1 / 1.5) if err > 0 else 4.0
        proposal = step * min(max(ratio, 0.25), 4.0)
        if lo is not None and hi is not None:
            low, high = lo[0], hi[0]
            if not low < proposal < high:
                proposal = math.sqrt(low * high)
        elif lo is not None and proposal <= lo[0]:
            proposal = lo[0] * 1.5
        elif hi is not None and proposal >= hi[0]:
            proposal = hi[0] / 1.5
        return proposal

    def _initial_step(self, coefs: np.ndarray, target_all: float) -> float:
        """Step for which water-filling (error min(c², Δ²/12) per coefficient) meets the target."""
        e = np.sort(coefs.ravel() ** 2)
        csum = np.concatenate([[0.0], np.cumsum(e)])
        lo, hi = 1e-12, max(float(np.sqrt(12 * e[-1])) if e.size else 1.0, 1e-9)
        for _ in range(60):
            mid = math.sqrt(lo * hi)
            d = mid * mid / 12
            k = int(np.searchsorted(e, d))
            if csum[k] + (len(e) - k) * d <= target_all:
                lo = mid
            else:
                hi = mid
        return lo

    def _target_all(self, target: float) -> float:
        """Squared error over all (valid and filled) entries that matches ``target`` on valid ones."""
        share = self.analysis.valid_coords.mean() if self.analysis.x.size else 1.0
        return target / max(share, 1e-12)

    # ------------------------------------------------------------------ RMSE budget

    def solve_rmse(self, rmse: float) -> Result:
        """Smallest file whose 3D RMSE over the valid samples is <= ``rmse``."""
        if rmse < self.min_rmse:
            raise BudgetError(f"RMSE {rmse:g} mm is below what the lossy coder can resolve here; use --lossless")
        target = rmse * rmse * self.analysis.n_valid * (1 - TARGET_MARGIN)
        if self.analysis.dim == 0:
            plan = Plan(coef_step=1.0, segment=self.analysis.n_frames, shape=SHAPE_IDENTITY)
            coded, err, _ = self._evaluate(self.analysis, plan)
            return Result(coded, encoded_size(coded), err)
        plans = self._paper_plans(target) if self.choice.kind == "paper" else self._auto_plans(target)
        best: Result | None = None
        for plan, guess in plans:
            result = self._solve_plan(plan, guess, target)
            if result is not None and (best is None or result.size < best.size):
                best = result
        if best is None:
            raise BudgetError(f"cannot reach an RMSE of {rmse:g} mm with this model size")
        return best

    def _solve_plan(self, plan: Plan, guess: float, target: float) -> Result | None:
        analysis = self.analysis
        best: Result | None = None
        passes = FILL_PASSES if not analysis.valid.all() else 0
        for _ in range(passes + 1):
            found = self._fit_step(analysis, plan, target, guess)
            if found is None:
                break
            step, coded, err, recon = found
            result = Result(coded, encoded_size(coded), err)
            if best is None or result.size < best.size:
                best = result
            analysis = analysis.refilled(recon)
            guess = step
        return best

    def _auto_plans(self, target: float) -> list[tuple[Plan, float]]:
        a = self.analysis
        f = a.n_frames
        lengths = [self.choice.segment] if self.choice.segment else [n for n in SEGMENT_LENGTHS if n < f] + [f]
        plans = []
        for shape in (SHAPE_STORED, SHAPE_IDENTITY):
            for length in lengths:
                for rounding in ROUNDINGS:
                    plans.append(Plan(coef_step=1.0, segment=length, shape=shape, rounding=rounding))
        return [(p, self._guess(p, target)) for p in plans]

    def _guess(self, plan: Plan, target: float) -> float:
        a = self.analysis
        w = (a.x - a.mean) @ a.pca[1] if plan.shape == SHAPE_STORED else a.x - a.mean
        coefs = np.concatenate([c.ravel() for c in model.transform(w, model.segment_lengths(a.n_frames, plan.segment))])
        return self._initial_step(coefs, self._target_all(target))

    # ------------------------------------------------------------------ paper model

    def _paper_plans(self, target: float) -> list[tuple[Plan, float]]:
        a = self.analysis
        f, d = a.n_frames, a.dim
        energy_table = self._paper_energy()
        total = energy_table[-1, -1]
        target_all = self._target_all(target)
        choice = self.choice
        if choice.ks is not None or choice.kt is not None:
            ks = min(choice.ks or d, d)
            kt = min(choice.kt or f, f)
            pairs = [(ks, kt)]
        else:
            pairs = []
            for share in PAPER_TRUNCATION_SHARES:
                pair = self._paper_size(energy_table, total - share * target_all)
                if pair not in pairs:
                    pairs.append(pair)
        plans = []
        for ks, kt in pairs:
            plan = Plan(coef_step=1.0, segment=f, shape=SHAPE_STORED, ks=ks, kt=kt)
            kept = energy_table[kt, ks]
            quant_budget = max(target_all - (total - kept), 0.0)
            guess = math.sqrt(12 * quant_budget / max(ks * kt, 1)) if quant_budget > 0 else 1e-6
            plans.append((plan, guess))
        return plans

    def _paper_energy(self) -> np.ndarray:
        """(F+1) x (D+1) table: energy kept by the first Kt DCT rows x Ks PCA columns."""
        a = self.analysis
        c = model.transform((a.x - a.mean) @ a.pca[1], np.array([a.n_frames]))[0]
        table = np.zeros((c.shape[0] + 1, c.shape[1] + 1))
        table[1:, 1:] = np.cumsum(np.cumsum(c * c, axis=0), axis=1)
        return table

    def _paper_size(self, table: np.ndarray, needed: float) -> tuple[int, int]:
        """Smallest N (and its Ks, Kt) whose kept energy is >= ``needed``."""
        candidates = paper_sizes(table.shape[0] - 1, table.shape[1] - 1, self.choice.alpha, self.choice.search, table)
        for n, ks, kt in candidates:
            if table[kt, ks] >= needed:
                return ks, kt
        n, ks, kt = candidates[-1]
        return ks, kt

    # ------------------------------------------------------------------ byte budget

    def solve_bytes(self, size: int, overhead: int = 0) -> Result:
        """Best reconstruction whose file (plus ``overhead`` bytes) fits in ``size`` bytes."""
        a = self.analysis
        coarsest = max(float(np.sqrt(np.sum((a.x - a.mean) ** 2) / max(a.n_valid, 1))) * 2, self.min_rmse * 10, 1e-3)
        loose = self._rmse(coarsest)
        if loose.size + overhead > size:
            raise BudgetError(f"cannot fit in {size} bytes: the smallest file reachable is {loose.size + overhead} bytes")
        fit, lo, hi = loose, self.min_rmse * 10, coarsest
        for _ in range(BYTES_ITERATIONS):
            mid = math.sqrt(lo * hi)
            try:
                result = self._rmse(mid)
            except BudgetError:
                lo = mid
                continue
            if result.size + overhead <= size:
                fit, hi = result, mid
            else:
                lo = mid
        return fit

    def _rmse(self, rmse: float) -> Result:
        return self.solve_rmse(rmse)


def paper_sizes(f: int, d: int, alpha: float, search: bool, table: np.ndarray | None = None) -> list[tuple[int, int, int]]:
    """(N, Ks, Kt) candidates in increasing N for the paper's model.

    With ``search`` False, eq. 11: Ks = round(sqrt(N alpha / (1 - alpha))),
    Kt = round(N / Ks). With ``search`` True, for each N the Ks in the feasible
    range of §3.3 that keeps the most energy in ``table``.
    """
    if not 0 < alpha < 1:
        raise UsageError(f"alpha must be between 0 and 1, got {alpha}")
    out = []
    n_max = f * d
    ns = np.unique(np.round(np.geomspace(1, n_max, num=min(n_max, 2000))).astype(np.int64)) if n_max else []
    for n in ns:
        n = int(n)
        if search and table is not None:
            ks_min = math.ceil(n / f) if n > f else 1
            ks_max = min(n, d)
            ks = np.arange(ks_min, ks_max + 1)
            kt = np.clip(np.round(n / ks).astype(np.int64), 1, f)
            k = int(np.argmax(table[kt, ks]))
            out.append((n, int(ks[k]), int(kt[k])))
        else:
            ks = min(max(int(round(math.sqrt(n * alpha / (1 - alpha)))), 1), d)
            kt = min(max(int(round(n / ks)), 1), f)
            out.append((n, ks, kt))
    return out

