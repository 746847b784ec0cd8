"""Budget solvers: the smallest file under an RMSE, the best file under a size.

Model sizes come from Parseval tables (the squared error of dropping a block of
coefficients is their energy) and the quantiser step from a search in the
coefficient domain (:func:`encoder.coef_error`); the chosen encoding is then
reconstructed and its error on the valid samples checked, so every answer is
verified. Its length (over 700 lines) is one class's: :class:`Solver`, the RMSE and byte searches
over the same candidate plans and caches, which split apart would pass those caches back and forth.
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from .. import threads
from ..coding import tablemodel
from ..errors import BudgetError, UsageError
from ..format import bitstream
from ..format.values import SHAPE_IDENTITY, SHAPE_STORED, Coded, Header
from . import bilinear
from .encoder import (
    Plan,
    coef_error,
    finish,
    largest_mean_step,
    prepare,
    rdo_quantise,
    rdo_tables,
    reconstruct,
    segment_lengths_of,
    sum_of_squares,
)
from .quantisation import ROUND_NEAREST, quantise, representable_step
from .segmentation import adaptive_lengths

#: The paper's default share of shape basis vectors ("20-80").
PAPER_ALPHA = 0.2
#: Shares of the error budget tried for model truncation in the paper model
#: (the rest goes to quantisation); the smallest file wins.
PAPER_TRUNCATION_SHARES = (0.3, 0.5, 0.7, 0.85)
#: Shares tried, in order, if none of those reaches the target (0: the full model).
PAPER_FALLBACK_SHARES = (0.1, 0.01, 0.0)
#: Number of N values scanned (geometrically) by the paper model's size rules.
PAPER_N_GRID = 2000
#: The solver aims this fraction below the squared-error budget, so that writing
#: the decoded points as float32 cannot push the error over it.
TARGET_MARGIN = 1e-4
#: Step search: iterations, and the bracket ratio that ends it.
STEP_ITERATIONS = 30
STEP_TOLERANCE = 1.005
#: Step search: the error's assumed growth exponent before two tries measure it, and the largest
#: factor one extrapolated try moves the step by.
STEP_EXPONENT_GUESS = 1.0
STEP_MIN_EXPONENT = 1e-3
STEP_MAX_MOVE = 8.0
#: A try is kept this far (a ratio just inside STEP_TOLERANCE) from the bracket's ends, so that it
#: either closes the bracket or moves an end by nearly the tolerance.
STEP_CLOSE = STEP_TOLERANCE * (1 - 1e-3)
#: After this many tries in a row on the same side of the target, the next one bisects the bracket
#: (the error is not always a smooth power of the step, and the secant may crawl).
STEP_STREAK = 3
#: Verification rounds (reconstruct, correct the valid/all error ratio), and the
#: factor by which a failed round raises the ratio beyond the one it measured.
VERIFY_ROUNDS = 8
SHARE_MARGIN = 1.003
#: When the pruned basis leaves more than this share of the error budget outside
#: its span, prepare again with a finer reference step (at most PRUNING_RETRIES times).
OUTSIDE_SHARE = 0.8
PRUNING_RETRIES = 20
#: Re-quantise the basis when the final step strays this far from its reference.
REFERENCE_DRIFT = 1.5
#: Candidate DCT segment lengths of the default model (plus one global DCT).
SEGMENT_LENGTHS = (32, 48, 64, 96, 128, 192, 256, 384, 512, 768, 1024, 1536, 2048)
#: Leaf lengths of the adaptive segmentations' dyadic trees (:mod:`bstcodec.model.segmentation`,
#: the cheaper tree is kept): 8, 16, 32 ... and 12, 24, 48 ... frames.
ADAPTIVE_BASES = (8, 12)
#: The adaptive segmentations are pruned at the best uniform length's step guess times each of these
#: (the histogram's guess runs above the step finally solved, and the lengths move with the step).
ADAPTIVE_STEP_FACTORS = (1.0, 0.8)
#: Per basis kind, the segment lengths whose rate proxy is within this share of
#: the best are solved exactly (at most PLAN_CANDIDATES of them): the proxy
#: ignores the gaps, and real sizes differ by several % between close ranks.
PLAN_PROXY_MARGIN = 0.1
PLAN_CANDIDATES = 3
#: Segment lengths are ranked coarse to fine: every RANK_STRIDE-th candidate first.
RANK_STRIDE = 4
#: The identity shape basis is not solved when its rate proxy is this many times
#: the PCA basis's and the latter is at least SHAPE_SKIP_MIN_BITS (below, the
#: proxy ignores what dominates: the basis and the mask). On the shared
#: recordings the identity basis won only at ratios <= 1.51 (BTS, basket_sprint)
#: and the PCA basis won every case above 1.6 (both kinds solved on every shared
#: recording at 0.5, 1 and 2 mm when this rule was added).
SHAPE_SKIP_RATIO = 1.6
SHAPE_SKIP_MIN_BITS = 2048.0
#: Fit, fill, refit: extra passes that replace the gaps by the decoded reconstruction,
#: when at least REFILL_MIN_MISSING of the coordinates are missing.
FILL_PASSES = 3
#: Candidates within this share of the smallest file are all refilled (the refill may reorder them).
REFILL_CANDIDATE_MARGIN = 0.01
REFILL_MIN_MISSING = 0.02
#: Byte-budget search: at most BYTES_ITERATIONS solves; it stops when the rest of the budget would
#: tighten the RMSE by less than BYTES_TOLERANCE (the size's slope measured: a flat curve, as in a
#: short recording dominated by its labels and mask, needs a closer size) or the RMSE bracket is this tight.
BYTES_ITERATIONS = 12
BYTES_TOLERANCE = 0.01
BYTES_RMSE_TOLERANCE = 1.01
#: Secant steps stay this share of the bracket away from its ends.
BYTES_SECANT_GUARD = 0.05
#: First RMSE tried (mm).
BYTES_FIRST_GUESS_MM = 1.0
#: Loosest RMSE tried, as a multiple of the RMS of the coordinates themselves (not centred): where
#: the mean too may be dropped. Above 2x the centred spread (the coarsest target tried before),
#: the mean's step still grows and files still shrink: kinematics_racing_probing_olecrane_R, still
#: (0.42 mm spread), 2082 bytes at 10 mm, 2065 from 30 mm on; the bundled samples flat from
#: about 1.5x (walking_optitrack, raw RMS 658 mm) and 4x (optotrak, 818 mm).
BYTES_LOOSEST_FACTOR = 8.0
#: Tries made as :meth:`Solver.solve_rmse` makes them (plan search and refill: a full solve, then
#: its plan refilled) that end the byte search, and the range of the size's slope (d log size /
#: d log RMSE) the search's extrapolations assume.
BYTES_POLISH_SOLVES = 4
BYTES_SLOPE_RANGE = (-3.0, -0.05)
#: The largest factor an extrapolation (no miss below the tightest fit yet) divides the RMSE by:
#: the size need not follow a power law (in a still recording it jumps where the RMSE falls below
#: the noise).
BYTES_MAX_MOVE = 4.0
#: The secant stops keeping the first solve's plan when a try of it is this many times larger than
#: a try at a tighter target (kinematics_racing_static, PCA basis, one segment: 755 bytes at 1 mm,
#: 16056 at 16 mm) and keeps the one-segment identity basis instead.
BYTES_PLAN_BLOWUP = 1.5
#: Smallest RMSE the lossy coder accepts, relative to the data's spread.
MIN_RELATIVE_RMSE = 1e-7
#: Resolution of the log-energy histogram used for step guesses and rate proxies,
#: and the number of coefficients it samples at most.
HIST_BINS_PER_OCTAVE = 8
HIST_SAMPLES = 1 << 16
#: Values (frames x coordinates) from which the encoder runs independent steps in two threads (the
#: two shape kinds' rankings of segment lengths; a candidate's write beside its reconstruction; the
#: candidates side by side):
#: below, the Python around their compiled and library calls contends for the GIL more than they
#: gain (1092 x 117 recordings encoded 1-6% slower, the 5000 x 117 speed recording 4-9% faster;
#: candidates side by side: the 3678 x 78 kinematics_basket_sprint in 0.84 of the time; all three
#: forced on below it, 599 x 234 and 675 x 66 recordings about 1.3x slower).
PARALLEL_VALUES = 1 << 18
#: Step guesses: the smallest, and the multiple of the largest level's step
#: returned when the whole budget covers every coefficient.
STEP_FLOOR = 1e-12
STEP_ABOVE_ALL = 4.0


@dataclass
class Result:
    """A solved encoding: what is stored, its size and its squared error on valid samples."""

    coded: Coded
    size: int
    sq_error: float
    reconstruction: np.ndarray
    plan: Plan
    #: The solver of the analysis it was solved on (a refill's), to solve its plan again.
    solver: Solver | None = field(default=None, repr=False)


@dataclass(frozen=True)
class ModelChoice:
    """How the model size is chosen.

    ``kind`` is ``"auto"`` (segmented DCT, quantiser-chosen support) or
    ``"paper"`` (one global DCT, rectangular Ks x Kt block chosen by the 20-80
    rule with ``alpha``, by the optimal-alpha ``search``, or fixed ``ks``/``kt``).
    ``runs`` lets the auto model code the identity basis by mask-adaptive runs
    when samples are missing; ``groups`` lets it try one PCA basis per subject
    (:func:`marker_groups`), and ``shared`` one basis for subjects with the same
    marker set (:func:`shared_sources`); ``mean_alone`` a recording that moves less than its budget as
    its mean alone (:meth:`Solver._mean_only`); ``adaptive`` segment lengths of its own beside the
    uniform ones (:meth:`Solver._adaptive_plans`); ``rdo`` the chosen plan solved again with the
    rate–distortion quantiser (:meth:`Solver._polished`).
    """

    kind: str = "auto"
    alpha: float = PAPER_ALPHA
    search: bool = False
    ks: int | None = None
    kt: int | None = None
    segment: int | None = None
    runs: bool = True
    groups: bool = True
    shared: bool = True
    mean_alone: bool = True
    adaptive: bool = True
    rdo: bool = True


class EnergyHistogram:
    """Log-binned energies of a set of coefficients, for fast step guesses and rate proxies.

    Each non-empty bin is summarised by its count and energy; its level is the
    mean energy of its coefficients, so that the water-filling error is a
    continuous, increasing function of the step.
    """

    def __init__(self, c: np.ndarray, weight: float = 1.0):
        flat = c.ravel()
        stride = max(1, flat.size // HIST_SAMPLES)  # a regular subsample, scaled back up
        e = flat[::stride] ** 2
        e = e[e > 0]
        if e.size == 0:
            self.count = np.zeros(1)
            self.energy = np.zeros(1)
            self._level = np.ones(1)
            return
        from ..coding.kernels import log_bins

        count, energy = log_bins(np.log2(e), e, HIST_BINS_PER_OCTAVE)
        used = count > 0
        self._level = energy[used] / count[used]
        self.count = count[used] * stride * weight
        self.energy = energy[used] * stride * weight

    def level(self) -> np.ndarray:
        """Mean energy of the coefficients of each bin (ascending)."""
        return self._level

    def water_filling_error(self, step: float) -> float:
        """Squared error if each coefficient costs min(c², step²/12)."""
        d = step * step / 12
        below = self.level() < d
        return float(self.energy[below].sum() + self.count[~below].sum() * d)

    def step_for(self, target: float) -> float:
        """Largest step whose water-filling error is <= ``target``.

        The error is continuous and piecewise linear in d = step² / 12, with a
        break at each bin level: solved exactly on the segment where it crosses.
        """
        level = self.level()
        below_energy = np.concatenate([[0.0], np.cumsum(self.energy)[:-1]])
        above_count = self.count.sum() - np.concatenate([[0.0], np.cumsum(self.count)[:-1]])
        over = np.flatnonzero(below_energy + level * above_count > target)
        if not over.size:  # every coefficient may be dropped: a step well above the largest
            return float(np.sqrt(12 * level[-1])) * STEP_ABOVE_ALL + STEP_FLOOR
        i = int(over[0])
        d = (target - below_energy[i]) / above_count[i]
        return float(np.sqrt(12 * d)) if d > 0 else STEP_FLOOR

    def rate_proxy(self, step: float) -> float:
        """Bits of entropy-coding the quantised coefficients, approximately: sum of log2(1 + |c| / step)."""
        return float(np.sum(self.count * np.log2(1.0 + np.sqrt(self.level()) / step)))


class Solver:
    """Solves budgets for one recording."""

    def __init__(self, analysis: bilinear.Analysis, header: Header, labels: list[str], choice: ModelChoice):
        self.analysis = analysis
        self.header = header
        self.labels = labels
        self.choice = choice
        a = analysis
        spread = float(np.sqrt(np.mean(a.centred**2) * 3)) if a.x.size else 0.0
        self.min_rmse = max(spread, 1.0) * MIN_RELATIVE_RMSE
        self._full: dict[tuple[int, int], np.ndarray] = {}
        self._hist: dict[tuple[int, int], EnergyHistogram] = {}
        self._columns: dict[int, np.ndarray] = {}

    # ------------------------------------------------------------------ shared precomputation

    @cached_property
    def _in_two_threads(self) -> bool:
        """Whether the recording is long enough for independent steps in two threads (PARALLEL_VALUES)."""
        return self.analysis.x.size >= PARALLEL_VALUES

    @cached_property
    def _valid_share(self) -> float:
        a = self.analysis
        return float(a.valid_coords.mean()) if a.x.size else 1.0

    @cached_property
    def _projected(self) -> np.ndarray:
        """The centred data on the exact PCA basis."""
        return threads.matmul(self.analysis.centred, self.analysis.pca[1])

    def _data(self, shape: int) -> np.ndarray:
        """What the shape kind transforms: the centred data on the exact PCA basis, or itself."""
        return self._projected if shape == SHAPE_STORED else self.analysis.centred

    def full_coefs(self, shape: int, length: int | tuple[int, ...]) -> np.ndarray:
        """Coefficients on the exact basis (PCA or identity) for segments of ``length`` (a
        uniform length, or the lengths themselves: :attr:`Plan.segmentation`)."""
        key = (shape, length)
        if key not in self._full:
            lengths = segment_lengths_of(self.analysis.n_frames, length)
            self._full[key] = bilinear.transform(self._data(shape), lengths)
        return self._full[key]

    def histogram(self, shape: int, length: int | tuple[int, ...]) -> EnergyHistogram:
        """Energy histogram of the coefficients of ``full_coefs(shape, length)``.

        Above HIST_SAMPLES coefficients it is estimated from every n-th column
        only (transformed alone, scaled back up), so that ranking the segment
        lengths costs a fraction of a full transform each.
        """
        key = (shape, length)
        if key not in self._hist:
            w = self._data(shape)
            stride = max(1, w.size // HIST_SAMPLES)
            if key in self._full or stride == 1:
                self._hist[key] = EnergyHistogram(self.full_coefs(shape, length))
            else:
                if shape not in self._columns:  # the same columns for every length
                    self._columns[shape] = np.ascontiguousarray(w[:, ::stride])
                columns = self._columns[shape]
                sample = bilinear.transform(columns, segment_lengths_of(self.analysis.n_frames, length))
                self._hist[key] = EnergyHistogram(sample, w.shape[1] / sample.shape[1])
        return self._hist[key]

    # ------------------------------------------------------------------ RMSE budget

    def solve_rmse(self, rmse: float, polish: bool = True) -> Result:
        """Smallest file whose 3D RMSE over the valid samples is <= ``rmse``; without ``polish``, of the
        dead-zone quantiser alone (:meth:`polish` finishes it: a caller comparing several solves
        polishes the one it keeps)."""
        if rmse < self.min_rmse:
            raise BudgetError(
                f"an RMSE of {rmse:g} mm is below what the lossy coder resolves for coordinates that spread "
                f"{self.min_rmse / MIN_RELATIVE_RMSE:.3g} mm (at least {self.min_rmse:.3g} mm); use --lossless"
            )
        target = rmse * rmse * self.analysis.n_valid * (1 - TARGET_MARGIN)
        if self.analysis.dim == 0:
            return self._solve(Plan(segment=self.analysis.n_frames, shape=SHAPE_IDENTITY), target, 1.0)
        plans = self._paper_plans(target) if self.choice.kind == "paper" else self._auto_plans(target)

        def solve(candidate: tuple[Plan, float, float]) -> Result:
            return self._solve(candidate[0], target, *candidate[1:])

        # The candidates are independent: on a long recording they are solved side by side on the
        # codec's threads (on short ones the threads would mostly wait for each other's Python).
        outcomes = threads.run_each(solve, plans, side_by_side=self._in_two_threads)
        solved: list[Result] = []
        failure: BudgetError | None = None
        for result in outcomes:
            if isinstance(result, BudgetError):  # another candidate may still reach the target
                failure = failure or result
                continue
            if isinstance(result, Exception):
                raise result
            solved.append(result)
        if not solved and self.choice.kind == "paper" and self.choice.ks is None and self.choice.kt is None:
            fallback = self._paper_fallback(target)
            solved = [fallback] if fallback is not None else []
        if not solved:
            raise failure
        smallest = min(r.size for r in solved)
        # The refill moves sizes by a few percent: every candidate that close to the smallest is refilled.
        close = [r for r in solved if r.size <= smallest * (1 + REFILL_CANDIDATE_MARGIN)]
        return self._mean_only(min((self._finish(r, target, polish) for r in close), key=lambda r: r.size), target)

    def _mean_only(self, best: Result, target: float) -> Result:
        """``best``, or the auto model's file of the mean alone (no coefficient) when the recording moves
        so little that it meets ``target`` and is smaller: the mean's step then takes the whole budget
        (the step rule leaves the mean MEAN_ERROR_SHARE of it, for the coefficients' sake)."""
        if self.choice.kind != "auto" or not self.choice.mean_alone or best.plan.runs:
            return best
        step = largest_mean_step(self.analysis, best.coded.shape.mean_step, target)
        if step is None:
            return best
        plan = Plan(segment=self.analysis.n_frames, shape=SHAPE_IDENTITY, kt=0)  # (an empty segment costs its head)
        stage = prepare(self.analysis, plan, best.coded.coef_step, target, mean_step=step)
        candidate = finish(stage, best.coded.coef_step, self.header, self.labels)
        recon = reconstruct(candidate)
        err = self.analysis.squared_error(recon)
        size = len(bitstream.write(candidate))
        return Result(candidate, size, err, recon, plan) if err <= target and size < best.size else best

    def resolve(self, best: Result, rmse: float) -> Result:
        """:meth:`solve_rmse` for a tighter ``rmse``, keeping the plan ``best`` was solved with."""
        target = rmse * rmse * self.analysis.n_valid * (1 - TARGET_MARGIN)
        return self._finish(self._solve(best.plan, target, best.coded.coef_step), target)

    def polish(self, result: Result, rmse: float) -> Result:
        """``result`` (of ``solve_rmse(rmse, polish=False)``) as :meth:`solve_rmse` would finish it."""
        return self._polished(result, rmse * rmse * self.analysis.n_valid * (1 - TARGET_MARGIN))

    def _finish(self, best: Result, target: float, polish: bool = True) -> Result:
        """``best`` refilled when samples are missing, then (with ``polish``) :meth:`_polished`."""
        if 1 - self._valid_share >= REFILL_MIN_MISSING and not best.plan.runs:  # runs do not code the gaps
            best = self._refill(best, target)
        return self._polished(best, target) if polish else best

    def _polished(self, best: Result, target: float) -> Result:
        """``best``, or its plan solved with the rate–distortion quantiser (:meth:`_solve` with ``rdo``),
        whichever file is smaller."""
        if best.plan.paper or not self.choice.rdo:
            return best
        solver = best.solver or self
        try:
            polished = solver._solve(best.plan, target, best.coded.coef_step, rdo=True)
        except BudgetError:
            return best
        return polished if polished.size < best.size else best

    def _paper_fallback(self, target: float) -> Result | None:
        """Larger paper models, when gaps make truncation cost more on valid samples than estimated."""
        for plan, guess, expected in self._paper_plans(target, PAPER_FALLBACK_SHARES):
            try:
                return self._solve(plan, target, guess, expected)
            except BudgetError:
                continue
        return None

    def _refill(self, best: Result, target: float) -> Result:
        """Fit, fill, refit: code the gaps as the decoded model predicts them, then solve again."""
        plan = best.plan
        for _ in range(FILL_PASSES):
            solver = Solver(self.analysis.refilled(best.reconstruction), self.header, self.labels, self.choice)
            guess = solver.histogram(plan.shape, plan.segmentation).step_for(target / self._valid_share)
            try:
                result = solver._solve(plan, target, guess)
            except BudgetError:
                break
            if result.size >= best.size:
                break
            best = result
        return best

    def _solve(self, plan: Plan, target: float, guess: float, expected: float = 0.0, rdo: bool = False) -> Result:
        """Largest step meeting ``target`` for ``plan``, verified by reconstruction; with ``rdo``, of the
        rate–distortion quantiser (:meth:`_rdo`) rather than the dead-zone one."""
        a = self.analysis
        share = 1.0 if plan.runs else self._valid_share  # runs: coef_error is the error on valid samples
        stage = self._stage(plan, guess, target / share, expected)
        for _ in range(VERIFY_ROUNDS):
            try:
                step = self._search_step(stage, target / share, guess)
            except BudgetError:  # the quantised basis and mean leave no room: refine them
                stage = self._stage(plan, stage.reference_step / 2, target / share, expected)
                continue
            if not REFERENCE_DRIFT**-1 < step / stage.reference_step < REFERENCE_DRIFT:
                try:  # re-quantise the basis for the step found; keep the old one if that fails
                    moved = self._stage(plan, step, target / share, expected)
                    stage, step = moved, self._search_step(moved, target / share, step)
                except BudgetError:
                    pass
            step, levels, all_err = self._rdo(stage, target / share, step) if rdo else (step, None, None)
            coded = finish(stage, step, self.header, self.labels, levels=levels)
            # On a long recording the file is written (its size is needed when the error holds, as
            # it mostly does) in another thread while this one reconstructs.
            written = threads.Background(bitstream.write, coded) if self._in_two_threads else None
            recon = reconstruct(coded)
            err = a.squared_error(recon)
            if err <= target:
                size = len(written.result() if written is not None else bitstream.write(coded))
                return Result(coded, size, err, recon, plan, self)
            if written is not None:
                written.wait()  # (its size is not needed; the thread is free for the next candidate)
            all_err = coef_error(stage, step) if all_err is None else all_err
            share = max(err / all_err * SHARE_MARGIN, share * SHARE_MARGIN) if all_err > 0 else share * 2
            guess = step
        raise BudgetError("the RMSE budget cannot be met (the model cannot reach it)")

    def _stage(self, plan: Plan, reference: float, target_all: float, expected: float = 0.0):
        """:func:`prepare`, refining the reference step until the basis leaves room for the budget.

        ``expected`` is the error the model size alone accepts (the paper
        model's truncation); the quantised basis and mean may add at most
        OUTSIDE_SHARE of the rest.
        """
        full = self.full_coefs(plan.shape, plan.segmentation) if not plan.paper and plan.shape == SHAPE_STORED else None
        allowed = expected + OUTSIDE_SHARE * (target_all - expected)
        stage = prepare(self.analysis, plan, reference, target_all, full)
        for _ in range(PRUNING_RETRIES):
            hopeless = stage.outside + sum_of_squares(stage.coefs) > target_all
            if plan.shape != SHAPE_STORED or stage.outside < allowed or not hopeless:
                break
            reference /= 2  # the basis is too coarse, or the pruning kept too few components
            stage = prepare(self.analysis, plan, reference, target_all, full)
        return stage

    def _rdo(self, stage, target_all: float, step: float) -> tuple[float, np.ndarray | None, float]:
        """The step, levels and error over all entries of the rate–distortion quantiser
        (:func:`encoder.rdo_quantise`, under the tables of the dead-zone levels at ``step``) meeting
        ``target_all``, searched from the dead-zone ``step``; the paper model's rectangular blocks keep
        the plain quantiser (levels None)."""
        if stage.plan.paper:
            return step, None, coef_error(stage, step)
        tries: dict[float, tuple[np.ndarray, float]] = {}
        # The tables move little over the search's steps. (A second search, under the tables of the
        # first one's levels, was tried: it did not pay for its time.)
        tables = rdo_tables(stage, quantise(stage.coefs, step, stage.plan.rounding))

        def error(s: float) -> float:
            tries[s] = rdo_quantise(stage, s, tables)
            return tries[s][1]

        try:
            found = self._search_step(stage, target_all, step, error)
        except BudgetError:
            return step, None, coef_error(stage, step)
        return found, *tries[found]

    def _search_step(self, stage, target_all: float, guess: float, error=None) -> float:
        """Largest step with coef_error (or ``error(step)``) <= target_all, to within STEP_TOLERANCE.

        The error grows about as a power of the step: each try is the log-log
        secant of the bracket's ends (extrapolated while one end is missing),
        moved to within STEP_TOLERANCE of an end when the secant falls that
        close, so that the next try can close the bracket; after STEP_STREAK
        tries on one side, a bisection (the error need not be monotone). Steps
        beyond the one that zeroes every coefficient change nothing, so the
        search stops there.
        """
        peak = stage.magnitudes[1]
        top = peak / (1 - stage.plan.rounding) * (1 + STEP_TOLERANCE) / 2
        top = max(top, self.min_rmse)
        error = error or (lambda s: coef_error(stage, s))
        top_error = error(top)
        if top_error <= target_all:
            return top
        floor = representable_step(np.array([peak]), 0.0)
        lo, hi = (0.0, 0.0), (top, top_error)  # (step, error) of the largest passing, smallest failing try
        step, previous, side, streak = min(guess, top), None, None, 0
        for _ in range(STEP_ITERATIONS):
            if step < floor:
                break
            err = error(step)
            passed = err <= target_all
            if passed and step > lo[0]:
                lo = (step, err)
            elif not passed and step < hi[0]:
                hi = (step, err)
            if lo[0] > 0 and hi[0] / lo[0] < STEP_TOLERANCE:
                break
            streak, side = (streak + 1 if passed == side else 1), passed
            if lo[0] > 0 and streak >= STEP_STREAK:  # the secant crawls from one end: bisect
                following, streak = math.sqrt(lo[0] * hi[0]), 0
            else:
                following = _next_step(lo, hi, (step, err), previous, target_all)
            previous, step = (step, err), following
        if lo[0] == 0:
            raise BudgetError("the RMSE budget cannot be met with this model size (increase --ks/--kt)")
        return lo[0]

    def _auto_plans(self, target: float) -> list[tuple[Plan, float, float]]:
        """Per shape basis kind, the segment lengths a rate proxy ranks best, with their step guesses.

        The proxy ranks segment lengths roughly and basis kinds more roughly, so
        the close candidates of each kind are solved exactly, unless the
        identity basis's proxy exceeds the PCA basis's by SHAPE_SKIP_RATIO.
        """
        f = self.analysis.n_frames
        lengths = [self.choice.segment] if self.choice.segment else [n for n in SEGMENT_LENGTHS if n < f] + [f]
        target_all = target / self._valid_share
        plans = []
        # The two kinds' rankings are independent (transforms and histograms of their own columns):
        # on a long recording the identity basis's runs in another thread meanwhile.
        _ = self.analysis.centred  # (both use it: built before the other thread starts)
        identity = None
        if self._in_two_threads:
            identity = threads.Background(self._rank_lengths, SHAPE_IDENTITY, lengths, target_all)
        rankings = {SHAPE_STORED: self._rank_lengths(SHAPE_STORED, lengths, target_all)}
        rankings[SHAPE_IDENTITY] = (
            identity.result() if identity is not None else self._rank_lengths(SHAPE_IDENTITY, lengths, target_all)
        )
        stored, identity = (rankings[shape][0][0] for shape in (SHAPE_STORED, SHAPE_IDENTITY))
        # The identity basis cannot win: it is not solved (nor its adaptive lengths proposed).
        skip_identity = stored >= SHAPE_SKIP_MIN_BITS and identity >= SHAPE_SKIP_RATIO * stored
        for shape in (SHAPE_STORED,) if skip_identity else (SHAPE_STORED, SHAPE_IDENTITY):
            ranked = rankings[shape]
            best = ranked[0][0]
            close = [r for r in ranked if r[0] <= best * (1 + PLAN_PROXY_MARGIN)][:PLAN_CANDIDATES]
            kind = [(Plan(segment=length, shape=shape), step, 0.0) for _, length, step in close]
            # First: the basis-per-subject plans below follow the first one's lengths.
            kind = [(p, close[0][2], 0.0) for p in self._adaptive_plans(shape, close[0][1], close[0][2])] + kind
            if shape == SHAPE_IDENTITY and self.choice.runs and self._valid_share < 1:
                # Runs pay on long gaps and lose on many short ones in smooth data (a run's DCT
                # starts afresh): both are solved.
                kind += [(plan.replace(runs=True), step, expected) for plan, step, expected in kind]
            plans.append(kind)
        groups = marker_groups(self.labels, self.analysis.modelled) if self.choice.groups else None
        if groups is not None:  # the proxy ignores the basis, which is what grouping saves: solve it
            plan, step, expected = plans[0][0]
            plans[0].append((plan.replace(groups=groups), step, expected))
            sources = shared_sources(self.labels, self.analysis.modelled, groups) if self.choice.shared else None
            if sources is not None:
                plans[0].append((plan.replace(groups=groups, sources=sources), step, expected))
        return [plan for kind in plans for plan in kind]

    def _adaptive_plans(self, shape: int, length: int, step: float) -> list[Plan]:
        """Plans of adaptive segment lengths (:func:`segmentation.adaptive_lengths`) for ``shape``, pruned at
        ``step`` times each of ADAPTIVE_STEP_FACTORS: those that estimate smaller than the uniform ``length``."""
        f = self.analysis.n_frames
        if not self.choice.adaptive or self.choice.segment or f < 2 * min(ADAPTIVE_BASES):
            return []
        plan = Plan(segment=length, shape=shape)
        groups = (min(plan.n_p, tablemodel.N_BANDS), plan.n_g)
        steps = tuple(step * factor for factor in ADAPTIVE_STEP_FACTORS)
        found = adaptive_lengths(
            self._data(shape),
            segment_lengths_of(f, length),
            self.full_coefs(shape, length),
            steps,
            plan.rounding,
            groups,
            ADAPTIVE_BASES,
            self._in_two_threads,
        )
        return [plan.replace(lengths=tuple(int(n) for n in lengths)) for lengths in found]

    def _rank_lengths(self, shape: int, lengths: list[int], target_all: float) -> list[tuple[float, int, float]]:
        """(rate proxy, length, step guess) of segment lengths, best first, coarse to fine.

        Every RANK_STRIDE-th length (and the last) first; then, until none is
        left, the unranked neighbours of every length within PLAN_PROXY_MARGIN
        of the best so far (the proxy varies slowly with the length).
        """
        ranked: dict[int, tuple[float, int, float]] = {}
        todo = set(range(0, len(lengths), RANK_STRIDE)) | {len(lengths) - 1}
        while todo:
            for i in sorted(todo):
                hist = self.histogram(shape, lengths[i])
                step = hist.step_for(target_all)
                ranked[i] = (hist.rate_proxy(step), lengths[i], step)
            best = min(r[0] for r in ranked.values())
            near = [i for i, r in ranked.items() if r[0] <= best * (1 + PLAN_PROXY_MARGIN)]
            todo = {j for i in near for j in (i - 1, i + 1) if 0 <= j < len(lengths) and j not in ranked}
        return sorted(ranked.values())

    # ------------------------------------------------------------------ paper model

    def _paper_plans(self, target: float, shares=PAPER_TRUNCATION_SHARES) -> list[tuple[Plan, float, float]]:
        a = self.analysis
        f, d = a.n_frames, a.dim
        table = self._paper_energy()
        total = table[-1, -1]
        target_all = target / self._valid_share
        choice = self.choice
        if choice.ks is not None or choice.kt is not None:
            ks, kt = min(choice.ks or d, d), min(choice.kt or f, f)
            for name, asked, most in (("Ks", choice.ks, d), ("Kt", choice.kt, f)):
                if asked is not None and asked > most:
                    what = "coordinates" if name == "Ks" else "frames"
                    warnings.warn(f"{name} = {asked} is more than the {most} {what}: {name} = {most}", stacklevel=2)
            left = (total - table[kt, ks]) * self._valid_share
            if left > target:
                floor = math.sqrt(left / max(a.n_valid, 1))
                raise BudgetError(
                    f"Ks = {ks} x Kt = {kt} alone leaves a 3D RMSE of about {floor:.3g} mm; "
                    "increase --ks/--kt or the RMSE budget"
                )
            pairs = [(ks, kt)]
        else:
            pairs = []
            for share in shares:
                pair = self._paper_size(table, total - share * target_all)
                if pair not in pairs:
                    pairs.append(pair)
        plans = []
        for ks, kt in pairs:
            quant_budget = max(target_all - (total - table[kt, ks]), 0.0)
            guess = math.sqrt(12 * quant_budget / max(ks * kt, 1)) if quant_budget > 0 else 1e-6
            plan = Plan(segment=f, shape=SHAPE_STORED, rounding=ROUND_NEAREST, ks=ks, kt=kt, n_p=1, n_g=1)
            plans.append((plan, max(guess, self.min_rmse), (total - table[kt, ks]) * self._valid_share))
        return plans

    def _paper_energy(self) -> np.ndarray:
        """(F+1) x (D+1) table: energy kept by the first Kt DCT rows x Ks PCA columns."""
        c = self.full_coefs(SHAPE_STORED, self.analysis.n_frames)
        table = np.zeros((c.shape[0] + 1, c.shape[1] + 1))
        table[1:, 1:] = np.cumsum(np.cumsum(c * c, axis=0), axis=1)
        return table

    def _paper_size(self, table: np.ndarray, needed: float) -> tuple[int, int]:
        """Smallest N (and its Ks, Kt) whose kept energy is >= ``needed``."""
        f, d = table.shape[0] - 1, table.shape[1] - 1
        candidates = paper_sizes(f, d, self.choice.alpha, self.choice.search, table)
        for _, ks, kt in candidates:
            if table[kt, ks] >= needed:
                return ks, kt
        return d, f  # the rule's sizes never keep enough: the full model does

    # ------------------------------------------------------------------ byte budget

    def solve_bytes(self, size: int, overhead: int = 0) -> Result:
        """Best reconstruction whose file (plus ``overhead`` bytes) fits in ``size`` bytes.

        Searches the RMSE target: file size falls smoothly with it (about a power
        law), so a bracketed secant on (log RMSE, log size) needs few solves. The
        first try is a full :meth:`solve_rmse`; the auto model's secant then keeps
        its plan (model kind, segment length) and skips the refill, which makes a
        try cheap but larger than :meth:`solve_rmse`'s at the same target when
        another plan wins there or gaps are refilled. So the search ends with at
        most BYTES_POLISH_SOLVES tries as :meth:`solve_rmse` makes them: a full
        solve at the tightest target that fits, then a secant of their own with
        the plan it chose, refilled. The sizes :meth:`solve_rmse` produces are
        thus reachable; the budget is refused only when even a full solve at the
        loosest target (BYTES_LOOSEST_FACTOR, where the mean too may go) does not fit.
        """
        budget_bytes = size - overhead
        a = self.analysis
        coarse = max(float(np.sqrt(np.sum(a.centred**2) / max(a.n_valid, 1))) * 2, self.min_rmse * 10, 1e-3)
        loosest = max(float(np.sqrt(np.sum(a.x**2) / max(a.n_valid, 1))) * BYTES_LOOSEST_FACTOR, coarse)
        tries: list[_Try] = []

        def attempt(rmse: float, plan: Plan | None, refill: bool = False) -> None:
            """One try: a full solve (``plan`` None), or one of ``plan``, refilled or not."""
            try:
                if plan is None:
                    result = self.solve_rmse(rmse)
                else:
                    result = self._solve_fixed(plan, rmse, refill)
            except BudgetError:  # (below the tightest target the model reaches)
                result = None
            tries.append(_Try(rmse, result, plan is None or refill))

        attempt(min(coarse / 2, BYTES_FIRST_GUESS_MM), None)
        first = tries[0].result
        kept = first.plan if first is not None and self.choice.kind == "auto" and a.dim else None
        # Nothing fits yet: a loose end for the secant. Coarse, every coefficient goes and the
        # identity basis of one segment is the smallest model (what solve_rmse chooses there);
        # the loosest full solve is the last resort before a refusal.
        loose = Plan(segment=a.n_frames, shape=SHAPE_IDENTITY) if kept is not None else None  # (also kept
        # instead of a plan whose files grow as the target loosens)
        for rmse, plan in ((coarse, loose), (loosest, None)):
            if _split(tries, budget_bytes)[0]:
                break
            attempt(rmse, plan)
        fits, misses = _split(tries, budget_bytes)
        if not fits:
            sizes = [t.result.size for t in tries if t.result is not None]
            smallest = f"the smallest file reachable is {min(sizes) + overhead} bytes" if sizes else "no model fits"
            raise BudgetError(f"cannot fit in {size} bytes: {smallest}")
        while len(tries) < BYTES_ITERATIONS:
            fits, misses = _split(tries, budget_bytes)
            slope = _slope(tries, budget_bytes)
            if _close_enough(min(fits, key=lambda x: x[0])[1].size, budget_bytes, slope):
                break
            rmse = self._next_rmse(fits, misses, _aim(budget_bytes, slope), slope)
            if rmse is None:
                break
            attempt(rmse, kept)
            new = tries[-1].result
            if (
                new is not None
                and kept != loose
                and any(
                    t.rmse < rmse and t.result is not None and new.size > BYTES_PLAN_BLOWUP * t.result.size
                    for t in tries
                )
            ):  # the kept plan grows where the budget loosens (a PCA basis refined over and over)
                kept = loose
                tries.pop()  # (its size would mislead the secant)
        polish = None  # the plan of the first full solve here
        for _ in range(BYTES_POLISH_SOLVES if kept is not None else 0):
            rmse = self._polish_rmse(tries, budget_bytes)
            if rmse is None:
                break
            attempt(rmse, polish, refill=True)
            if polish is None and tries[-1].result is not None:
                polish = tries[-1].result.plan
        return min(_split(tries, budget_bytes)[0], key=lambda x: x[1].sq_error)[1]

    def _polish_rmse(self, tries: list[_Try], budget_bytes: float) -> float | None:
        """Target of :meth:`solve_bytes`'s next refilled try; None when those are close enough.

        First the tightest target that fits, if only the kept plan was solved there; then the secant
        of the refilled tries, extrapolated (while none misses below) with the slope that they
        show, or else the kept plan's tries.
        """
        fits, _ = _split(tries, budget_bytes)
        tightest = min(r for r, _ in fits)
        refilled = [t for t in tries if t.refilled]
        if not any(t.rmse == tightest for t in refilled):
            return tightest
        fits, misses = _split(refilled, budget_bytes)
        slope = _slope(refilled, budget_bytes, None)
        if slope is None:
            slope = _slope([t for t in tries if not t.refilled], budget_bytes)
        if not fits or _close_enough(min(fits, key=lambda x: x[0])[1].size, budget_bytes, slope):
            return None
        rmse = self._next_rmse(fits, misses, _aim(budget_bytes, slope), slope)
        return None if rmse is None or any(t.rmse == rmse for t in refilled) else rmse

    def _solve_fixed(self, plan: Plan, rmse: float, refill: bool = False) -> Result:
        """The step of ``plan`` for an ``rmse`` budget; with ``refill``, refilled as :meth:`solve_rmse` does."""
        target = rmse * rmse * self.analysis.n_valid * (1 - TARGET_MARGIN)
        guess = self.histogram(plan.shape, plan.segmentation).step_for(target / self._valid_share)
        result = self._solve(plan, target, guess)
        return self._finish(result, target) if refill else result

    @staticmethod
    def _next_rmse(fits, misses, budget_bytes: float, slope: float = -1.0) -> float | None:
        """Secant (in log-log) between the tightest fitting and the closest missing target.

        Without a miss below, an extrapolation from the tightest fit with ``slope``
        (d log size / d log RMSE).
        """
        lo_r, lo = min(fits, key=lambda x: x[0])  # smallest RMSE that fits
        sized = [(r, m) for r, m in misses if m is not None and r < lo_r]
        if sized:
            hi_r, hi = max(sized, key=lambda x: x[0])
            if lo_r / hi_r < BYTES_RMSE_TOLERANCE:
                return None
            x0, y0 = math.log(hi_r), math.log(hi.size)
            x1, y1 = math.log(lo_r), math.log(lo.size)
            x = x0 + (math.log(budget_bytes) - y0) * (x1 - x0) / (y1 - y0) if y1 != y0 else (x0 + x1) / 2
            margin = BYTES_SECANT_GUARD * (x1 - x0)
            return math.exp(min(max(x, x0 + margin), x1 - margin))
        failed = [r for r, m in misses if m is None and r < lo_r]
        floor = max(failed) if failed else 0.0
        # No miss below yet: extrapolate (by default with the usual slope, size ~ rmse ** -1).
        guess = max(lo_r * (lo.size / budget_bytes) ** (-1 / slope), lo_r / BYTES_MAX_MOVE)
        return max(guess, math.sqrt(floor * lo_r)) if floor else guess


@dataclass
class _Try:
    """One solve of :meth:`Solver.solve_bytes`: its target RMSE, its result (None: the target cannot
    be met) and whether it was refilled as :meth:`Solver.solve_rmse` does (a full solve, or one
    plan's refilled)."""

    rmse: float
    result: Result | None
    refilled: bool


def _split(tries: list[_Try], budget_bytes: float) -> tuple[list, list]:
    """(rmse, result) of the tries that fit in ``budget_bytes``, and of the others (result None: failed)."""
    fits = [(t.rmse, t.result) for t in tries if t.result is not None and t.result.size <= budget_bytes]
    return fits, [(t.rmse, t.result) for t in tries if t.result is None or t.result.size > budget_bytes]


def _slope(tries: list[_Try], budget_bytes: float, default: float | None = -1.0) -> float | None:
    """d log size / d log RMSE at the tightest fit of ``tries`` (one kind of try: the sizes of full
    and kept-plan solves differ), kept within BYTES_SLOPE_RANGE.

    Measured towards the closest miss below it, else the next fit above it; ``default`` without
    such a pair.
    """
    fits, misses = _split(tries, budget_bytes)
    if not fits:
        return default
    lo_r, lo = min(fits, key=lambda x: x[0])
    below = [(r, m) for r, m in misses if m is not None and r < lo_r / BYTES_RMSE_TOLERANCE]
    above = [(r, m) for r, m in fits if r > lo_r * BYTES_RMSE_TOLERANCE]
    if below:
        r, m = max(below, key=lambda x: x[0])
    elif above:
        r, m = min(above, key=lambda x: x[0])
    else:
        return default
    steepest, flattest = BYTES_SLOPE_RANGE
    return min(max(math.log(m.size / lo.size) / math.log(r / lo_r), steepest), flattest)


def _close_enough(size: int, budget_bytes: float, slope: float) -> bool:
    """Whether a file of ``size`` leaves too little of the budget to tighten its RMSE by BYTES_TOLERANCE,
    the size changing with ``slope`` (d log size / d log RMSE)."""
    return size >= budget_bytes * (1 - BYTES_TOLERANCE * -slope)


def _aim(budget_bytes: float, slope: float) -> float:
    """The size the byte search's secant aims at: the middle of the sizes :func:`_close_enough` accepts
    (aiming at the budget itself, half the tries would miss it)."""
    return budget_bytes * (1 - BYTES_TOLERANCE * -slope / 2)


#: Labels "Subject:Marker" (Vicon, Nexus, Motive) name the subject before this separator.
SUBJECT_SEPARATOR = ":"


def _next_step(lo, hi, current, last, target: float) -> float:
    """Next try of :meth:`Solver._search_step` from the (step, error) pairs so far.

    ``lo`` and ``hi`` are the largest passing try (step 0 while there is none)
    and the smallest failing one, ``current`` and ``last`` the two latest tries.
    """
    (a, ea), (b, eb) = lo, hi
    if a > 0:  # a bracket: the log-log secant, kept inside it
        if b / a <= STEP_CLOSE * STEP_CLOSE or not 0 < ea < eb:
            return math.sqrt(a * b)
        t = math.log(target / ea) / math.log(eb / ea)
        return min(max(a * (b / a) ** t, a * STEP_CLOSE), b / STEP_CLOSE)
    s, e = current  # every try failed: extrapolate down with the exponent the last two show
    exponent = STEP_EXPONENT_GUESS
    if last is not None and last[0] != s and last[1] > 0 and e > 0 and last[1] != e:
        exponent = max(math.log(e / last[1]) / math.log(s / last[0]), STEP_MIN_EXPONENT)
    move = (target / e) ** (1 / exponent) if e > 0 else 1 / STEP_MAX_MOVE
    return min(s * max(move, 1 / STEP_MAX_MOVE), b / STEP_TOLERANCE)


def marker_groups(labels: list[str], modelled: np.ndarray) -> tuple[int, ...] | None:
    """Markers per subject, when the modelled markers form at least two consecutive runs of one subject each.

    The subject is the label's part before the first ``SUBJECT_SEPARATOR``; two
    actors captured together move independently, so one PCA basis each is
    smaller than a joint one of (3 P)^2 numbers. ``None`` when there is a single
    subject or a subject's markers are not consecutive.
    """
    subjects = [
        labels[int(i)].split(SUBJECT_SEPARATOR, 1)[0] if SUBJECT_SEPARATOR in labels[int(i)] else None for i in modelled
    ]
    if not subjects or None in subjects:
        return None
    starts = [0] + [i for i in range(1, len(subjects)) if subjects[i] != subjects[i - 1]]
    names = [subjects[i] for i in starts]
    if len(starts) < 2 or len(set(names)) != len(names):
        return None
    return tuple(int(n) for n in np.diff([*starts, len(subjects)]))


def shared_sources(labels: list[str], modelled: np.ndarray, groups: tuple[int, ...]) -> tuple[int, ...] | None:
    """Per marker group, 0 or s > 0 when the group g - s before it has the same marker names in the same order.

    Subjects wearing one marker set move alike; one basis for all of them is
    stored once. ``None`` when no two groups have the same marker names.
    """
    names = [labels[int(i)].split(SUBJECT_SEPARATOR, 1)[1] for i in modelled]
    bounds = np.cumsum([0, *groups])
    sets = [tuple(names[a:b]) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]
    sources = tuple(g - sets.index(s) for g, s in enumerate(sets))
    return sources if any(sources) else None


def paper_sizes(
    f: int, d: int, alpha: float, search: bool, table: np.ndarray | None = None
) -> list[tuple[int, int, int]]:
    """(N, Ks, Kt) candidates in increasing N for the paper's model.

    With ``search`` False, eq. 11: Ks = round(sqrt(N alpha / (1 - alpha))),
    Kt = round(N / Ks). With ``search`` True, for each N the Ks in the feasible
    range of §3.3 that keeps the most energy in ``table``.
    """
    if not 0 < alpha < 1:
        raise UsageError(f"alpha must be between 0 and 1, got {alpha}")
    n_max = f * d
    if n_max == 0:
        return [(0, 0, 0)]
    out = []
    for n in np.unique(np.round(np.geomspace(1, n_max, num=min(n_max, PAPER_N_GRID))).astype(np.int64)):
        n = int(n)
        if search and table is not None:
            ks_min = math.ceil(n / f) if n > f else 1
            ks = np.arange(ks_min, min(n, d) + 1)
            kt = np.clip(np.round(n / ks).astype(np.int64), 1, f)
            k = int(np.argmax(table[kt, ks]))
            out.append((n, int(ks[k]), int(kt[k])))
        else:
            ks = min(max(int(round(math.sqrt(n * alpha / (1 - alpha)))), 1), d)
            kt = min(max(int(round(n / ks)), 1), f)
            out.append((n, ks, kt))
    return out
