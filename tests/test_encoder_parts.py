"""Properties of the encoder's fast paths: each is checked against the direct computation it replaces."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import scipy.fft
from hypothesis import given
from hypothesis import strategies as st

import bstcodec
from bstcodec import codec
from bstcodec.apps import info
from bstcodec.coding import entropy, tablemodel
from bstcodec.format import bitstream, values
from bstcodec.format.values import SHAPE_IDENTITY, SHAPE_STORED, Header
from bstcodec.model import bilinear as model
from bstcodec.model import budget, encoder, runs
from bstcodec.model.encoder import Plan, coef_error, prepare, sum_of_squares
from bstcodec.model.quantisation import quantise
from bstcodec.units import mm_per_unit
from tools.make_vectors import subject_motion

from .strategies import motions

seeds = st.integers(0, 2**31 - 1)


@given(seed=seeds, share=st.floats(0.001, 0.999))
def test_step_for_solves_the_water_filling_error(seed, share):
    rng = np.random.default_rng(seed)
    hist = budget.EnergyHistogram(rng.laplace(0, rng.uniform(0.1, 100), size=rng.integers(10, 5000)))
    target = share * float(hist.energy.sum())
    step = hist.step_for(target)
    assert np.isclose(hist.water_filling_error(step), target, rtol=1e-9)
    assert hist.water_filling_error(step * 1.001) > target  # the largest such step


@given(seed=seeds, step=st.floats(0.01, 50.0), rounding=st.sampled_from([0.5, 0.4, 0.3]))
def test_coef_error_is_the_quantisation_error(seed, step, rounding):
    rng = np.random.default_rng(seed)
    points = np.cumsum(rng.normal(0, 5, size=(int(rng.integers(2, 300)), int(rng.integers(1, 12)), 3)), axis=0)
    analysis = model.analyse(points)
    plan = Plan(segment=int(rng.integers(1, 400)), shape=SHAPE_IDENTITY, rounding=rounding)
    stage = prepare(analysis, plan, step, 1.0)
    direct = stage.coefs - quantise(stage.coefs, step, rounding) * step
    assert np.isclose(coef_error(stage, step), stage.outside + float((direct**2).sum()), rtol=1e-12, atol=1e-9)


@given(seed=seeds, gap_share=st.floats(0.0, 0.9))
def test_gap_fill_keeps_valid_samples_and_is_finite(seed, gap_share):
    rng = np.random.default_rng(seed)
    frames = int(rng.integers(1, 400))
    x = np.cumsum(rng.normal(0, 3, size=(frames, 9)), axis=0)
    ok = rng.random(x.shape) >= gap_share
    ok[rng.integers(frames), :] = True  # every column has a valid sample
    filled = model.fill_gaps(np.where(ok, x, np.nan), ok)
    assert np.array_equal(filled[ok], x[ok])
    assert np.isfinite(filled).all()
    lo, hi = np.where(ok, x, np.inf).min(axis=0), np.where(ok, x, -np.inf).max(axis=0)
    span = hi - lo + 1.0
    assert (filled >= lo - 4 * span).all() and (filled <= hi + 4 * span).all()  # no runaway extrapolation


def test_gap_fill_is_exact_on_lines_and_holds_the_ends():
    t = np.arange(20.0)
    x = np.stack([3 * t - 7, -0.5 * t + 2], axis=1)
    ok = np.ones_like(x, dtype=bool)
    ok[5:12] = False  # inside: the line itself (end slopes equal the chord)
    ok[:2, 1] = False  # before the first valid sample: held
    ok[17:, 0] = False  # after the last one: held
    filled = model.fill_gaps(np.where(ok, x, np.nan), ok)
    assert np.allclose(filled[2:17], x[2:17])
    assert np.allclose(filled[:2, 1], x[2, 1])
    assert np.allclose(filled[17:, 0], x[16, 0])


def test_gap_fill_is_smooth_at_the_gap_ends():
    t = np.arange(60.0)
    x = (np.sin(t / 9.0) * 100)[:, None]
    ok = np.ones_like(x, dtype=bool)
    ok[20:40] = False
    filled = model.fill_gaps(np.where(ok, x, np.nan), ok)[:, 0]
    linear = np.interp(t, t[ok[:, 0]], x[ok[:, 0], 0])
    # Second differences (the kinks a DCT pays for) at the gap ends are smaller than a straight line's.
    kink = np.abs(np.diff(filled, 2))[[18, 19, 38, 39]].max()
    assert kink < np.abs(np.diff(linear, 2))[[18, 19, 38, 39]].max() / 2


def test_column_subsample_histogram_estimates_the_full_one():
    rng = np.random.default_rng(1)
    frames, dim = 4000, 60
    points = np.cumsum(rng.normal(0, 2, size=(frames, dim // 3, 3)), axis=0)
    header = Header(n_frames=frames, n_markers=dim // 3, rate=100.0, first_frame=0, units="mm")
    solver = budget.Solver(model.analyse(points), header, [""] * (dim // 3), budget.ModelChoice())
    for shape in (SHAPE_STORED, SHAPE_IDENTITY):
        estimate = solver.histogram(shape, 256)
        full = budget.EnergyHistogram(solver.full_coefs(shape, 256))
        assert np.isclose(estimate.count.sum(), full.count.sum(), rtol=0.05)
        step = full.step_for(0.01 * full.energy.sum())
        assert np.isclose(estimate.rate_proxy(step), full.rate_proxy(step), rtol=0.25)


def test_identity_basis_is_not_solved_when_the_pca_proxy_is_far_better():
    rng = np.random.default_rng(2)
    frames, markers = 2000, 30
    latent = np.cumsum(rng.normal(0, 3, size=(frames, 3)), axis=0)  # rank-3 motion: PCA wins by far
    points = (latent @ rng.normal(size=(3, markers * 3))).reshape(frames, markers, 3) + 1000.0
    header = Header(n_frames=frames, n_markers=markers, rate=100.0, first_frame=0, units="mm")
    solver = budget.Solver(model.analyse(points), header, [""] * markers, budget.ModelChoice())
    plans = solver._auto_plans(1.0 * frames * markers)
    assert {plan.shape for plan, _, _ in plans} == {SHAPE_STORED}
    assert 1 <= len(plans) <= budget.PLAN_CANDIDATES + 1  # (and an adaptive segmentation)


@pytest.mark.parametrize("seed", range(6))
def test_coarse_to_fine_ranking_finds_the_exhaustive_best_length(seed):
    rng = np.random.default_rng(seed)
    frames, markers = int(rng.integers(300, 3000)), int(rng.integers(3, 20))
    points = np.cumsum(np.cumsum(rng.normal(0, 0.3, size=(frames, markers, 3)), axis=0), axis=0)
    points += rng.normal(0, rng.uniform(0.01, 2.0), size=points.shape)  # smooth motion plus marker noise
    solver = budget.Solver(model.analyse(points), None, [""] * markers, budget.ModelChoice())
    lengths = [n for n in budget.SEGMENT_LENGTHS if n < frames] + [frames]
    for rmse in (0.3, 1.0, 3.0):
        target = rmse**2 * frames * markers
        for shape in (SHAPE_STORED, SHAPE_IDENTITY):
            ranked = solver._rank_lengths(shape, lengths, target)
            exhaustive = min(
                (solver.histogram(shape, n).rate_proxy(solver.histogram(shape, n).step_for(target)), n) for n in lengths
            )
            assert ranked[0][:2] == exhaustive


@given(seed=seeds, rmse=st.floats(0.05, 20.0), guess_factor=st.floats(0.05, 20.0))
def test_step_search_ends_on_a_passing_step_with_a_failing_one_just_above(seed, rmse, guess_factor):
    rng = np.random.default_rng(seed)
    frames, markers = int(rng.integers(20, 400)), int(rng.integers(1, 10))
    points = np.cumsum(rng.normal(0, 3, size=(frames, markers, 3)), axis=0)
    solver = budget.Solver(model.analyse(points), None, [""] * markers, budget.ModelChoice())
    plan = Plan(segment=int(rng.integers(8, 400)), shape=SHAPE_STORED)
    target = rmse**2 * frames * markers
    stage = prepare(solver.analysis, plan, rmse, target)
    if stage.outside >= target:
        return  # the basis alone misses the target: no step can reach it
    guess = budget.EnergyHistogram(stage.coefs).step_for(target - stage.outside) * guess_factor
    tries = {}

    def recorded(stage, step):
        tries[step] = coef_error(stage, step)
        return tries[step]

    original, budget.coef_error = budget.coef_error, recorded
    try:
        step = solver._search_step(stage, target, guess)
    finally:
        budget.coef_error = original
    assert coef_error(stage, step) <= target
    failing_above = [s for s, err in tries.items() if err > target and step < s < step * budget.STEP_TOLERANCE]
    zeroes_all = step >= stage.magnitudes[1] / (1 - plan.rounding)  # larger steps change nothing
    assert failing_above or zeroes_all
    assert len(tries) <= budget.STEP_ITERATIONS + 1


@given(seed=seeds, step=st.floats(0.01, 20.0))
def test_useful_components_matches_the_dense_formula(seed, step):
    rng = np.random.default_rng(seed)
    rows, cols = int(rng.integers(1, 300)), int(rng.integers(1, 40))
    full = rng.laplace(0, 1, size=(rows, cols)) * np.geomspace(50, 0.01, num=cols)  # PCA-like decaying columns
    energy = np.sort(rng.uniform(0, 1e4, size=full.shape[1]))[::-1]
    plan = Plan(segment=full.shape[0])
    a = np.abs(full)
    m = np.floor(a / step + plan.rounding)
    gain = (a**2).sum(axis=0) - ((a - m * step) ** 2).sum(axis=0)
    bits = (np.log2(m + 1.0) + np.where(m > 0, encoder.NONZERO_BITS, encoder.ZERO_BITS)).sum(axis=0)
    entries = full.shape[1] - np.arange(full.shape[1])
    scale = np.sqrt(np.maximum(energy, 0.0)) / (plan.basis_factor * step * np.sqrt(entries))
    bits += entries * (np.log2(np.maximum(scale, 1.0)) + encoder.BASIS_ENTRY_BITS)
    benefit = np.cumsum(gain - encoder.RD_SLOPE * step * step * bits)
    best = int(np.argmax(benefit))
    assert encoder.useful_components(full, energy, step, plan) == (best + 1 if benefit[best] > 0 else 0)


@given(seed=seeds, segment=st.integers(1, 80))
def test_coefficients_from_the_exact_basis_transform_are_the_direct_transform(seed, segment):
    """prepare's shortcut: the quantised basis's coefficients from the exact basis's, DC shift included."""
    rng = np.random.default_rng(seed)
    frames, dim = int(rng.integers(1, 200)), int(rng.integers(1, 12))
    x = rng.normal(size=(frames, dim)) * rng.uniform(0.1, 100, size=dim) + rng.uniform(-1e3, 1e3, size=dim)
    mean = x.mean(axis=0)
    vectors = np.linalg.qr(rng.normal(size=(dim, dim)))[0]
    basis = np.linalg.qr(vectors[:, : int(rng.integers(0, dim + 1))] + 1e-3 * rng.normal(size=(dim, 1)))[0]
    offset = rng.normal(size=dim)
    lengths = model.segment_lengths(frames, segment)
    full = model.transform((x - mean) @ vectors, lengths)
    direct = model.transform((x - mean + offset) @ basis, lengths)
    shortcut = encoder._shift_dc(encoder._on_basis(full, vectors, basis), offset @ basis, lengths)
    np.testing.assert_allclose(shortcut, direct, rtol=0, atol=1e-9 * max(1.0, np.abs(direct).max(initial=0)))


@given(values=st.lists(st.integers(-(2**31) + 1, 2**31 - 1), max_size=200))
def test_tokenize_lookup_matches_the_class_rule(values):
    q = np.array(values + [0, 1, -1, entropy.TOKEN_LOOKUP - 1, 1 - entropy.TOKEN_LOOKUP], dtype=np.int64)
    tokens, extra = entropy.tokenize(q)
    m = np.abs(q)
    expected = np.where(m == 0, 0, 2 * entropy.magnitude_class(m) - 1 + (q < 0))
    assert np.array_equal(tokens, expected)
    assert np.array_equal(entropy.tokens_of(q), expected)
    assert np.array_equal(entropy.detokenize(tokens, extra), q)


@given(seed=seeds)
def test_plain_gap_fill_is_linear_interpolation(seed):
    rng = np.random.default_rng(seed)
    x = np.cumsum(rng.normal(0, 3, size=(200, 4)), axis=0)
    ok = rng.random(x.shape) > 0.5
    ok[0] = ok[-1] = True
    filled = model.fill_gaps(np.where(ok, x, np.nan), ok, smooth=False)
    t = np.arange(len(x))
    for j in range(x.shape[1]):
        assert np.allclose(filled[:, j], np.interp(t, t[ok[:, j]], x[ok[:, j], j]), rtol=0, atol=1e-9)


def test_flag_and_token_cost_about_the_one_table_cost():
    """Splitting a token into zero flag + non-zero token costs almost nothing on the table's own source."""
    cost = entropy.cost_table() - entropy.EXTRA_BITS[None, :]
    f = entropy.frequencies().astype(np.float64)
    direct = entropy.PRECISION_BITS - np.log2(f)
    assert np.allclose(cost[:, 0], direct[:, 0])
    p = f / f.sum(axis=1, keepdims=True)
    excess = ((cost - direct) * p).sum(axis=1)  # bits per value, for values drawn from each table
    assert excess.max() < 1e-3


@given(seed=seeds, missing=st.floats(0.0, 0.7))
def test_runs_cover_each_valid_coordinate_once_and_are_orthonormal(seed, missing):
    """§9.2: one coefficient per valid coordinate, runs inside one segment and one valid stretch; Parseval."""
    rng = np.random.default_rng(seed)
    frames, markers = int(rng.integers(1, 80)), int(rng.integers(1, 4))
    mask = rng.random((frames, markers)) >= missing
    lengths = model.segment_lengths(frames, int(rng.integers(1, frames + 1)))
    lay = runs.layout(mask, lengths)
    starts = np.concatenate([[0], np.cumsum(lengths)[:-1]])
    per_segment = [3 * int(mask[a : a + n].sum()) for a, n in zip(starts, lengths, strict=True)]
    assert lay.counts.tolist() == per_segment
    assert sorted(zip(lay.frame.tolist(), lay.col.tolist(), strict=True)) == sorted(
        (int(f), int(k)) for f, k in zip(*np.nonzero(np.repeat(mask, 3, axis=1)), strict=True)
    )
    segment_of = np.searchsorted(starts, lay.frame, side="right") - 1
    key = (segment_of * 3 * markers + lay.col) * frames + lay.frame  # file order: segment, column, frame
    assert (np.diff(key) > 0).all()
    for start, n in zip(lay.run_start, lay.run_length, strict=True):
        frames_of_run = lay.frame[start : start + n]
        assert (np.diff(frames_of_run) == 1).all() and (lay.col[start : start + n] == lay.col[start]).all()
        assert (segment_of[start : start + n] == segment_of[start]).all()
    x = rng.normal(size=(frames, 3 * markers))
    values = x[lay.frame, lay.col]  # (file order)
    coefs = runs.analyse(x, lay)
    assert np.isclose(sum_of_squares(coefs), sum_of_squares(values))
    y = np.zeros_like(x)
    runs.synthesize_into(y, coefs, 1.0, lay)
    assert np.allclose(y[lay.frame, lay.col], values)
    assert not y[~np.repeat(mask, 3, axis=1)].any()  # (the gaps: no coefficient describes them)
    for a, n in zip(lay.run_start, lay.run_length, strict=True):
        run = x[lay.frame[a : a + n], lay.col[a]]  # each run's coefficients are the DCT of its samples alone
        np.testing.assert_allclose(coefs[a : a + n], scipy.fft.dct(run, type=2, norm="ortho"), atol=1e-12)


def _gappy_walk(frames: int, markers: int, seed: int) -> np.ndarray:
    """Noisy random walks with long gaps in every marker."""
    rng = np.random.default_rng(seed)
    pts = np.cumsum(rng.normal(0, 2.0, size=(frames, markers, 3)), axis=0) + rng.normal(0, 300, (markers, 3))
    for p in range(markers):
        for _ in range(4):
            a = int(rng.integers(0, frames - 20))
            pts[a : a + int(rng.integers(5, 20)), p] = np.nan
    return pts


def test_mask_adaptive_runs_meet_the_budget_and_beat_coding_the_gaps():
    """On gappy data the identity basis with runs is chosen, meets the RMSE and is smaller than coding the gaps."""
    pts = _gappy_walk(300, 6, seed=5)
    motion = bstcodec.Motion(pts, [f"m{i}" for i in range(6)], 100.0)
    data = bstcodec.encode(motion, rmse=0.5, model="auto")
    assert info.summary(data)["mask_adaptive_runs"]
    decoded = bstcodec.decode(data)
    assert bstcodec.rmse_3d(pts, decoded.points) <= 0.5
    assert np.array_equal(np.isnan(decoded.points), np.isnan(pts))
    segmented = bstcodec.encode(motion, rmse=0.5, segment=64)
    assert info.summary(segmented)["mask_adaptive_runs"]
    part = bstcodec.decode(segmented, frames=slice(70, 190))  # the runs of segments 1 and 2 only
    assert np.array_equal(part.points, bstcodec.decode(segmented).points[70:190], equal_nan=True)
    header = Header(n_frames=300, n_markers=6, rate=100.0, first_frame=0, units="mm")
    target = 0.25 * int(bstcodec.valid_mask(pts).sum())
    dense = budget.Solver(model.analyse(pts), header, motion.labels, budget.ModelChoice(runs=False))
    dense_plans = [p for p, _, _ in dense._auto_plans(target)]
    assert all(not p.runs for p in dense_plans)
    assert len(data) < dense.solve_rmse(0.5).size


def test_marker_groups_are_consecutive_subjects():
    assert budget.marker_groups(["a:x", "a:y", "b:x"], np.arange(3)) == (2, 1)
    assert budget.marker_groups(["a:x", "b:y", "a:z"], np.arange(3)) is None  # a subject split in two runs
    assert budget.marker_groups(["a:x", "a:y"], np.arange(2)) is None  # one subject
    assert budget.marker_groups(["a:x", "y", "b:z"], np.arange(3)) is None  # a label without subject
    assert budget.marker_groups(["a:x", "b:never", "b:y", "c:z"], np.array([0, 2, 3])) == (1, 1, 1)


def test_a_basis_per_subject_is_block_diagonal_and_pays_for_independent_subjects():
    """Two subjects moving independently: the grouped basis is chosen, exact zeros off its blocks, smaller file."""
    rng = np.random.default_rng(11)

    pts = np.concatenate([subject_motion(rng, 200, 6), subject_motion(rng, 200, 5)], axis=1)
    labels = [f"ann:{i}" for i in range(6)] + [f"bob:{i}" for i in range(5)]
    motion = bstcodec.Motion(pts, labels, 100.0)
    data = bstcodec.encode(motion, rmse=0.5)
    coded = bstcodec.format.bitstream.read(data).coded
    assert coded.shape.kind == bstcodec.format.values.SHAPE_GROUPED
    assert coded.shape.group_markers.tolist() == [6, 5]
    basis = coded.shape.basis(coded.dim)
    k0 = int(coded.shape.group_ks[0])
    assert not basis[18:, :k0].any() and not basis[:18, k0:].any()
    assert np.allclose(basis.T @ basis, np.eye(basis.shape[1]))
    assert bstcodec.rmse_3d(pts, bstcodec.decode(data).points) <= 0.5
    header = Header(n_frames=200, n_markers=11, rate=100.0, first_frame=0, units="mm")
    joint = budget.Solver(model.analyse(pts), header, labels, budget.ModelChoice(groups=False)).solve_rmse(0.5)
    assert joint.coded.shape.kind != bstcodec.format.values.SHAPE_GROUPED
    assert len(data) < joint.size


def test_runs_never_cost_more_than_coding_the_gaps():
    """Many short gaps in smooth narrow-band motion: runs lose (each restarts its DCT), so dense identity must stay."""
    rng = np.random.default_rng(3)
    frames, markers = 6000, 6
    t = np.arange(frames)[:, None, None] / 100.0
    pts = np.sin(t * rng.uniform(0.5, 3, (1, markers, 3)) + rng.uniform(0, 6, (1, markers, 3))) * 200
    pts = pts + rng.normal(0, 300, (1, markers, 3)) + rng.normal(0, 0.3, (frames, markers, 3))
    for p in range(markers):
        for a in rng.integers(0, frames - 50, 40):
            pts[a : a + int(rng.integers(1, 50)), p] = np.nan
    labels = [f"m{i}" for i in range(markers)]
    header = Header(n_frames=frames, n_markers=markers, rate=100.0, first_frame=0, units="mm")
    analysis = model.analyse(pts)
    dense = budget.Solver(analysis, header, labels, budget.ModelChoice(runs=False)).solve_rmse(1.0)
    chosen = budget.Solver(analysis, header, labels, budget.ModelChoice()).solve_rmse(1.0)
    only_runs = budget.Solver(analysis, header, labels, budget.ModelChoice())
    runs_plans = [(p, s, e) for p, s, e in only_runs._auto_plans(1.0 * int(analysis.n_valid)) if p.runs]
    assert runs_plans  # the runs variants are candidates...
    assert chosen.size <= dense.size  # ...but never make the file bigger


def test_a_subject_absent_for_whole_segments_costs_no_coefficients():
    """drop_unseen per marker group: a subject missing over whole segments has zero coefficients there."""
    rng = np.random.default_rng(12)

    pts = np.concatenate([subject_motion(rng, 256, 5), subject_motion(rng, 256, 4)], axis=1)
    pts[:128, 5:] = np.nan  # the second subject enters at frame 128
    labels = [f"ann:{i}" for i in range(5)] + [f"bob:{i}" for i in range(4)]
    data = bstcodec.encode(bstcodec.Motion(pts, labels, 100.0), rmse=0.5, segment=32)
    coded = bstcodec.format.bitstream.read(data).coded
    assert coded.shape.kind == bstcodec.format.values.SHAPE_GROUPED
    k0 = int(coded.shape.group_ks[0])
    absent = [s.q for s in coded.segments[:4]]  # frames 0..127
    present = [s.q for s in coded.segments[4:]]
    assert all(not q[:, k0:].any() for q in absent) and any(q[:, k0:].any() for q in present)
    assert bstcodec.rmse_3d(pts, bstcodec.decode(data).points) <= 0.5


@given(motion=motions(max_frames=600, max_markers=20), rmse=st.sampled_from([0.5, 2.0]))
def test_the_encoders_own_decode_reuses_its_synthesis_only_for_the_same_values(motion, rmse):
    """What the encoder writes parses to the values it holds, so that its check decodes without
    synthesising again; a file that parses to other values is synthesised from the file."""
    header = Header(
        n_frames=motion.n_frames,
        n_markers=motion.n_markers,
        rate=motion.rate,
        units=motion.units,
        mm_per_unit=mm_per_unit(motion.units),
    )
    solver = budget.Solver(model.analyse(motion.points), header, motion.labels, budget.ModelChoice())
    coded = solver.solve_rmse(rmse).coded
    data = bitstream.write(coded)
    parsed = bitstream.read(data).coded
    assert coded.synthesis is not None or coded.dim == 0
    assert values.same_values(parsed, coded)
    expected = bstcodec.decode(data).points
    np.testing.assert_array_equal(codec._decode_own(data, coded).points, expected)
    other = dataclasses.replace(coded, coef_step=coded.coef_step * 2, chunk_cache=None)
    assert not values.same_values(parsed, other)
    np.testing.assert_array_equal(codec._decode_own(data, other).points, expected)


@given(seed=seeds, ks=st.integers(1, 40), n_seg=st.integers(1, 4), kt=st.integers(0, 600), extra=st.integers(0, 600))
def test_segment_tables_are_the_per_entry_formula(seed, ks, n_seg, kt, extra):
    """segment_tables (one row per segment and band, gathered) and entry_tables (per entry) give every
    (segment, row, component) the table of the module's formula; coef_tables is its one-segment case;
    band_tables repeated over the band_rows of each band is the same."""
    rng = np.random.default_rng(seed)
    n_p, n_g = int(rng.integers(1, tablemodel.N_BANDS + 1)), int(rng.integers(1, tablemodel.N_BANDS + 1))
    p = rng.integers(-20, entropy.N_TABLES + 20, size=(ks, n_p))
    b = rng.integers(-20, 40, size=tablemodel.N_BANDS)
    gains = rng.integers(-30, 30, size=(n_seg, n_g))
    tables = tablemodel.TableModel(n_p, n_g, p, b)
    kts = rng.integers(0, kt + 1, n_seg)
    lengths = np.maximum(kts + rng.integers(0, extra + 1, n_seg), 1)
    got = tablemodel.segment_tables(tables, gains, kts, lengths)
    seg = np.repeat(np.arange(n_seg), kts * ks)
    u, k = np.divmod(np.arange(len(seg)) - np.repeat(np.cumsum(kts * ks) - kts * ks, kts * ks), ks)
    band = tablemodel.band_of(u, lengths[seg])
    group = tablemodel.group
    # The module's formula, written out: clip(P[k, gp(b)] + B[b] + G[s, gg(b)], 0, N_TABLES - 1).
    expected = np.clip(p[k, group(band, n_p)] + b[band] + gains[seg, group(band, n_g)], 0, entropy.N_TABLES - 1)
    assert got.dtype == np.uint8 and got.shape == (kts.sum(), ks)
    np.testing.assert_array_equal(got.ravel(), expected)
    per_entry = [tablemodel.entry_tables(tables, gains[i], k[seg == i], band[seg == i]) for i in range(n_seg)]
    assert all(t.dtype == np.uint8 for t in per_entry)
    np.testing.assert_array_equal(np.concatenate(per_entry), expected)
    one = tablemodel.coef_tables(tables, gains[-1], int(kts[-1]), int(lengths[-1]))
    np.testing.assert_array_equal(one, got[len(got) - kts[-1] :])
    rows, per_band = tablemodel.band_rows(kts, lengths), tablemodel.band_tables(tables, gains)
    banded = [np.repeat(per_band[i], np.diff(rows[i]), axis=0) for i in range(n_seg)]  # the layout decode_bands reads
    np.testing.assert_array_equal(np.concatenate(banded), got)


def test_check_options_refuses_what_encode_refuses_without_any_data():
    """codec.check_options: encode's defaults for the options not given; a name encode does not take is a
    TypeError; a wrong or conflicting value is a UsageError, as encode() itself raises it."""
    from bstcodec.codec import check_options
    from bstcodec.errors import UsageError
    from bstcodec.io.samples import SMALL_SAMPLE

    choice, rmse, size, bound = check_options(rmse="0.2cm")
    assert (choice.kind, rmse, size, bound) == ("auto", 2.0, None, None)
    assert check_options(bytes="20k", model="paper")[2] == 20_000
    with pytest.raises(TypeError, match="rmsee"):
        check_options(rmsee=2)
    motion = bstcodec.read(SMALL_SAMPLE)
    for wrong in ({"rmse": 2, "bytes": 10}, {"lossless": True, "rmse": 1}, {"analog_error": 0.1}, {"alpha": 2.0}):
        with pytest.raises(UsageError) as checked:
            check_options(**wrong)
        with pytest.raises(UsageError) as encoded:
            bstcodec.encode(motion, **wrong)
        assert str(checked.value) == str(encoded.value)


@pytest.mark.parametrize("rmse", [1.0, 2.0])
def test_a_static_recording_spends_its_budget_on_the_mean(rmse, monkeypatch):
    """Markers that do not move (a probe at rest, 0.3 mm of noise): the file keeps the mean alone, whose
    step takes the whole budget instead of the step rule's share; smaller than without that, within it."""
    rng = np.random.default_rng(7)
    points = rng.uniform(-800, 800, (1, 30, 3)) + rng.normal(0, 0.3, (200, 30, 3))
    motion = bstcodec.Motion(points, [f"m{i}" for i in range(30)], 100.0)
    data = bstcodec.encode(motion, rmse=rmse)
    achieved = bstcodec.error_of(motion, bstcodec.decode(data))[0]
    assert 0.6 * rmse < achieved <= rmse
    monkeypatch.setattr(budget.Solver, "_mean_only", lambda self, best, target: best)
    rule = bstcodec.encode(motion, rmse=rmse)
    assert len(data) < len(rule) and bstcodec.error_of(motion, bstcodec.decode(rule))[0] < achieved
    paper = bstcodec.encode(motion, rmse=rmse, model="paper")  # (the paper's model keeps its rule)
    monkeypatch.undo()
    assert bstcodec.encode(motion, rmse=rmse, model="paper") == paper


@given(seed=seeds, dim=st.integers(1, 60), share=st.floats(0.0, 1.0))
def test_a_basis_built_in_numpy_is_lapacks(seed, dim, share):
    """householder_basis: the reflections applied in numpy (small bases) and by LAPACK's dorgqr (large
    ones) give the same orthonormal basis."""
    from unittest import mock

    from bstcodec.model import bases

    rng = np.random.default_rng(seed)
    ks = max(1, round(share * dim))
    coords = [rng.normal(size=dim - j) for j in range(ks)]
    small = bases.householder_basis(coords, dim)
    with mock.patch.object(bases, "LAPACK_WORK", -1):
        large = bases.householder_basis(coords, dim)
    np.testing.assert_allclose(small, large, rtol=0, atol=1e-12)
    np.testing.assert_allclose(small.T @ small, np.eye(ks), rtol=0, atol=1e-12)
